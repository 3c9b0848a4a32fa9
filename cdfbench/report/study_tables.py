"""The study's tables, computed from ``results/study/``.

Per system, never pooled: each controller's rates and times with intervals that resample
scenes (fields), then QP-CDF against each other controller on the same (scene, start)
pairs. Success by the primary analysis (:mod:`cdfbench.report.primary`: the sign-flip test
over the fields, its inverted interval, how many fields differ); the continuous metrics by
the Hodges-Lehmann shift on the pairs both reached, its field bootstrap and the signed-rank
test across fields; Holm's correction within a table; the minimum detectable difference at
the table's n. The pair-level tests (McNemar, Wilcoxon on the pairs) are a supplementary
table: they treat the starts of one field as independent. The leaderboard and the findings
are :mod:`cdfbench.report.findings`.
"""

from __future__ import annotations

import math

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
from cdfbench.report.primary import compare_fields

REFERENCE = "qp_cdf"
BARRIER_REFERENCE = "clf_cbf_qp"  # the established filter: the baselines' second table
SETTINGS = ("defaults", "tuned")


def barrier_rivals(present) -> list[str]:
    """The controllers of the second table, which compares the established filter with
    the other methods: every registered one ``present`` but the two references and the
    barrier family (registry order)."""
    from cdfbench.controllers.registry import CONTROLLERS

    skip = (REFERENCE, BARRIER_REFERENCE)
    present = set(present)
    return [c for c in CONTROLLERS if c in present and c not in skip
            and spec_family(c) not in ("barrier", "planner")]  # fmt: skip


def spec_family(controller: str) -> str | None:
    """The controller's spec family; None for a name no longer registered."""
    from cdfbench.controllers.registry import CONTROLLERS, spec_of

    return spec_of(controller).family if controller in CONTROLLERS else None


def is_reference_row(controller: str) -> bool:
    """A reference row, not a method: spec family "reference" (the obstacle-blind nominal)
    or "planner"."""
    return spec_family(controller) in ("reference", "planner")


def has_tuning(controller: str) -> bool:
    """Whether the study tunes the controller (a spec with ranges); a name no longer
    registered counts as tuned (its rows are compared as they are)."""
    from cdfbench.controllers.registry import CONTROLLERS, spec_of

    return controller not in CONTROLLERS or bool(spec_of(controller).tuning)


def is_planner(controller: str) -> bool:
    """A planner row (spec family "planner"): it knows the whole scene, so it is shown as a
    reference and never tested against a method."""
    return spec_family(controller) == "planner"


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
    """Points with a sign; a value that rounds to 0 is +0.0 (never -0.0)."""
    return f"{round(100 * x, 1) + 0.0:+.1f}" if math.isfinite(x) else "-"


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
    diff, _, _, se = cluster_mean_interval(
        pairs["cluster"], a_success.astype(float) - b_success, n_resamples=RESAMPLES, seed=SEED
    )
    primary = compare_fields(pairs["cluster"], a_success, b_success, seed=SEED)
    row = {
        "n": test["n"],
        "success_a": float(a_success.mean()),
        "success_b": float(b_success.mean()),
        "difference": diff,
        "difference_lo": primary.low,  # the sign-flip test inverted (primary analysis)
        "difference_hi": primary.high,
        # no spread (no discordant pair in any resample): no power statement to make
        "mdd": minimum_detectable_difference(se) if se > 0 else math.nan,
        "a_only": test["a_only"],
        "b_only": test["b_only"],
        "fields": primary.fields,
        "fields_a": primary.favour_a,  # fields whose mean difference favours a
        "fields_b": primary.favour_b,
        "p_success": test["p"],  # McNemar on the pairs: supplementary
        "p_success_fields": primary.p,  # the sign-flip test over the fields: primary
        "p_success_exact": primary.exact,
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
    others = [c for c in dict.fromkeys(runs["controller"]) if c != reference and not is_planner(c)]
    if against is not None:
        others = [c for c in others if c in against]
    rows = [{"against": b, **compare(_pairs(runs, reference, b, setting, setting))} for b in others]
    if not rows:
        return pd.DataFrame()
    table = pd.DataFrame(rows)
    _holm_families(table)
    return table


P_FAMILIES = (  # Holm within a table, per family: the tests of one kind of evidence
    ["p_success_fields"],  # the primary test across fields
    [f"p_{c}_fields" for c in METRICS],  # the metrics across fields
    ["p_success", *(f"p_{c}" for c in METRICS)],  # the pair-level tests (supplementary)
)


def _holm_families(table: pd.DataFrame) -> None:
    for columns in P_FAMILIES:
        _holm_columns(table, columns)


def tuning_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Each controller's tuned rows against its defaults (the same starts)."""
    rows = [
        {"controller": c, **compare(_pairs(runs, c, c, "tuned", "defaults"))}
        for c in dict.fromkeys(runs["controller"])
        if has_tuning(c)  # nothing to tune: tuned and defaults are the same runs
    ]
    if not rows:
        return pd.DataFrame()
    table = pd.DataFrame(rows)
    _holm_families(table)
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
        f" ({r[f'{column}_pairs']}), p {fmt_p(r[f'p_{column}_fields_holm'])}"
    )


def fields_differ(r, a: str, b: str) -> str:
    """'4 of 50 (0 / 4)': the fields whose mean paired difference is not 0, and which way."""
    return f"{r['fields_a'] + r['fields_b']} of {r['fields']} ({r['fields_a']} / {r['fields_b']})"


def difference_cell(r) -> str:
    """The difference in success in points with the inverted sign-flip interval."""
    if not math.isfinite(r["difference_lo"]):
        return f"{_pp(r['difference'])} (no field differs)"
    return f"{_pp(r['difference'])} [{_pp(r['difference_lo'])}, {_pp(r['difference_hi'])}]"


def paired_markdown(table: pd.DataFrame, a: str = REFERENCE, label: str = "against") -> list[str]:
    """The primary comparison of success over the fields, then the continuous metrics on
    the pairs both reached (their p across the fields); Holm within the table."""
    head = " | ".join(f"{lab} [{unit}]" for lab, unit in METRICS.values())
    lines = [
        f"| {a} against | starts | success {a} / other | difference [95% CI] (pp) | fields "
        f"differ ({a} / other) | sign-flip p, Holm over the rows | MDD (pp) | {head} |",
        "|---|---|---|---|---|---|---|" + "---|" * len(METRICS),
    ]
    for r in table.to_dict("records"):
        cells = " | ".join(_shift_cell(r, c) for c in METRICS)
        lines.append(
            f"| {r[label]} | {r['n']} | {_pct(r['success_a'])} / {_pct(r['success_b'])} | "
            f"{difference_cell(r)} | {fields_differ(r, a, r[label])} | "
            f"{fmt_p(r['p_success_fields_holm'])} | {_num(100 * r['mdd'], '.1f')} | {cells} |"
        )
    return lines


def pair_level_markdown(
    table: pd.DataFrame, a: str = REFERENCE, label: str = "against"
) -> list[str]:
    """The pair-level tests, supplementary: they take the starts as independent."""
    head = " | ".join(lab for lab, _ in METRICS.values())
    lines = [
        f"| {a} against | discordant pairs: {a} only / other only | McNemar p | Wilcoxon p on "
        f"the pairs: {head} |",
        "|---|---|---|" + "---|" * len(METRICS),
    ]
    for r in table.to_dict("records"):
        cells = " | ".join(fmt_p(r[f"p_{c}_holm"]) if r[f"{c}_pairs"] else "-" for c in METRICS)
        lines.append(
            f"| {r[label]} | {r['a_only']} / {r['b_only']} | {fmt_p(r['p_success_holm'])} | "
            f"{cells} |"
        )
    return lines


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
    not reached; compute time per step per scene. Reference rows (the nominal, the planner)
    are left out: a profile's ratios are to the best method of each problem."""
    runs = runs[~runs["controller"].map(is_reference_row)]
    time = runs.pivot_table(index=PAIR_KEY, columns="controller", values="time_to_goal",
                            aggfunc="first", dropna=False)  # fmt: skip
    per_step = runs.groupby(["scene", "controller"])["step_time_us"].first().unstack()
    panels = {"time to goal": time}
    if len(per_step) >= 5:  # one scene (Duffing) is one problem: no profile to draw
        panels["compute time per step"] = per_step
    return panels
