"""The robustness section: rates by perturbation level with scene-resampled intervals, the
level where each controller's collision rate first passes 1%, paired differences against
QP-CDF at each level, and the figures of collision and success against the level.

Everything here is computed from the runs written by
:func:`cdfbench.studies.robustness.run_robustness`; nothing is typed in by hand.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from cdfbench.bench.difficulty import FEATURES
from cdfbench.report.paired import cluster_mean_interval, cluster_signed_rank, holm, mcnemar_exact
from cdfbench.report.plots import save_figure
from cdfbench.report.sections import write_section
from cdfbench.report.study_tables import (
    EQUAL_RATES,
    RESAMPLES,
    SEED,
    _pct,
    _pp,
    fmt_p,
    is_planner,
)

REFERENCE = "qp_cdf"
THRESHOLD = 0.01
EXPLAIN_WINDOW = 10  # as cdfbench.studies.robustness (the report may not import studies)
NOT_LEVELS = {"suite", "controller", "scene", "field", "start", "status", "time_to_goal",
              "min_clearance", "path_length", "control_effort", "n_steps", "step_time_us",
              "solver", "params", "success", "collided", "depth", "cluster", *FEATURES}  # fmt: skip


def level_columns(runs: pd.DataFrame) -> list[str]:
    """The swept parameters: the columns that are not run metrics, in sweep order."""
    return [c for c in runs.columns if c not in NOT_LEVELS]


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (level, controller): success, collision and unfinished (stalled or
    timed out) rates with 95% intervals that resample scenes, the deepest and median
    penetration of the collisions, and the median time to goal of the successes."""
    levels = level_columns(runs)
    rows = []
    for key, g in runs.groupby([*levels, "controller"], sort=False):
        row = dict(zip([*levels, "controller"], key))
        row |= {"n": len(g), "clusters": g["cluster"].nunique()}
        for column in ("success", "collided", "unfinished"):
            unfinished = g["status"].isin(["stalled", "timeout"])
            values = unfinished if column == "unfinished" else g[column]
            mean, lo, hi, _ = cluster_mean_interval(
                g["cluster"], values.astype(float), n_resamples=RESAMPLES, seed=SEED, rate=True
            )
            row |= {column: mean, f"{column}_lo": lo, f"{column}_hi": hi}
        hits = g.loc[g["collided"], "depth"]
        row["depth_max"] = float(hits.max()) if len(hits) else 0.0
        row["depth_median"] = float(hits.median()) if len(hits) else 0.0
        row["time_success_median"] = float(g.loc[g["success"], "time_to_goal"].median())
        rows.append(row)
    return pd.DataFrame(rows)


def first_crossing(summary: pd.DataFrame, threshold: float = THRESHOLD) -> pd.DataFrame:
    """Per controller (and value of a second swept parameter): the smallest level of the
    first parameter at which the collision rate exceeds ``threshold``, with the rate there
    and at the level below (NaN where it never does)."""
    levels = level_columns_of_summary(summary)
    numeric = [c for c in levels if c in sizes(summary)]
    if not numeric:  # the integrator, a model error: no size to grow
        return pd.DataFrame()
    first = numeric[0]
    rest = [c for c in levels if c != first]
    rows = []
    for key, g in summary.groupby([*rest, "controller"], sort=False):
        g = g.sort_values(first)
        over = g[g["collided"] > threshold]
        row = dict(zip([*rest, "controller"], key if isinstance(key, tuple) else (key,)))
        if len(over):
            at = over.iloc[0]
            below = g[g[first] < at[first]]
            row |= {
                "level": at[first],
                "collided": at["collided"],
                "collided_lo": at["collided_lo"],
                "collided_hi": at["collided_hi"],
                "below": below[first].iloc[-1] if len(below) else math.nan,
                "collided_below": below["collided"].iloc[-1] if len(below) else math.nan,
            }
        else:
            row |= {"level": math.nan, "highest_tried": g[first].max(),
                    "collided": g["collided"].iloc[-1]}  # fmt: skip
        rows.append(row)
    return pd.DataFrame(rows)


def level_columns_of_summary(summary: pd.DataFrame) -> list[str]:
    stats = {"controller", "n", "clusters", "depth_max", "depth_median", "time_success_median"}
    stats |= {f"{c}{s}" for c in ("success", "collided", "unfinished") for s in ("", "_lo", "_hi")}
    return [c for c in summary.columns if c not in stats]


def sizes(frame: pd.DataFrame) -> list[str]:
    """The swept parameters that are sizes of a perturbation (larger: more perturbed):
    noise, disturbance, hold, delay and dt; not the integrator, nor a model error, whose
    nominal value (1) sits inside its range."""
    grown = ("measurement_noise", "disturbance", "control_period", "control_delay", "dt")
    return [c for c in frame.columns if c.split(".")[0] in grown]


def paired_against(runs: pd.DataFrame, reference: str = REFERENCE) -> pd.DataFrame:
    """At each level, ``reference`` against every other controller on the same starts:
    the difference in success and in collision rate (pp, scene-resampled intervals) and
    McNemar's exact p on each (the pairs) and the signed-rank p across scenes (each
    scene's mean difference once: the test that respects the clustering), all
    Holm-adjusted over the table."""
    levels = level_columns(runs)
    key = ["scene", "start"]
    rows = []
    for level, g in runs.groupby(levels, sort=False):
        level = level if isinstance(level, tuple) else (level,)
        mine = g[g["controller"] == reference]
        if mine.empty:
            continue
        for other in [c for c in dict.fromkeys(g["controller"])
                      if c != reference and not is_planner(c)]:  # fmt: skip
            theirs = g[g["controller"] == other]
            pairs = mine.merge(theirs, on=[*key, "cluster"], suffixes=("_a", "_b"),
                               validate="one_to_one")  # fmt: skip
            row = dict(zip(levels, level)) | {"against": other, "n": len(pairs)}
            for column in ("success", "collided"):
                a, b = pairs[f"{column}_a"].to_numpy(bool), pairs[f"{column}_b"].to_numpy(bool)
                diff, lo, hi, _ = cluster_mean_interval(
                    pairs["cluster"], a.astype(float) - b, n_resamples=RESAMPLES, seed=SEED
                )
                row |= {column: diff, f"{column}_lo": lo, f"{column}_hi": hi,
                        f"p_{column}": mcnemar_exact(a, b)["p"],
                        f"p_{column}_scenes": cluster_signed_rank(pairs["cluster"],
                                                                  a.astype(float) - b)}  # fmt: skip
            rows.append(row)
    table = pd.DataFrame(rows)
    if len(table):
        columns = ["p_success", "p_success_scenes", "p_collided", "p_collided_scenes"]
        p = table[columns].to_numpy(float).ravel()
        table[columns] = holm(p).reshape(-1, len(columns))
    return table


def plot_rates(summary: pd.DataFrame, title: str):
    """Collision and success rates against the first swept parameter, one line per
    controller (and per value of a second), with the scene-resampled 95% intervals."""
    from matplotlib.figure import Figure

    from cdfbench.report.plots import controller_colour, controller_dash
    from cdfbench.report.study_figures import figure_legend

    levels = level_columns_of_summary(summary)
    first, rest = levels[0], levels[1:]
    fig = Figure(figsize=(9.0, 3.9), layout="constrained")
    axes = fig.subplots(1, 2)
    values = sorted(summary[first].unique(), key=_order)
    position = {v: i for i, v in enumerate(values)}
    for key, g in summary.groupby([*rest, "controller"], sort=False):
        key = key if isinstance(key, tuple) else (key,)
        label, controller = " ".join(str(k) for k in key), key[-1]
        # the defaults beside the tuned: the same colour and dash, hollow and lighter
        default = dict(zip(rest, key)).get("setting") == "defaults"
        look = {"mfc": "white", "alpha": 0.55, "marker": "s"} if default else {"marker": "o"}
        g = g.sort_values(first, key=lambda s: s.map(position))
        x = g[first].map(position).to_numpy(float)
        for ax, column in zip(axes, ("collided", "success")):
            mean = g[column].to_numpy(float)
            low = np.nan_to_num(mean - g[f"{column}_lo"].to_numpy(float))
            high = np.nan_to_num(g[f"{column}_hi"].to_numpy(float) - mean)
            ax.errorbar(
                x,
                mean,
                yerr=[low, high],
                ms=3,
                **look,
                capsize=3,
                label=label,
                color=controller_colour(controller),
                ls=controller_dash(controller),
            )
    for ax, name in zip(axes, ("collision rate", "success rate")):
        ax.set_xticks(range(len(values)), [str(v) for v in values])
        ax.set(xlabel=first, ylabel=name, ylim=(-0.03, 1.03))
        ax.grid(alpha=0.3)
    axes[0].axhline(THRESHOLD, color="0.5", lw=0.8, ls=":")
    fig.suptitle(title, fontsize=9)
    figure_legend(fig)
    return fig


def _order(value):
    return (0, float(value)) if isinstance(value, int | float) else (1, str(value))


def _cell(row, column: str, fmt=_pct) -> str:
    lo, hi = row[f"{column}_lo"], row[f"{column}_hi"]
    if math.isfinite(lo) and math.isfinite(hi) and lo < hi:  # a zero-width one says nothing
        return f"{fmt(row[column])} [{fmt(lo).rstrip('%')}, {fmt(hi)}]"
    return fmt(row[column])


def _time(x: float) -> str:
    return f"{x:.2f}" if math.isfinite(x) else "-"


def sweep_markdown(runs: pd.DataFrame, figure: str | None, explained=None,
                   title: str | None = None) -> list[str]:  # fmt: skip
    """The markdown of one sweep (its runs as written by ``run_robustness``, and the
    replayed collisions of ``seen_inside`` if given), under ``title`` (default: the suite
    and the swept parameters)."""
    summary = summarise(runs)
    levels = level_columns(runs)
    suite = runs["suite"].iloc[0]
    groups = runs.groupby([*levels, "controller"], sort=False)
    sizes_ = groups.size()
    starts = {key: frozenset(zip(g["scene"], g["start"])) for key, g in groups}
    per_level: dict = {}
    for key, pairs in starts.items():
        per_level.setdefault(key[:-1], set()).add(pairs)
    shared = all(len(v) == 1 for v in per_level.values())
    across = len({next(iter(v)) for v in per_level.values()}) == 1
    same = ("the same for every controller" + (" and every level" if across else " at each level")
            if shared else "NOT the same for every controller")  # fmt: skip
    count = f"{sizes_.iloc[0]}" if sizes_.nunique() == 1 else f"{sizes_.min()}-{sizes_.max()}"
    scenes = groups["scene"].nunique().max()
    by_start = runs["scene"].nunique() == 1 and (runs["cluster"] == runs["start"]).all()
    unit = "starts" if by_start else "scenes"
    rule = EQUAL_RATES.replace("cluster", unit[:-1])
    resampling = (f"intervals are 95%, resampling {unit} ({rule})" if runs["cluster"].nunique() > 1
                  else "no intervals (one scene)")  # fmt: skip
    lines = [
        title or f"### {suite}: {' x '.join(levels)}",
        "",
        f"{count} starts per level and controller"
        + (f" ({scenes} scenes)" if unit == "scenes" else "")
        + f", {same}; {resampling}. Depth: how far the point went "
        "inside on the step that touched (the run stops there); time: the median of each "
        "controller's own successes.",
        "",
        "| "
        + " | ".join(levels)
        + " | controller | success | collision | stalled or timed out | depth: "
        "deepest, median | median time to goal [s] |",
        "|" + "---|" * (len(levels) + 6),
    ]
    for r in summary.to_dict("records"):
        lines.append(
            "| " + " | ".join(str(r[c]) for c in levels) + f" | {r['controller']} | "
            f"{_cell(r, 'success')} | {_cell(r, 'collided')} | {_pct(r['unfinished'])} | "
            f"{r['depth_max']:.3g}, {r['depth_median']:.3g} | {_time(r['time_success_median'])} |"
        )
    crossing = first_crossing(summary)
    first = next((c for c in levels if c in sizes(summary)), None) if len(crossing) else None
    if first is not None:
        lines += ["", f"Where the collision rate first exceeds {100 * THRESHOLD:g}%:", ""]
    for r in crossing.to_dict("records"):
        where = "".join(f" ({c} = {r[c]})" for c in levels if c != first)
        if math.isfinite(r["level"]) and math.isfinite(r["below"]):
            lines.append(
                f"- **{r['controller']}**{where}: at {first} = {r['level']} "
                f"({_cell(r, 'collided')}; {_pct(r['collided_below'])} at {r['below']})"
            )
        elif math.isfinite(r["level"]):
            lines.append(
                f"- **{r['controller']}**{where}: already at the lowest level, {first} = "
                f"{r['level']} ({_cell(r, 'collided')})"
            )
        else:
            lines.append(
                f"- **{r['controller']}**{where}: not up to {first} = {r['highest_tried']} "
                f"({_pct(r['collided'])} there)"
            )
    table = paired_against(runs)
    if len(table):
        lines += [
            "",
            f"{REFERENCE} minus each other controller on the same starts (pp). p: McNemar's "
            "exact test on the pairs / the signed-rank test across scenes (each scene once), "
            "Holm-adjusted together over every p of the table (so the scene-level ones, the "
            "fewer the scenes, rarely survive):",
            "",
            "| " + " | ".join(levels) + " | against | success | p | collision | p |",
            "|" + "---|" * (len(levels) + 5),
        ]
        for r in table.to_dict("records"):
            lines.append(
                "| " + " | ".join(str(r[c]) for c in levels) + f" | {r['against']} | "
                f"{_cell(r, 'success', _pp)} | {fmt_p(r['p_success'])} / "
                f"{fmt_p(r['p_success_scenes'])} | {_cell(r, 'collided', _pp)} | "
                f"{fmt_p(r['p_collided'])} / {fmt_p(r['p_collided_scenes'])} |"
            )
    if explained is not None and len(explained):
        level = " and ".join(f"{c} = {explained[c].iloc[0]}" for c in levels)
        lines += [
            "",
            f"Why they collided at {level}: collisions replayed one at a time, recording "
            f"what each control update saw and the true state then (the last {EXPLAIN_WINDOW} "
            "updates before the contact):",
            "",
        ]
        for r in explained.to_dict("records"):
            share = r["towards_share"]
            towards = ""
            if math.isfinite(share):
                towards = (f"; of the updates that saw it inside, {100 * share:.0f}% pushed "
                           "further in (towards that obstacle's centre from the true "
                           "position)")  # fmt: skip
            lines.append(
                f"- **{r['controller']}**: {r['seen_inside']} of {r['replayed']} replayed "
                f"collisions (of {r['collisions']}) saw a state inside an obstacle{towards}."
            )
    if figure:
        lines += ["", f"![{suite} {' x '.join(levels)}](figures/{figure})"]
    return lines + [""]


def write_robustness_report(paths, out: Path, *, formats=("png",), dpi=150) -> Path:
    """The robustness section, at ``out``, from the sweeps' runs CSVs ``paths``; its
    figures go to ``figures/`` beside it."""
    out = Path(out)
    reports_dir = out.parent
    fig_dir = reports_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    lines = [
        "## Robustness",
        "",
        "Each sweep's scenes run again with the state the controller sees perturbed, the "
        "plant pushed, the model wrong, the control held or late, or the integration "
        "changed (`python -m cdfbench robustness`, `docs/robustness.md`). Every controller "
        "meets the same draws on the same start, so each level is paired. With the study's "
        "tuned parameters each controller runs twice, tuned and with its defaults (the "
        "`setting` column; hollow markers in the figures), so a tuning that bought speed with "
        "margin shows (decision V3).",
        "",
    ]
    for path in paths:
        runs = pd.read_csv(path)
        if runs.empty:
            continue
        levels = level_columns(runs)
        stem = f"robustness_{path.stem}"
        title = f"{runs['suite'].iloc[0]}: {' x '.join(levels)}"
        name = save_figure(plot_rates(summarise(runs), title), fig_dir, stem, formats, dpi)
        explained = path.parent / (path.name.removesuffix(".csv") + ".collisions.csv")
        table = pd.read_csv(explained) if explained.exists() else None
        lines += sweep_markdown(runs, name, table)
    write_section(
        out,
        "\n".join(lines),
        title="Robustness",
        summary="measurement noise and time step",
        place="part",
        order=50,
    )
    return out


__all__ = ["first_crossing", "paired_against", "summarise", "write_robustness_report"]
