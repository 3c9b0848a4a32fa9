"""The scene classes' section: a table per class with every controller that applies, the
paired differences against QP-CDF, and success against the swept class options (the
Poisson forest's intensity, the corridor's gap), from the CSVs of
:func:`cdfbench.studies.scene_study.run_scene_study`."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from cdfbench.report.plots import save_figure
from cdfbench.report.robustness_tables import plot_rates, summarise, sweep_markdown
from cdfbench.report.sections import write_section
from cdfbench.report.solvability import solvable_lines

TITLES = {
    "head_on": "Head-on: one circle on the line to the goal, starts offset -0.5 .. 0.5 radii "
    "(never 0: the axis is the probe below)",
    "u_trap": "U-trap open away from the goal (its mouth faces the starts, the goal is behind "
    "its closed back)",
    "u_trap_towards": "U-trap open towards the goal (the starts face its closed back)",
    "corridor": "Corridor: a wall with one passage (gap 1.5 unless swept)",
    "poisson_forest": "Poisson forest (intensity 0.2 per unit area unless swept)",
}
OPTIONS = {"intensity": "the forest's intensity (circles per unit area)", "gap": "the gap width"}


def write_scene_report(paths, out: Path, *, formats=("png",), dpi=150) -> Path:
    """``out`` (``reports/scene_classes.md``), figures beside it in ``figures/``."""
    out = Path(out)
    fig_dir = out.parent / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    frames = [(Path(p), pd.read_csv(p)) for p in paths]
    tuned = any((runs["params"] != "{}").any() for _, runs in frames)
    which = ("with the parameters it chose on the study's random training fields (no tuning "
             "on the classes)" if tuned else "with its defaults (no tuned parameters were "
             "found)")  # fmt: skip
    lines = [
        "## Scene classes",
        "",
        "Scenes built to provoke the known failures (`docs/study.md`, scene classes; "
        f"decisions SC1-SC7), every planar controller {which}. Each run carries its scene's "
        "difficulty features in the CSVs (`results/scene_classes/`).",
        "",
    ]
    probes = [runs for path, runs in frames if path.stem == "probes"]
    for path, runs in frames:
        if path.stem == "probes":
            continue
        if "scene_class" in runs.columns:
            for name, group in runs.groupby("scene_class", sort=False):
                title = f"### {TITLES.get(name, name)}"
                lines += sweep_markdown(group.reset_index(drop=True), None, title=title)
                lines += solvable_lines(group)
        else:
            suite, option = path.stem.split("__")
            stem = f"scene_{path.stem}"
            fig = plot_rates(summarise(runs), f"{suite}: success against {OPTIONS[option]}")
            name = save_figure(fig, fig_dir, stem, formats, dpi)
            title = f"### {TITLES[suite].split(' (')[0].split(':')[0]}: against {OPTIONS[option]}"
            lines += sweep_markdown(runs, name, title=title)
            lines += solvable_lines(runs, [option])
    for runs in probes:
        lines += probe_markdown(runs)
    write_section(
        out,
        "\n".join(lines),
        title="Scene classes",
        summary="head-on, U-traps, corridors and forests",
        place="part",
        order=30,
    )
    return out


def probe_markdown(runs: pd.DataFrame) -> list[str]:
    """The measure-zero starts: outcome counts per controller, no rate (decision V2)."""
    outcomes = ["reached", "stalled", "collision", "timeout"]
    counts = pd.crosstab(runs["controller"], runs["status"])
    lines = [
        "### Measure-zero starts (probes, never pooled)",
        "",
        "One start per head-on field exactly on the line through the circle's centre to the "
        "goal: a symmetry set, which a start drawn from any continuous distribution misses, "
        "where a controller that keeps the symmetry meets the circle's boundary equilibrium "
        "(decision V2). Outcome counts, not rates:",
        "",
        "| controller | " + " | ".join(outcomes) + " | other |",
        "|---|" + "---|" * (len(outcomes) + 1),
    ]
    for name in dict.fromkeys(runs["controller"]):
        row = counts.loc[name]
        known = [int(row.get(o, 0)) for o in outcomes]
        other = int(row.sum()) - sum(known)
        lines.append(f"| {name} | " + " | ".join(map(str, known)) + f" | {other} |")
    return [*lines, ""]


__all__ = ["write_scene_report"]
