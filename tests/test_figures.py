"""The report's figures, drawn from the committed results as the default run draws them:
no text overlaps other text or leaves the canvas, at most four panels a row, legends
outside the data, and every registered controller its own colour and dash."""

from __future__ import annotations

import itertools
from pathlib import Path

import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.text import Text

from cdfbench.report.plots import MAX_COLUMNS

ROOT = Path(__file__).parent.parent
RESULTS = ROOT / "results"


def drawn_texts(fig) -> list[Text]:
    """The texts the figure draws: per panel its titles, axis labels and the tick labels
    of the ticks in view; the figure's title, texts and legends."""
    texts = list(fig.texts) + ([fig._suptitle] if fig._suptitle is not None else [])
    for legend in fig.legends:
        texts += legend.get_texts()
    for ax in fig.axes:
        if not ax.axison:
            continue
        texts += [ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label]
        texts += list(ax.texts)
        for axis in (ax.xaxis, ax.yaxis):
            for tick in axis._update_ticks():
                texts += [tick.label1, tick.label2]
    unique = list({id(t): t for t in texts}.values())  # the suptitle is among fig.texts
    return [t for t in unique if t.get_visible() and t.get_text().strip()]


def text_boxes(fig):
    """(text, window extent) of every drawn text, and the canvas."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    return [(t.get_text(), t.get_window_extent(renderer)) for t in drawn_texts(fig)], fig.bbox


def problems(fig) -> list[str]:
    boxes, canvas = text_boxes(fig)
    found = []
    for text, box in boxes:
        if box.x0 < canvas.x0 - 1 or box.y0 < canvas.y0 - 1 or box.x1 > canvas.x1 + 1 or (
            box.y1 > canvas.y1 + 1
        ):  # fmt: skip
            found.append(f"outside the canvas: {text!r}")
    for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2):
        w = min(box_a.x1, box_b.x1) - max(box_a.x0, box_b.x0)
        h = min(box_a.y1, box_b.y1) - max(box_a.y0, box_b.y0)
        if w > 1 and h > 1:
            found.append(f"overlap: {a!r} and {b!r}")
    for ax in fig.axes:
        if ax.get_legend() is not None:
            found.append(f"a legend inside the panel {ax.get_title()!r}")
    panels = [ax for ax in fig.axes if ax.axison and getattr(ax, "_colorbar", None) is None]
    columns = {round(ax.get_position().x0, 3) for ax in panels}
    if len(columns) > MAX_COLUMNS:
        found.append(f"{len(columns)} panels in a row")
    return found


@pytest.fixture(scope="module")
def study_runs():
    return pd.read_csv(RESULTS / "study" / "runs.csv")


def test_success_rates(tmp_path):
    from cdfbench.bench.results import read_results
    from cdfbench.report.markdown import ALL_STARTS, summarise
    from cdfbench.report.plots import plot_solve_times, plot_success_rates

    frame = read_results(RESULTS / "results.csv")
    summary = summarise(frame)
    assert problems(plot_success_rates(summary[summary["table"] == ALL_STARTS])) == []
    assert problems(plot_solve_times(frame)) == []


def test_paths(tmp_path):
    from cdfbench.bench.results import read_results
    from cdfbench.report.markdown import paths_figures

    figures = paths_figures(read_results(RESULTS / "results.csv"), RESULTS / "paths")
    assert len(figures) >= 3
    for name, _, fig in figures:
        assert problems(fig) == [], name


def test_study_figures(study_runs):
    from cdfbench.report.study_figures import plot_difficulty, plot_pareto, plot_profiles
    from cdfbench.report.study_tables import _profiles

    assert problems(plot_pareto(pd.read_csv(RESULTS / "study" / "tuning.csv"))) == []
    for system in dict.fromkeys(study_runs["system"]):
        shown = study_runs[(study_runs["system"] == system) & (study_runs["setting"] == "tuned")]
        assert problems(plot_profiles(_profiles(shown), f"{system}: profiles")) == [], system
        if system != "duffing":
            assert problems(plot_difficulty(shown, f"{system}: difficulty")) == [], system


@pytest.fixture
def captured(monkeypatch):
    """The figures the report writers save, kept instead of written."""
    import cdfbench.report.robustness_tables as robustness
    import cdfbench.report.scaling_tables as scaling
    import cdfbench.report.scene_tables as scenes

    figures = []

    def keep(fig, directory, stem, formats=("png",), dpi=150):
        figures.append((stem, fig))
        return f"{stem}.png"

    for module in (robustness, scaling, scenes):
        monkeypatch.setattr(module, "save_figure", keep)
    return figures


def test_sweep_figures(captured, tmp_path):
    from cdfbench.report.robustness_tables import write_robustness_report
    from cdfbench.report.scaling_tables import write_scaling_report
    from cdfbench.report.scene_tables import write_scene_report

    sweeps = sorted(p for p in (RESULTS / "robustness").glob("*.csv")
                    if not p.name.endswith(".collisions.csv"))  # fmt: skip
    write_robustness_report(sweeps, tmp_path / "robustness.md")
    write_scene_report(sorted((RESULTS / "scene_classes").glob("*.csv")), tmp_path / "s.md")
    scaling = RESULTS / "scaling"
    write_scaling_report(scaling / "runs.csv", scaling / "step_cost.csv", tmp_path / "n.md")
    assert len(captured) >= 5
    for stem, fig in captured:
        assert problems(fig) == [], stem


def test_every_registered_controller_has_its_own_colour_and_dash():
    from cdfbench.controllers.registry import CONTROLLERS
    from cdfbench.report.plots import controller_style

    styles = {name: controller_style(name) for name in CONTROLLERS}
    assert len({(c, str(d)) for c, d in styles.values()}) == len(styles)
    assert controller_style("some_plugin") not in styles.values()


def test_basin_maps(monkeypatch, tmp_path):
    """The default run's five basin figures, drawn from the committed maps (not recomputed)."""
    import cdfbench.report.plots as plots
    import cdfbench.studies.basins as basins
    from cdfbench.studies.benchmark import write_default_basins

    maps = ROOT / "reports" / "basins"

    def committed(scenario, name, headings="goal", **_):
        label = scenario.name + ("_random_heading" if headings == "random" else "")
        return pd.read_csv(maps / f"{label}_{name}.csv")

    monkeypatch.setattr(basins, "basin_map", committed)
    figures = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, *a, **k: figures.append(fig) or "f")
    write_default_basins(tmp_path, jobs=1, log=lambda message: None)
    assert len(figures) == 5
    for fig in figures:
        assert problems(fig) == [], fig.axes[0].get_title()


def test_diagnosis_figure(rng):
    """The diagnosis figure's layout on made-up maps (the maps cost minutes to compute)."""
    import json

    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.studies.diagnose import CERTIFIED, design_controller, grid, plot_diagnosis

    scenario = next(s for s in suite_scenarios("random_obstacles", 0)
                    if s.system.name == "single_integrator")  # fmt: skip
    xy, shape, free = grid(scenario, 20)
    maps = {name: rng.normal(size=len(xy)) for name in CERTIFIED}
    maps["_grid"] = (xy, shape, free, rng.random(len(xy)) < 0.1)
    points = [{"kind": "maximum", "x": json.dumps([2.0, 0.6])},
              {"kind": "saddle", "x": json.dumps([3.0, 1.0])}]  # fmt: skip
    result = {
        "maps": maps,
        "points": points,
        "density": design_controller(scenario, "qp_cdf").density,  # fmt: skip
        "summary": {f"certificate_fails_{n}": 0.1 for n in CERTIFIED},
    }
    assert problems(plot_diagnosis(scenario, result)) == []
