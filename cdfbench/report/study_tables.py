"""The study's tables and its generated findings, computed from ``results/study/``.

Per system, never pooled: each controller's rates and times with intervals that resample
scenes (fields), then QP-CDF against each other controller on the same (scene, start)
pairs: McNemar's exact test on the discordant pairs, the Wilcoxon signed-rank test and the
Hodges-Lehmann shift on the pairs both reached, Holm's correction within a table, and the
minimum detectable difference at the table's n. Every number of the findings comes from
these tables.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from cdfbench.report.paired import (
    cluster_bootstrap,
    cluster_mean_interval,
    cluster_signed_rank,
    hodges_lehmann,
    holm,
    mcnemar_exact,
    minimum_detectable_difference,
    wilcoxon_paired,
)

REFERENCE = "qp_cdf"
BARRIER_REFERENCE = "clf_cbf_qp"  # the established filter: the baselines' second table
NEW_BASELINES = ("clf_cbf_qp_rotated", "apf", "nav_fn", "nominal", "grad_rho")
SETTINGS = ("defaults", "tuned")
METRICS = {  # paired continuous metrics: column -> (label, unit)
    "time_to_goal": ("time to goal", "s"),
    "min_clearance": ("min clearance", "state units"),
    "path_length": ("path length", "state units"),
    "control_effort": ("control effort", "input^2 s"),
}
RESAMPLES, HL_RESAMPLES, SEED = 2000, 1000, 0
PAIR_KEY = ["scene", "start"]


def fmt_p(p: float) -> str:
    if not math.isfinite(p):
        return "-"
    if p < 1e-300:
        return "< 1e-300"
    return f"{p:.1e}" if p < 1e-3 else f"{p:.3f}"


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%" if math.isfinite(x) else "-"


def _pp(x: float) -> str:
    return f"{100 * x:+.1f}" if math.isfinite(x) else "-"


def _num(x: float, spec: str = ".3g") -> str:
    return format(x, spec) if math.isfinite(x) else "-"


def controller_summary(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (controller, setting) of one system's runs."""
    rows = []
    for (name, setting), g in runs.groupby(["controller", "setting"], sort=False):
        row = {
            "controller": name,
            "setting": setting,
            "n": len(g),
            "clusters": g["cluster"].nunique(),
        }
        for column in ("success", "collided", "time_charged", "spl"):
            mean, lo, hi, _ = cluster_mean_interval(
                g["cluster"],
                g[column].astype(float),
                n_resamples=RESAMPLES,
                seed=SEED,
                rate=column in ("success", "collided"),
            )
            row |= {column: mean, f"{column}_lo": lo, f"{column}_hi": hi}
        reached = g[g["success"]]
        row["n_success"] = len(reached)
        row["time_success_median"] = float(reached["time_to_goal"].median())
        for column in ("min_clearance", "path_length", "control_effort"):
            row[f"{column}_median"] = float(g[column].median())
        row["step_time_us"] = float(g.groupby("scene")["step_time_us"].first().median())
        row["solver"] = g["solver"].iloc[0]
        rows.append(row)
    return pd.DataFrame(rows)


def _pairs(runs: pd.DataFrame, a: str, b: str, setting_a: str, setting_b: str) -> pd.DataFrame:
    left = runs[(runs["controller"] == a) & (runs["setting"] == setting_a)]
    right = runs[(runs["controller"] == b) & (runs["setting"] == setting_b)]
    columns = PAIR_KEY + ["cluster", "success", *METRICS]
    return left[columns].merge(right[columns], on=PAIR_KEY + ["cluster"], suffixes=("_a", "_b"))


# how a rate's interval is made where the bootstrap has no spread (paired.cluster_mean_interval)
EQUAL_RATES = ("where a rate is 0% or 100% in every cluster, the exact (Clopper-Pearson) "
               "interval with each cluster counted once; where every cluster has the same "
               "other rate, none is printed")  # fmt: skip
# the systems a heading law drives: its guard caps the speed at every obstacle (C6, BI4)
GUARDED = {
    name: " (the heading law's guard caps the speed at every obstacle: on this system safety "
    "is the guard's, not the controller's; decisions C6, BI4)"
    for name in ("dubins", "dubins_random_heading", "bicycle")
}


def compare(pairs: pd.DataFrame) -> dict:
    """The paired statistics of a against b (rows of :func:`_pairs`)."""
    a_success, b_success = pairs["success_a"].to_numpy(bool), pairs["success_b"].to_numpy(bool)
    test = mcnemar_exact(a_success, b_success)
    diff, lo, hi, se = cluster_mean_interval(
        pairs["cluster"], a_success.astype(float) - b_success, n_resamples=RESAMPLES, seed=SEED
    )
    row = {
        "n": test["n"],
        "success_a": float(a_success.mean()),
        "success_b": float(b_success.mean()),
        "difference": diff,
        "difference_lo": lo,
        "difference_hi": hi,
        # no spread (no discordant pair in any resample): no power statement to make
        "mdd": minimum_detectable_difference(se) if se > 0 else math.nan,
        "a_only": test["a_only"],
        "b_only": test["b_only"],
        "p_success": test["p"],
        "p_success_fields": cluster_signed_rank(
            pairs["cluster"], a_success.astype(float) - b_success
        ),
    }
    both = pairs[pairs["success_a"] & pairs["success_b"]]
    for column in METRICS:
        d = (both[f"{column}_a"] - both[f"{column}_b"]).to_numpy(float)
        result = wilcoxon_paired(both[f"{column}_a"], both[f"{column}_b"])
        lo = hi = math.nan
        if both["cluster"].nunique() >= 2 and d.size:
            lo, hi = cluster_bootstrap(both["cluster"], d, hodges_lehmann,
                                       n_resamples=HL_RESAMPLES, seed=SEED)  # fmt: skip
        row |= {
            f"{column}_pairs": result["pairs"],
            f"{column}_shift": result["shift"],
            f"{column}_lo": lo,
            f"{column}_hi": hi,
            f"p_{column}": result["p"],
            f"p_{column}_fields": cluster_signed_rank(both["cluster"], d),
        }
    return row


def paired_table(runs: pd.DataFrame, setting: str, reference: str = REFERENCE,
                 against=None) -> pd.DataFrame:  # fmt: skip
    """``reference`` (QP-CDF) against every other controller of one system (or those of
    ``against``) at ``setting``, Holm-adjusted over every p-value of the table."""
    others = [c for c in dict.fromkeys(runs["controller"]) if c != reference]
    if against is not None:
        others = [c for c in others if c in against]
    rows = [{"against": b, **compare(_pairs(runs, reference, b, setting, setting))} for b in others]
    if not rows:
        return pd.DataFrame()
    table = pd.DataFrame(rows)
    _holm_columns(table, P_COLUMNS)
    return table


P_COLUMNS = [
    "p_success",
    "p_success_fields",
    *(f"p_{c}" for c in METRICS),
    *(f"p_{c}_fields" for c in METRICS),
]


def tuning_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Each controller's tuned rows against its defaults (the same starts)."""
    rows = [
        {"controller": c, **compare(_pairs(runs, c, c, "tuned", "defaults"))}
        for c in dict.fromkeys(runs["controller"])
    ]
    if not rows:
        return pd.DataFrame()
    table = pd.DataFrame(rows)
    _holm_columns(table, P_COLUMNS)
    return table


def _holm_columns(table: pd.DataFrame, columns: list[str]) -> None:
    if not len(table):
        return
    flat = table[columns].to_numpy(float).ravel()
    finite = np.isfinite(flat)
    adjusted = np.full(flat.size, np.nan)
    adjusted[finite] = holm(flat[finite])
    for k, column in enumerate(columns):
        table[f"{column}_holm"] = adjusted.reshape(len(table), len(columns))[:, k]


def _interval(row, column, fmt) -> str:
    lo, hi = row[f"{column}_lo"], row[f"{column}_hi"]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{fmt(row[column])} [no interval]"
    return f"{fmt(row[column])} [{fmt(lo)}, {fmt(hi)}]"


def _pp_interval(row, column: str = "difference") -> str:
    """A difference in points with its interval, or why it has none."""
    if math.isfinite(row[f"{column}_lo"]):
        return f"{_pp(row[column])} pp [{_pp(row[f'{column}_lo'])}, {_pp(row[f'{column}_hi'])}]"
    return f"{_pp(row[column])} pp (no interval: no pair differs)"


def summary_markdown(summary: pd.DataFrame) -> list[str]:
    lines = [
        "| controller | setting | solver | n | success | collision | time to goal, median of "
        "successes [s] | time, failures at the horizon [s] | SPL | min clearance, median "
        "| path length, median | effort, median [input^2 s] | compute per step, median "
        "of scenes [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.to_dict("records"):
        lines.append(
            f"| {r['controller']} | {r['setting']} | {r['solver']} | {r['n']} | "
            f"{_interval(r, 'success', _pct)} | {_interval(r, 'collided', _pct)} | "
            f"{_num(r['time_success_median'])} ({r['n_success']}) | "
            f"{_interval(r, 'time_charged', _num)} | {_interval(r, 'spl', _num)} | "
            f"{_num(r['min_clearance_median'])} | {_num(r['path_length_median'])} | "
            f"{_num(r['control_effort_median'])} | {_num(r['step_time_us'])} |"
        )
    return lines


def _shift_cell(r, column) -> str:
    if not r[f"{column}_pairs"]:
        return "no pairs"
    return (
        f"{_num(r[f'{column}_shift'])} [{_num(r[f'{column}_lo'])}, {_num(r[f'{column}_hi'])}]"
        f" ({r[f'{column}_pairs']}), p {fmt_p(r[f'p_{column}_holm'])} / "
        f"{fmt_p(r[f'p_{column}_fields_holm'])}"
    )


def paired_markdown(table: pd.DataFrame, a: str = REFERENCE, label: str = "against") -> list[str]:
    head = " | ".join(f"{lab} [{unit}]" for lab, unit in METRICS.values())
    lines = [
        f"| {a} against | n | success {a} / other | difference [95% CI] (pp) | MDD (pp) | "
        f"discordant: {a} only / other only | McNemar p / fields p | {head} |",
        "|---|---|---|---|---|---|---|" + "---|" * len(METRICS),
    ]
    for r in table.to_dict("records"):
        cells = " | ".join(_shift_cell(r, c) for c in METRICS)
        lines.append(
            f"| {r[label]} | {r['n']} | {_pct(r['success_a'])} / {_pct(r['success_b'])} | "
            f"{_pp(r['difference'])} [{_pp(r['difference_lo'])}, {_pp(r['difference_hi'])}] | "
            f"{_num(100 * r['mdd'], '.1f')} | {r['a_only']} / {r['b_only']} | "
            f"{fmt_p(r['p_success_holm'])} / {fmt_p(r['p_success_fields_holm'])} | {cells} |"
        )
    return lines


def _label(setting: str, has_tuned: bool) -> str:
    return setting if has_tuned else "defaults"


def _success_test(r, unit: str) -> str:
    """The success comparison's tests: across clusters first (it counts each once), then
    McNemar's on the pairs, both Holm-adjusted."""
    return (
        f"signed-rank p = {fmt_p(r['p_success_fields_holm'])} across {unit}, McNemar p = "
        f"{fmt_p(r['p_success_holm'])} on the pairs (Holm)"
    )


CAUSE_WORDS = {
    "trap": "at a trap of rho",
    "boundary_equilibrium": "at a boundary equilibrium",
    "infeasible_sliding": "sliding along the infeasible set",
    "periodic_tail": "in a periodic tail",
    "creeping": "creeping (below 0.01 units/s at the horizon)",
    "solver_failure": "stopped by a failing solver",
    "moving_at_horizon": "still moving at the horizon",
    "stopped_elsewhere": "stopped elsewhere",
    "collision": "in a collision",
    "diverged": "diverged",
}


def causes_markdown(runs: pd.DataFrame) -> list[str]:
    """Failed runs by cause (docs/study.md, "Failure causes"), per controller and setting."""
    failed = runs[runs["status"] != "reached"]
    if not len(failed) or "failure_cause" not in failed:
        return []
    table = (
        failed.groupby(["controller", "setting"])["failure_cause"]
        .value_counts()
        .unstack(fill_value=0)
    )
    causes = list(table.columns)
    lines = [
        "| controller | setting | failed | "
        + " | ".join(c.replace("_", " ") for c in causes)
        + " |",
        "|---|---|---|" + "---|" * len(causes),
    ]
    for (controller, setting), row in table.iterrows():
        cells = " | ".join(str(int(row[c])) for c in causes)
        lines.append(f"| {controller} | {setting} | {int(row.sum())} | {cells} |")
    return lines


def _cause_finding(system: str, runs: pd.DataFrame, setting: str) -> list[str]:
    found = []
    for name, g in runs[(runs["setting"] == setting) & (runs["status"] != "reached")].groupby(
        "controller", sort=False
    ):
        counts = g["failure_cause"].value_counts()
        parts = ", ".join(f"{n} {CAUSE_WORDS.get(c, c)}" for c, n in counts.items())
        found.append(f"{name}'s {len(g):,} failed {system} runs ({setting}) ended: {parts}.")
    return found


def _tuned_is_default(runs: pd.DataFrame) -> set[str]:
    """The controllers whose tuned parameters are their defaults ({}): the two rows are one."""
    tuned = runs[runs["setting"] == "tuned"]
    return {c for c, g in tuned.groupby("controller") if set(g["params"]) == {"{}"}}


def system_findings(system: str, meta: dict, summary, paired, tuning, runs) -> list[str]:
    """One sentence per finding, each with its numbers, interval and test."""
    setting = "tuned" if "tuned" in set(summary["setting"]) else "defaults"
    fields = runs["cluster"].nunique()
    unit = "starts" if system == "duffing" else "fields"
    found = []
    rows = summary.set_index(["controller", "setting"])
    ref = rows.loc[(REFERENCE, setting)] if (REFERENCE, setting) in rows.index else None
    table = paired.get(setting)
    if ref is not None and table is not None and len(table):
        for r in table.to_dict("records"):
            other = rows.loc[(r["against"], setting)]
            found.append(
                f"On {r['n']:,} paired {system} starts ({fields:,} {unit}, seed "
                f"{meta['eval_seed']}, {setting} parameters), {r['against']} reached "
                f"{_interval(other, 'success', _pct)} and {REFERENCE} "
                f"{_interval(ref, 'success', _pct)}: {REFERENCE} minus {r['against']} "
                f"{_pp_interval(r)}; discordant pairs {r['a_only']} ({REFERENCE} only) vs "
                f"{r['b_only']} ({r['against']} only); {_success_test(r, unit)}"
                + (
                    f"; the design detects differences from {100 * r['mdd']:.1f} pp."
                    if math.isfinite(r["mdd"])
                    else "."
                )
            )
            if r["time_to_goal_pairs"]:
                found.append(
                    f"On the {r['time_to_goal_pairs']:,} {system} pairs both reached, "
                    f"{REFERENCE}'s time to goal minus {r['against']}'s is "
                    f"{_num(r['time_to_goal_shift'])} s [{_num(r['time_to_goal_lo'])}, "
                    f"{_num(r['time_to_goal_hi'])}] (Hodges-Lehmann; signed-rank p = "
                    f"{fmt_p(r['p_time_to_goal_fields_holm'])} across {unit}, "
                    f"{fmt_p(r['p_time_to_goal_holm'])} on the pairs); charging failures "
                    f"the horizon, the mean times are {_interval(ref, 'time_charged', _num)} s "
                    f"and {_interval(other, 'time_charged', _num)} s."
                )
    guarded = GUARDED.get(system, "")
    collided = summary[summary["collided"] > 0]
    same = _tuned_is_default(runs)  # its tuned row repeats the defaults' runs: said once
    for r in collided.to_dict("records"):
        if r["setting"] == "tuned" and r["controller"] in same:
            continue
        setting = "defaults, also chosen by tuning" if r["controller"] in same else r["setting"]
        found.append(
            f"{r['controller']} ({setting}) collided on {system} in "
            f"{_interval(r, 'collided', _pct)} of {r['n']:,} starts{guarded}."
        )
    if not len(collided):
        worst = summary["collided_hi"].max()
        bound = f" (each row's rate below {_pct(worst)}, 95%)" if math.isfinite(worst) else ""
        found.append(
            f"No controller collided on the {len(runs):,} {system} runs"
            f"{bound}, {summary['n'].iloc[0]:,} starts per row{guarded}."
        )
    if tuning is not None and len(tuning):
        for r in tuning.to_dict("records"):
            moved = r["a_only"] + r["b_only"] > 0
            if moved:
                found.append(
                    f"Tuning moved {r['controller']}'s {system} success from "
                    f"{_pct(r['success_b'])} to {_pct(r['success_a'])} ({_pp_interval(r)}; "
                    f"{_success_test(r, unit)})."
                )
            if r["min_clearance_pairs"] and abs(r["min_clearance_shift"]) > 0:
                found.append(
                    f"Tuning changed {r['controller']}'s {system} minimum clearance by "
                    f"{_num(r['min_clearance_shift'])} [{_num(r['min_clearance_lo'])}, "
                    f"{_num(r['min_clearance_hi'])}] state units and its time to goal by "
                    f"{_num(r['time_to_goal_shift'])} s [{_num(r['time_to_goal_lo'])}, "
                    f"{_num(r['time_to_goal_hi'])}] (Hodges-Lehmann, tuned minus defaults, "
                    f"{r['min_clearance_pairs']:,} pairs both reached)."
                )
    if "failure_cause" in runs:
        found += _cause_finding(system, runs, setting)
    crossing = runs[(runs["controller"] == REFERENCE) & (runs["setting"] == setting)]
    if len(crossing) and crossing["line_ring_overlap"].nunique() == 2:
        rate = crossing.groupby("line_ring_overlap")["success"].agg(["mean", "size"])
        found.append(
            f"{REFERENCE} ({setting}) reached {_pct(rate.loc[True, 'mean'])} of the "
            f"{int(rate.loc[True, 'size'])} {system} starts whose straight line to the goal "
            f"crosses an overlap of two sensing rings and {_pct(rate.loc[False, 'mean'])} "
            f"of the other {int(rate.loc[False, 'size'])}."
        )
    return found


def write_study_report(study_dir, reports_dir, *, formats=("png",), dpi=150) -> Path:
    """Write ``reports/study.md`` (findings, tables, figures) and ``reports/findings.md``
    from the study's files; return the path of study.md."""
    from cdfbench.report.plots import save_figure
    from cdfbench.report.study_figures import plot_difficulty, plot_pareto, plot_profiles

    study_dir, reports = Path(study_dir), Path(reports_dir)
    fig_dir = reports / "figures"
    runs = pd.read_csv(study_dir / "runs.csv")
    meta = json.loads((study_dir / "study.json").read_text())
    tuning_csv = study_dir / "tuning.csv"
    tuning = pd.read_csv(tuning_csv) if meta["tuned"] and tuning_csv.exists() else None
    size = meta["size"]
    for old in fig_dir.glob("study_*.*"):  # figures of an earlier study's systems
        old.unlink()
    findings, sections = [], []
    for system in dict.fromkeys(runs["system"]):
        sys_runs = runs[runs["system"] == system]
        summary = controller_summary(sys_runs)
        settings = [s for s in SETTINGS if s in set(sys_runs["setting"])]
        paired = {
            s: paired_table(sys_runs, s)
            for s in settings
            if REFERENCE in set(sys_runs["controller"])
        }
        tuned = tuning_table(sys_runs) if "tuned" in settings else None
        findings += system_findings(system, meta, summary, paired, tuned, sys_runs)
        clusters = sys_runs["cluster"].nunique()
        per = len(sys_runs) // max(1, len(summary))
        unit = "starts of the one scene" if system == "duffing" else "fields"
        sized = meta.get("sizes", {}).get(system, size)
        lines = [
            f"### {system}",
            "",
            f"{per:,} starts per row: "
            + (
                f"{sized['fields'] * sized['starts']:,} seeded starts of the paper's scene"
                if system == "duffing"
                else f"{sized['fields']} fields x {sized['starts']} starts"
            )
            + f", seed {meta['eval_seed']}. Intervals: 95% percentile bootstrap over the "
            f"{clusters} {unit} ({RESAMPLES} resamples); {EQUAL_RATES}.",
            "",
            *summary_markdown(summary),
            "",
        ]
        for setting, table in paired.items():
            if not len(table):
                continue
            lines += [
                f"Paired, {setting} parameters (differences are {REFERENCE} minus the other; "
                "metric columns: Hodges-Lehmann shift [bootstrap 95% CI over the "
                f"{unit}, {HL_RESAMPLES} resamples] (pairs both reached), p on the pairs / "
                f"across the {unit}; p-values Holm-adjusted within the table):",
                "",
                *paired_markdown(table),
                "",
            ]
        last = settings[-1]
        versus = [c for c in NEW_BASELINES if c in set(sys_runs["controller"])]
        if BARRIER_REFERENCE in set(sys_runs["controller"]) and versus:
            against_clf = paired_table(sys_runs, last, BARRIER_REFERENCE, versus)
            lines += [
                f"Paired, {last} parameters, {BARRIER_REFERENCE} against the other baselines "
                f"(differences are {BARRIER_REFERENCE} minus the other; columns as above):",
                "",
                *paired_markdown(against_clf, BARRIER_REFERENCE),
                "",
            ]
        mdds = [m for t in paired.values() if len(t) for m in t["mdd"] if math.isfinite(m)]
        if mdds:
            mdd = max(mdds)
            lines += [
                f"MDD: the smallest difference in success rate these {per:,} pairs detect at "
                "alpha 0.05 with power 0.8 by a Wald test with the field bootstrap's standard "
                "error (2.80 SE; '-' where no pair is discordant); at most "
                f"{100 * mdd:.1f} pp here: the {clusters} {unit}, not the {per:,} starts, set "
                "it. Each p cell gives the test on the pairs (McNemar; Wilcoxon) and then the "
                "signed-rank test across the fields, which counts a field once: where they "
                "disagree, the second and the intervals are the ones that respect the fields.",
                "",
            ]
        if tuned is not None and len(tuned):
            lines += [
                "Tuned against defaults, each controller on the same starts:",
                "",
                *paired_markdown(tuned.rename(columns={"controller": "c"}), "tuned", "c"),
                "",
            ]
        causes = causes_markdown(sys_runs)
        if causes:
            lines += [
                "Failed runs by cause (a trap of rho, a boundary equilibrium, sliding along the "
                "infeasible set, a periodic tail, creeping, moving, or stopped elsewhere; "
                "thresholds in `docs/study.md`):",
                "",
                *causes,
                "",
            ]
        shown = sys_runs[sys_runs["setting"] == settings[-1]]
        if system != "duffing":
            fig = plot_difficulty(shown, f"{system}: success by difficulty ({settings[-1]})")
            name = save_figure(fig, fig_dir, f"study_difficulty_{system}", formats, dpi)
            lines += [f"![difficulty {system}](figures/{name})", ""]
        fig = plot_profiles(_profiles(shown), f"{system}: performance profiles ({settings[-1]})")
        name = save_figure(fig, fig_dir, f"study_profiles_{system}", formats, dpi)
        lines += [f"![profiles {system}](figures/{name})", ""]
        sections += lines
    head = [
        "## Findings",
        "",
        "Generated from `results/study/runs.csv` by the study (`python -m cdfbench study`); "
        "every number below is computed there.",
        "",
        *[f"- {f}" for f in findings],
        "",
    ]
    tuning_lines = []
    if tuning is not None:
        chosen = tuning[tuning["chosen"]]
        tuning_lines = [
            "### Tuning",
            "",
            f"Every controller ran {size['budget']} configurations (its defaults and a seeded "
            f"Latin hypercube over the ranges of `docs/study.md`) on "
            f"{size['train_fields']} x {size['train_starts']} training starts (seed "
            f"{meta['train_seed']}); chosen: fewest collisions, then the shortest mean time with "
            "failures at the horizon. Written to `results/tuned.toml`.",
            "",
            "| system | controller | chosen parameters | at a range's edge | training "
            "success | collisions | mean time, failures at the horizon [s] | the runner-up's "
            "mean time is longer by [s] |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in chosen.to_dict("records"):
            params = json.loads(r["params"]) or "defaults"
            edge = r["at_edge"] if isinstance(r["at_edge"], str) and r["at_edge"] else "-"
            tuning_lines.append(
                f"| {r['system']} | {r['controller']} | {params} | {edge} | "
                f"{_pct(r['success'])} | {r['collisions']} | {_num(r['time_charged'])} | "
                f"{_num(r['runner_up_gap'])} |"
            )
        tuning_lines += [
            "",
            "A runner-up within a few hundredths of a second means the training set cannot "
            "tell the two apart: the tuned row is one good configuration, not a unique optimum.",
        ]
        name = save_figure(plot_pareto(tuning), fig_dir, "study_pareto", formats, dpi)
        tuning_lines += ["", f"![tuning Pareto fronts](figures/{name})", ""]
    kappa_csv = study_dir / "nav_kappa.csv"
    kappa_lines = navigation_kappa_markdown(pd.read_csv(kappa_csv)) if kappa_csv.exists() else []
    body = [
        "## Comparison study",
        "",
        "Every controller on the same (scene, start) pairs, per system; "
        "columns are defined in `docs/results.md` (study section).",
        "",
        *sections,
        *kappa_lines,
        *tuning_lines,
    ]
    reports.mkdir(parents=True, exist_ok=True)
    (reports / "findings.md").write_text("\n".join(head) + "\n")
    path = reports / "study.md"
    path.write_text("\n".join(body) + "\n")
    return path


def navigation_kappa_markdown(check: pd.DataFrame) -> list[str]:
    """The section on kappa (:mod:`cdfbench.studies.navigation`): per kappa, the fields where
    phi has a spurious minimum, so it is not a navigation function there."""
    seeds = int(check["grid"].iloc[0])
    lines = [
        "### Navigation function: where kappa is too small",
        "",
        f"phi with exponent kappa is a navigation function only above a scene-dependent bound. "
        f"On {check['field'].nunique()} evaluation fields, normalised gradient descent of phi "
        f"from a {seeds} x {seeds} grid of free starts found local minima away from the goal "
        "(each such field: phi is not a navigation function there, and u = -K grad phi can "
        "park in them):",
        "",
        "| kappa | fields with a spurious minimum | minima found |",
        "|---|---|---|",
    ]
    for kappa, group in check.groupby("kappa"):
        bad = int((group["spurious_minima"] > 0).sum())
        lines.append(
            f"| {kappa:g} | {bad} of {len(group)} | {int(group['spurious_minima'].sum())} |"
        )
    return lines + [""]


def _profiles(runs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Cost tables of the performance profiles: time to goal per (scene, start), NaN when
    not reached; compute time per step per scene."""
    time = runs.pivot_table(index=PAIR_KEY, columns="controller", values="time_to_goal",
                            aggfunc="first", dropna=False)  # fmt: skip
    per_step = runs.groupby(["scene", "controller"])["step_time_us"].first().unstack()
    panels = {"time to goal": time}
    if len(per_step) >= 5:  # one scene (Duffing) is one problem: no profile to draw
        panels["compute time per step"] = per_step
    return panels
