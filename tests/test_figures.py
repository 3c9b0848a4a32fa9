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
    columns = {round(ax.get_position().x0, 3) for ax in fig.axes if ax.axison}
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
    for system in ("single_integrator", "duffing"):
        shown = study_runs[(study_runs["system"] == system) & (study_runs["setting"] == "tuned")]
        assert problems(plot_profiles(_profiles(shown), f"{system}: profiles")) == [], system
        if system != "duffing":
            assert problems(plot_difficulty(shown, f"{system}: difficulty")) == [], system


def test_every_registered_controller_has_its_own_colour_and_dash():
    from cdfbench.controllers.registry import CONTROLLERS
    from cdfbench.report.plots import controller_style

    styles = {name: controller_style(name) for name in CONTROLLERS}
    assert len({(c, str(d)) for c, d in styles.values()}) == len(styles)
    assert controller_style("some_plugin") not in styles.values()
