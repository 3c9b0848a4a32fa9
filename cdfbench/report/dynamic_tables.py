"""The moving-obstacle section: per class, success and collision against the obstacles'
speed for every controller (each in its frozen reading, beside its time term where it has
one), and what the time term buys each method: the paired difference on the same starts,
with intervals and tests that take the field as the unit (decision H23).

Everything is computed from ``results/dynamic/runs.csv``
(:func:`cdfbench.studies.dynamic_study.run_dynamic_study`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from cdfbench.report.dynamic_figures import plot_pairs
from cdfbench.report.paired import cluster_mean_interval, cluster_signed_rank, holm
from cdfbench.report.plots import save_figure
from cdfbench.report.robustness_tables import summarise
from cdfbench.report.sections import write_section
from cdfbench.report.study_tables import RESAMPLES, SEED, _num, _pct, _pp, fmt_p
from cdfbench.sim.swap import BODY as SWAP_BODY

TITLES = {
    "crossing": "Crossing traffic: two circles cross the line to the goal, timed to meet a "
    "robot at its speed bound",
    "oncoming": "Oncoming: a circle comes down the line towards the starts",
    "crowd": "Crowd: eight discs walk straight lines in seeded directions across the way",
}

# what a reader must know of a row that is not held out (decision H25)
CAVEATS = {
    "social_force": "its range sigma = 0.5 was our choice, made partly on crossing "
    "scenes of this seed, so its rows are not held out"
}


def _speed(value: float) -> str:
    return f"{value:g}"


def buys(runs: pd.DataFrame) -> pd.DataFrame:
    """Per (class, frozen controller, speed > 0): its time term minus it on the same starts,
    in success and in collision (pooled difference, field-resampled 95% interval), the fields
    where the term did better, worse or the same, and the signed-rank p across fields (each
    field's mean difference once), Holm-adjusted over the table."""
    rows = []
    timed = runs[(runs["reading"] == "time term") & (runs["pair"] != runs["controller"])]
    for (name, pair, speed), mine in timed.groupby(["scene_class", "pair", "speed"], sort=False):
        if speed == 0:
            continue
        theirs = runs[(runs["scene_class"] == name) & (runs["controller"] == pair)
                      & (runs["speed"] == speed)]  # fmt: skip
        if theirs.empty:
            continue
        both = mine.merge(theirs, on=["scene", "start", "cluster"], suffixes=("_t", "_f"),
                          validate="one_to_one")  # fmt: skip
        row = {"scene_class": name, "controller": both["controller_t"].iloc[0], "pair": pair,
               "speed": speed, "n": len(both), "fields": both["cluster"].nunique()}  # fmt: skip
        for column in ("success", "collided"):
            d = both[f"{column}_t"].astype(float) - both[f"{column}_f"].astype(float)
            diff, lo, hi, _ = cluster_mean_interval(both["cluster"], d, n_resamples=RESAMPLES,
                                                    seed=SEED)  # fmt: skip
            per_field = d.groupby(both["cluster"]).mean()
            row |= {f"{column}_frozen": both[f"{column}_f"].mean(),
                    f"{column}_timed": both[f"{column}_t"].mean(), column: diff,
                    f"{column}_lo": lo, f"{column}_hi": hi,
                    f"{column}_better": int((per_field > 0).sum()),
                    f"{column}_worse": int((per_field < 0).sum()),
                    f"p_{column}": cluster_signed_rank(both["cluster"], d)}  # fmt: skip
        rows.append(row)
    table = pd.DataFrame(rows)
    if len(table):
        for column in ("p_success", "p_collided"):
            table[column] = holm(table[column].to_numpy(float))
    return table


def _interval(row, column: str) -> str:
    lo, hi = row[f"{column}_lo"], row[f"{column}_hi"]
    if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
        return f"{_pp(row[column])} [{_pp(lo)}, {_pp(hi)}]"
    if row[column] != 0:  # no spread to resample: the same difference in every field
        return f"{_pp(row[column])} (every field)"
    return _pp(row[column])


def _side(row, column: str = "success") -> int:
    """+1 (-1): the difference is above (below) zero in its field-resampled interval, or,
    with no spread to resample, the same sign in every field; 0 otherwise."""
    lo, hi, fields = row[f"{column}_lo"], row[f"{column}_hi"], row["fields"]
    if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
        return 1 if lo > 0 else (-1 if hi < 0 else 0)
    if row[f"{column}_better"] == fields:
        return 1
    return -1 if row[f"{column}_worse"] == fields else 0


def speed_matrix(runs: pd.DataFrame) -> list[str]:
    """One class's controllers by speed: success / collision rates (the intervals are in
    the figure)."""
    speeds = sorted(runs["speed"].unique())
    counts = runs.groupby(["controller", "speed"], sort=False)
    rates = counts[["success", "collided"]].mean()
    lines = [
        "| controller | reading | " + " | ".join(f"speed {_speed(s)}" for s in speeds) + " |",
        "|---|---|" + "---|" * len(speeds),
    ]
    reading = runs.groupby("controller", sort=False)["reading"].first()
    for name in dict.fromkeys(runs["controller"]):
        cells = []
        for s in speeds:
            r = rates.loc[(name, s)]
            cells.append(f"{_pct(r['success'])} / {_pct(r['collided'])}")
        lines.append(f"| {name} | {reading[name]} | " + " | ".join(cells) + " |")
    return lines


def buys_lines(table: pd.DataFrame) -> list[str]:
    """The table of what the term buys, and one computed line per method: where the
    field-resampled interval of the success difference lies above or below zero."""
    lines = [
        "| class | with the term | speed | success: frozen -> term | difference, pp [95%] | "
        "fields better / worse | p | collision: frozen -> term | difference, pp [95%] | p |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table.to_dict("records"):
        lines.append(
            f"| {r['scene_class']} | {r['controller']} | {_speed(r['speed'])} | "
            f"{_pct(r['success_frozen'])} -> {_pct(r['success_timed'])} | "
            f"{_interval(r, 'success')} | {r['success_better']} / {r['success_worse']} of "
            f"{r['fields']} | {fmt_p(r['p_success'])} | {_pct(r['collided_frozen'])} -> "
            f"{_pct(r['collided_timed'])} | {_interval(r, 'collided')} | "
            f"{fmt_p(r['p_collided'])} |"
        )
    lines.append("")
    for name, g in table.groupby("controller", sort=False):
        rows = g.to_dict("records")
        up = [f"{r['scene_class']} {_speed(r['speed'])}" for r in rows if _side(r) > 0]
        down = [f"{r['scene_class']} {_speed(r['speed'])}" for r in rows if _side(r) < 0]
        said = []
        if up:
            said.append(f"higher success at {', '.join(up)}")
        if down:
            said.append(f"lower success at {', '.join(down)}")
        rest = len(g) - len(up) - len(down)
        if rest:
            said.append(f"no difference outside its interval at the other {rest} of "
                        f"{len(g)}")  # fmt: skip
        pair = g["pair"].iloc[0]
        lines.append(f"- **{name}** against **{pair}**: " + "; ".join(said) + ".")
    smallest = float(np.nanmin(table["p_success"])) if len(table) else math.nan
    lines += [
        "",
        f"With {int(table['fields'].max()) if len(table) else 0} fields a level, the "
        "signed-rank p across fields cannot fall below "
        f"{_floor_p(int(table['fields'].max()) if len(table) else 0)} before the Holm "
        f"adjustment; the smallest adjusted p here is {fmt_p(smallest)}. The intervals are "
        f"95% each and unadjusted: of these {len(table)} levels about "
        f"{0.05 * len(table):.1f} would exclude 0 by chance if no term did anything, and the "
        "levels are not independent (a class's speeds share its fields' geometry). A level "
        "where every field moved alike, or whose interval excludes 0 by far, carries a "
        "reading; one whose interval barely excludes 0 does not. More fields "
        "(`python -m cdfbench dynamic --fields N`) narrow them.",
    ]
    return lines


def _floor_p(fields: int) -> str:
    """The exact two-sided signed-rank test's smallest p with ``fields`` nonzero means."""
    return fmt_p(2.0 / 2**fields) if fields else "-"


def swap_lines(swap: pd.DataFrame) -> list[str]:
    """The multi-agent swap: per controller and number of agents, how many circles every
    agent reached with no contact, how many had a contact, the median time of the
    successes and the smallest gap between two bodies (counts: a few circles a cell)."""
    counts = sorted(swap["agents"].unique())
    n = swap.groupby(["controller", "agents"])["instance"].nunique().max()
    lines = [
        "### Multi-agent position swap",
        "",
        f"N agents (body radius {_num(SWAP_BODY)}) start on a circle, seeded jitter of the "
        "angles, and each goes to the antipode; every agent runs the same controller and sees "
        "the others as moving circles, with their last velocities for a controller with the "
        "time term (decision H24). Success: every agent reached with no two bodies touching. "
        f"Cells: all reached / contact / neither (a timeout, or an error), of {n} circles; "
        "then the median time of the successes and the smallest gap between two bodies over "
        "every circle.",
        "",
        "| controller | " + " | ".join(f"{a} agents" for a in counts) + " |",
        "|---|" + "---|" * len(counts),
    ]
    for name in dict.fromkeys(swap["controller"]):
        cells = []
        for a in counts:
            g = swap[(swap["controller"] == name) & (swap["agents"] == a)]
            ok, hit = int((g["status"] == "reached").sum()), int((g["status"] == "collision").sum())
            median = g.loc[g["status"] == "reached", "time"].median()
            took = f"{median:.1f} s" if math.isfinite(median) else "-"
            gap = _num(g["min_clearance"].min(), ".3f")
            cells.append(f"{ok} / {hit} / {len(g) - ok - hit}; {took}; gap {gap}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _untuned(runs: pd.DataFrame) -> list[str]:
    """The controllers with something to tune that ran with their defaults."""
    from cdfbench.controllers.registry import spec_of

    return [name for name, g in runs.groupby("controller", sort=False)
            if (g["params"] == "{}").all() and spec_of(name).tuning]  # fmt: skip


def _header(runs: pd.DataFrame, speeds) -> str:
    """The section's opening paragraph: the design, as the runs show it."""
    fields, size = (
        runs.groupby(["scene_class", "speed", "controller"])["scene"].agg(["nunique", "size"]).min()
    )
    tuned = (runs["params"] != "{}").any()
    if tuned:
        how = "with the parameters it chose on the study's static random training fields"
        untuned = _untuned(runs)
        if untuned:
            notes = "".join(f"; {CAVEATS[c]}" for c in untuned if c in CAVEATS)
            how += (f" ({', '.join(untuned)}: {'its' if len(untuned) == 1 else 'their'} "
                    f"defaults, which the static study does not tune{notes})")  # fmt: skip
    else:
        how = "with its defaults (no tuned parameters were found)"
    return (
        f"The moving classes at obstacle speeds {', '.join(map(_speed, speeds))} times the "
        f"robot's speed bound (0: the same scenes with the obstacles still), {fields} fields "
        f"of {size // max(fields, 1)} starts per class, speed and controller, the same starts "
        "for every controller; a run ends at a contact, at the goal or at the horizon (no "
        "stall rule here: waiting for an obstacle to pass is a way through). Each controller "
        f"runs {how}, and nothing is tuned on moving scenes. The **frozen** reading sees each "
        "obstacle static where it is at each step (decision H22); a controller **with the "
        "time term** (`_tv`) adds the obstacles' velocities to its rows (H23) and runs with "
        "its frozen parent's parameters, so the pair differs by the term alone. Cells: "
        "success / collision; the figures give 95% intervals that resample fields."
    )


def write_dynamic_report(runs_csv, out: Path, *, figures=(), swap=None, formats=("png",),
                         dpi=150) -> Path:  # fmt: skip
    """``out`` (``reports/dynamic.md``) from the runs, with the success-against-speed figure
    of each class and the ``figures`` (paths with the obstacles' tracks, animations: (title,
    file name) pairs, already written beside it in ``figures/``)."""
    out = Path(out)
    fig_dir = out.parent / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    runs = pd.read_csv(runs_csv)
    speeds = sorted(set(runs["speed"]))
    lines = ["## Moving obstacles", "", _header(runs, speeds), ""]
    for name, group in runs.groupby("scene_class", sort=False):
        lines += [f"### {TITLES.get(name, name)}", "", *speed_matrix(group), ""]
        view = group.drop(columns=["scene_class", "reading", "pair"])
        summary = summarise(view)
        kinds = group.groupby("controller")[["reading", "pair"]].first()
        summary = summary.join(kinds, on="controller")
        fig = plot_pairs(summary, f"{name}: success against the obstacles' speed, each "
                         "method frozen beside its time term")  # fmt: skip
        stem = save_figure(fig, fig_dir, f"dynamic_{name}", formats, dpi)
        lines += [f"![{name} against speed](figures/{stem})", ""]
    table = buys(runs)
    if len(table):
        lines += [
            "### What the time term buys",
            "",
            "Each method with the term minus its frozen reading on the same starts, at every "
            "speed above 0. p: the signed-rank test across fields (each field's mean "
            "difference once), Holm-adjusted over the column. Below, higher (lower) means "
            "the field-resampled interval lies above (below) zero, or, where every field "
            "moved alike and there is no spread to resample, that every field moved so.",
            "",
            *buys_lines(table),
            "",
        ]
    if swap is not None:
        lines += swap_lines(pd.read_csv(swap))
    for title, stem in figures:
        lines += [f"### {title}", "", f"![{title}](figures/{stem})", ""]
    write_section(
        out,
        "\n".join(lines),
        title="Moving obstacles",
        summary="crossing, oncoming and crowd traffic, the multi-agent swap; what the time "
        "term buys",
        place="part",
        order=35,
    )
    return out


__all__ = ["buys", "write_dynamic_report"]
