"""The report's opening, from the study: a leaderboard per system and at most 12 findings.

Both rest on the declared primary analysis (:mod:`cdfbench.report.primary`, ``docs/study.md``):
success compared field by field, the sign-flip test across fields and its inverted
interval, how many fields differ. The p-values the findings cite form one Holm family
(every comparison of QP-CDF with a baseline on every system, whether cited or not); the
leaderboard's "best" marks form another. Times are printed with the speed regime of each
controller and compared only within one (``Controller.speed_regime``).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from cdfbench.report.paired import holm
from cdfbench.report.primary import RESAMPLES, compare_fields
from cdfbench.report.study_tables import (
    GUARDED,
    REFERENCE,
    SEED,
    _num,
    _pairs,
    _pct,
    _pp,
    fmt_p,
    is_reference_row,
    spec_family,
)

MAX_FINDINGS = 12
ALPHA = 0.05
# the established filter each system's headline compares QP-CDF with, first present wins
REGIME_MARKS = {"nominal": "N", "saturated": "S", "unstated": "?"}


is_reference = is_reference_row  # a reference row: never a finding, never a leader


def is_obstacle_blind(controller: str) -> bool:
    """Whether the controller ignores the obstacles (spec family "reference")."""
    return spec_family(controller) == "reference"


def barriers() -> list[str]:
    """The safety filters a system's headline compares QP-CDF with, the first present
    (spec family "barrier", registry order: CLF-CBF-QP first)."""
    from cdfbench.controllers.registry import names_where

    return names_where(family="barrier")


def speed_regime(controller: str) -> str:
    """The controller's declared speed regime; "unstated" for a name no longer registered."""
    from cdfbench.controllers.registry import CONTROLLERS

    cls = CONTROLLERS.get(controller)
    return getattr(cls, "speed_regime", "unstated") if cls is not None else "unstated"


def unit(system: str) -> str:
    """The cluster: a field, or for the Duffing's one scene, each start."""
    return "starts" if system == "duffing" else "fields"


def primary_family(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Every system's paired table (QP-CDF against each baseline, the reported setting) in
    one frame, the obstacle-blind nominal left out, with ``p_family`` Holm-adjusted over
    all of its rows."""
    frames = [t.assign(system=s) for s, t in tables.items() if t is not None and len(t)]
    if not frames:
        return pd.DataFrame()
    family = pd.concat(frames, ignore_index=True)
    family = family[~family["against"].map(is_reference)].reset_index(drop=True)
    family["p_family"] = holm(family["p_success_fields"].to_numpy(float))
    return family


def _differing_fields(runs: pd.DataFrame, a: str, b: str, setting: str) -> str:
    """' (fields 3: 90% vs 100%, ...)' for the few fields where a and b differ (at most 5)."""
    pairs = _pairs(runs, a, b, setting, setting)
    rates = pairs.groupby("cluster")[["success_a", "success_b"]].mean()
    differ = rates[rates["success_a"] != rates["success_b"]]
    if not 0 < len(differ) <= 5:
        return ""
    cells = ", ".join(
        f"{c}: {_pct(r.success_a)} vs {_pct(r.success_b)}" for c, r in differ.iterrows()
    )
    return f" ({unit_label(runs)} {cells})"


def unit_label(runs: pd.DataFrame) -> str:
    return unit(str(runs["system"].iloc[0])) if "system" in runs and len(runs) else "fields"


MONTE_CARLO_FLOOR = 2.0 / (RESAMPLES + 1)  # the smallest two-sided Monte Carlo p


def p_text(p: float, exact: bool) -> str:
    """'p = 0.125', or the Monte Carlo floor as the bound it is."""
    if not exact and p <= MONTE_CARLO_FLOOR * (1 + 1e-9):
        return f"p <= {fmt_p(MONTE_CARLO_FLOOR)} (the Monte Carlo floor)"
    return f"p = {fmt_p(p)}"


def finding(r: dict, runs: pd.DataFrame, setting: str) -> str:
    """One finding: the effect, its interval, k of n clusters, the cluster-level p."""
    system, b = r["system"], r["against"]
    u = unit(system)
    k = r["fields_a"] + r["fields_b"]
    if not k:
        return (
            f"**{system}**, {REFERENCE} vs {b}: {_pct(r['success_a'])} vs "
            f"{_pct(r['success_b'])} of {r['n']:,} starts ({setting}); no {u[:-1]} differs."
        )
    interval = f"[{_pp(r['difference_lo'])}, {_pp(r['difference_hi'])}]"
    ways = (
        f"all favouring {b if r['fields_b'] else REFERENCE}"
        if not (r["fields_a"] and r["fields_b"])
        else f"{r['fields_a']} favouring {REFERENCE}, {r['fields_b']} {b}"
    )
    floor = 2.0 ** (1 - k)
    limit = f"; {k} {u} cannot give p below {fmt_p(floor)}" if floor > ALPHA else ""
    verdict = "separated" if r["p_family"] < ALPHA else "not separated"
    mdd = r.get("mdd", math.nan)
    if verdict == "not separated" and math.isfinite(mdd):  # absence of evidence, not of effect
        verdict += f"** (this design detects about {100 * mdd:.1f} pp with power 0.8)"
    else:
        verdict += "**"
    exact = bool(r.get("p_success_exact", True))
    return (
        f"**{system}**, {REFERENCE} vs {b}: {_pct(r['success_a'])} vs {_pct(r['success_b'])} "
        f"of {r['n']:,} starts ({setting}), {_pp(r['difference'])} pp {interval}; {k} of "
        f"{r['fields']} {u} differ, {ways}{_differing_fields(runs, REFERENCE, b, setting)}; "
        f"{p_text(r['p_success_fields'], exact)}{limit}, Holm "
        f"{fmt_p(r['p_family'])}: **{verdict}."
    )


def collision_findings(boards: dict[str, list[dict]]) -> list[str]:
    """Every controller but the obstacle-blind nominal that collided, where the controller
    (not a heading law's guard) is responsible for safety."""
    found = []
    for system, rows in boards.items():
        if system in GUARDED:
            continue
        blind = next((r for r in rows if is_obstacle_blind(r["controller"])), None)
        for r in rows:
            if is_reference(r["controller"]) or not r["collided"] > 0:
                continue
            than = (f" (the obstacle-blind {blind['controller']}: {_pct(blind['collided'])})"
                    if blind else "")  # fmt: skip
            found.append(
                f"**{system}**, safety: {r['controller']} collided from {_pct(r['collided'])} "
                f"[{_pct(r['collided_lo'])}, {_pct(r['collided_hi'])}] of {r['n']:,} "
                f"starts{than}."
            )
    return found


def select_findings(family: pd.DataFrame, budget: int = MAX_FINDINGS) -> pd.DataFrame:
    """At most ``budget`` rows: each system's QP-CDF against its barrier filter, and the
    other comparisons; all ranked by evidence (separated first), then effect size."""
    if not len(family) or budget <= 0:
        return family.iloc[:0]
    ranked = family.assign(
        separated=family["p_family"] < ALPHA, effect=family["difference"].abs()
    ).sort_values(["separated", "effect"], ascending=[False, False], kind="stable")
    headline = []
    for _, group in ranked.groupby("system", sort=False):
        barrier = next((b for b in barriers() if b in set(group["against"])), None)
        if barrier is not None:
            headline.append(group.index[group["against"] == barrier][0])
    rest = [i for i in ranked.index if i not in headline]
    chosen = set(headline[:budget]) | set(rest[: max(0, budget - len(headline))])
    return ranked.loc[[i for i in ranked.index if i in chosen]]


def findings_markdown(family: pd.DataFrame, runs_by_system: dict, setting_of: dict,
                      boards: dict | None = None) -> list[str]:  # fmt: skip
    """The Findings section: how to read them, once, then the bullets."""
    if not len(family):
        return ["## Findings", "", "No comparison of QP-CDF with a baseline was run.", ""]
    safety = collision_findings(boards or {})[:MAX_FINDINGS]
    chosen = select_findings(family, MAX_FINDINGS - len(safety))
    separated = int((family["p_family"] < ALPHA).sum())
    shown = int((chosen["p_family"] < ALPHA).sum())
    lines = [
        "## Findings",
        "",
        f"Generated from `results/study/runs.csv`; the analysis is declared in "
        f"`docs/study.md`. Each finding compares {REFERENCE}'s success with a baseline's on "
        "the same starts. How to read them:",
        "",
        "- **The unit of evidence is the field** (the Duffing's one scene: the start). "
        '"k of n fields differ" counts the fields whose success differs at all.',
        "- **p** is the sign-flip test across those fields (exact up to 16 of them, Monte "
        "Carlo with 9,999 draws beyond, whose smallest p is 2.0e-04). With k fields the "
        "smallest possible p is 2^(1-k): 3, 4 or 5 fields that all favour one side give "
        "0.25, 0.125 or 0.0625, so they can never be separated, however large the effect.",
        f"- **Holm** adjusts p over all {len(family)} comparisons of {REFERENCE} with a "
        "baseline (one family); **separated** means Holm p < 0.05. The intervals (95%, the "
        "test inverted) are per comparison, not adjusted.",
        f"- {separated} of the {len(family)} comparisons are separated; {shown} of them "
        "are shown below, with each system's comparison with its barrier filter.",
        "",
    ]
    lines += [f"- {text}" for text in safety]
    for r in chosen.to_dict("records"):
        lines.append("- " + finding(r, runs_by_system[r["system"]], setting_of[r["system"]]))
    unshown = family[(family["p_family"] < ALPHA) & ~family.index.isin(chosen.index)]
    if len(unshown):
        lines += ["", "Also separated: " + "; ".join(
            f"{r['system']}, {REFERENCE} vs {r['against']} {_pp(r['difference'])} pp, "
            f"Holm {fmt_p(r['p_family'])}" for r in unshown.to_dict("records")) + "."]  # fmt: skip
    left = len(family) - len(chosen)
    if left:
        lines += [
            "",
            f"The other {left} comparisons, and every metric beside success, are in "
            "[study.md](study.md); the reference rows (the obstacle-blind `nominal`, the "
            "`planner`) are in the leaderboard only.",
        ]
    return lines + [""]


def leaderboard_rows(runs: pd.DataFrame, summary: pd.DataFrame, setting: str) -> list[dict]:
    """One row per controller at ``setting``; the top success rate is tested against every
    other controller's on the same starts (``p_best`` per row, to be Holm-adjusted)."""
    rows = summary[summary["setting"] == setting].to_dict("records")
    if not rows:
        return []
    methods = [r for r in rows if not is_reference(r["controller"])]  # no reference leads
    top = max((r["success"] for r in methods), default=math.nan)
    leaders = [r for r in methods if r["success"] == top]
    for r in rows:
        r["regime"] = speed_regime(r["controller"])
        r["leader"] = len(leaders) == 1 and r is leaders[0]
        r["p_best"] = math.nan
    if len(leaders) == 1:
        leader = leaders[0]["controller"]
        for r in methods:
            if r["leader"]:
                continue
            pairs = _pairs(runs, leader, r["controller"], setting, setting)
            test = compare_fields(pairs["cluster"], pairs["success_a"], pairs["success_b"],
                                  seed=SEED)  # fmt: skip
            r["p_best"] = test.p
    return rows


def mark_best(boards: dict[str, list[dict]]) -> int:
    """Holm over every leaderboard test; a leader is ``best`` when it is separated from
    every other controller of its system. Returns the family's size."""
    tests = [(s, i) for s, rows in boards.items() for i, r in enumerate(rows)
             if math.isfinite(r["p_best"])]  # fmt: skip
    adjusted = holm(np.array([boards[s][i]["p_best"] for s, i in tests])) if tests else []
    for (s, i), p in zip(tests, adjusted):
        boards[s][i]["p_best_holm"] = float(p)
    for rows in boards.values():
        others = [r.get("p_best_holm", math.nan) for r in rows
                  if not r["leader"] and not is_reference(r["controller"])]  # fmt: skip
        for r in rows:
            r["best"] = r["leader"] and bool(others) and all(p < ALPHA for p in others)
    return len(tests)


def _leader_note(rows: list[dict]) -> str:
    """Under a table: whom the leader was tested against, and whether it separated."""
    leader = next((r for r in rows if r["leader"]), None)
    if leader is None:
        return "Tied at the top: no leader to test."
    if leader["best"]:
        return (f"{leader['controller']} is separated from every other method (the reference "
                "rows are not among the leader's tests).")  # fmt: skip
    others = [r for r in rows if not r["leader"] and not is_reference(r["controller"])]
    if not others:
        return "One method: nothing to compare."
    weakest = max(others, key=lambda r: r.get("p_best_holm", math.nan))
    return (
        f"{leader['controller']} leads but is not separated from "
        f"{weakest['controller']} (Holm p {fmt_p(weakest.get('p_best_holm', math.nan))})."
    )


def _clearance(x: float) -> str:
    return "0" if math.isfinite(x) and abs(x) < 1e-9 else _num(x)  # a guard's 1e-13: 0


def leaderboard_markdown(boards: dict[str, list[dict]], settings: dict[str, str]) -> list[str]:
    family = mark_best(boards)
    lines = [
        "## Leaderboard",
        "",
        "Per system, every controller with its tuned parameters (its defaults where the study "
        "did not tune), on the same starts. Success and collisions with 95% intervals over "
        "the fields (a percentile bootstrap; at 0% and 100%, the exact interval with each "
        "field counted once, which is wider). **Best** marks the highest success rate only "
        "where the sign-flip test across fields separates it from every other controller "
        f"(Holm over the {family} tests of a lone leader against the others, 0.05; the note "
        "under each table says who led). Compute per step: the study's compiled batched "
        "loop's CPU time per step on one thread, the whole step (`grid.md`'s solve times "
        "are single QP "
        "solves called one at a time, a different quantity). Time to goal: the median over "
        "the runs that reached (their number in brackets); compare it only within one speed "
        "regime: "
        "N tracks the LQR nominal at a gain each filter tunes over the same range (it slows "
        "near the goal; decision V4), S moves at a tuned gain held at the input limit. Rows "
        "marked (reference) are not methods: the obstacle-blind nominal and the planner, "
        "which knows the whole scene (decision V6); they are shown for scale, never tested.",
        "",
    ]
    for system, rows in boards.items():
        lines += [
            f"### {system} ({settings[system]})",
            "",
            "| controller | success | collisions [95% interval's upper end] | time to goal, "
            "median [s] (runs; regime) | min clearance, median | compute per step [us] |",
            "|---|---|---|---|---|---|",
        ]
        for r in sorted(rows, key=lambda r: (-r["success"], r["controller"])):
            success = f"{_pct(r['success'])} [{_pct(r['success_lo'])}, {_pct(r['success_hi'])}]"
            if r["best"]:
                success = f"**{success} best**"
            mark = REGIME_MARKS.get(r["regime"], "?")
            name = r["controller"] + (" (reference)" if is_reference(r["controller"]) else "")
            lines.append(
                f"| {name} | {success} | {_pct(r['collided'])} "
                f"[{_pct(r['collided_hi'])}] | {_num(r['time_success_median'])} "
                f"({r['n_success']:,}; {mark}) | {_clearance(r['min_clearance_median'])} | "
                f"{_num(r['step_time_us'])} |"
            )
        lines += ["", _leader_note(rows)]
        if system in GUARDED:
            lines += ["", f"Collisions{GUARDED[system]}."]
        lines.append("")
    return lines
