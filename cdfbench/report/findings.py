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
from cdfbench.report.primary import compare_fields
from cdfbench.report.study_tables import (
    GUARDED,
    REFERENCE,
    SEED,
    _num,
    _pairs,
    _pct,
    _pp,
    fmt_p,
)

MAX_FINDINGS = 12
ALPHA = 0.05
# the established filter each system's headline compares QP-CDF with, first present wins
BARRIERS = ("clf_cbf_qp", "hocbf", "cbf_qp_native", "mpc_cbf")
OBSTACLE_BLIND = "nominal"  # ignores the obstacles: a reference row, not a finding
REGIME_MARKS = {"nominal": "N", "saturated": "S", "unstated": "?"}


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
    family = family[family["against"] != OBSTACLE_BLIND].reset_index(drop=True)
    family["p_family"] = holm(family["p_success_fields"].to_numpy(float))
    return family


def _differing_fields(runs: pd.DataFrame, a: str, b: str, setting: str) -> str:
    """'field 3: 0% / 100%, ...' for the few fields where a and b differ (at most 5)."""
    pairs = _pairs(runs, a, b, setting, setting)
    rates = pairs.groupby("cluster")[["success_a", "success_b"]].mean()
    differ = rates[rates["success_a"] != rates["success_b"]]
    if not 0 < len(differ) <= 5:
        return ""
    cells = ", ".join(
        f"{c}: {_pct(r.success_a)} / {_pct(r.success_b)}" for c, r in differ.iterrows()
    )
    return f" ({a} / {b} success in those {unit_label(runs)}: {cells})"


def unit_label(runs: pd.DataFrame) -> str:
    return unit(str(runs["system"].iloc[0])) if "system" in runs and len(runs) else "fields"


def finding(r: dict, runs: pd.DataFrame, setting: str, family_size: int) -> str:
    """One finding: the effect, its interval, k of n clusters, the cluster-level p."""
    system, b = r["system"], r["against"]
    u = unit(system)
    k = r["fields_a"] + r["fields_b"]
    interval = (
        f"[{_pp(r['difference_lo'])}, {_pp(r['difference_hi'])}]"
        if math.isfinite(r["difference_lo"])
        else "(no interval: no field differs)"
    )
    verdict = "separated" if r["p_family"] < ALPHA else "not separated"
    detail = _differing_fields(runs, REFERENCE, b, setting) if k else ""
    return (
        f"**{system}**: {REFERENCE} reached {_pct(r['success_a'])} and {b} "
        f"{_pct(r['success_b'])} of {r['n']:,} paired starts ({setting}): "
        f"{_pp(r['difference'])} pp {interval}; {k} of {r['fields']} {u} differ "
        f"({r['fields_a']} favour {REFERENCE}, {r['fields_b']} {b}){detail}; sign-flip "
        f"p = {fmt_p(r['p_success_fields'])} across {u}, {fmt_p(r['p_family'])} after Holm "
        f"over the {family_size} comparisons: **{verdict}**."
    )


def select_findings(family: pd.DataFrame) -> pd.DataFrame:
    """At most ``MAX_FINDINGS`` rows: each system's QP-CDF against its barrier filter, then
    the others by evidence (separated first) and effect size, all in that order."""
    if not len(family):
        return family
    ranked = family.assign(
        separated=family["p_family"] < ALPHA, effect=family["difference"].abs()
    ).sort_values(["separated", "effect"], ascending=[False, False], kind="stable")
    headline = []
    for _, group in ranked.groupby("system", sort=False):
        barrier = next((b for b in BARRIERS if b in set(group["against"])), None)
        if barrier is not None:
            headline.append(group.index[group["against"] == barrier][0])
    rest = [i for i in ranked.index if i not in headline]
    chosen = set(headline[:MAX_FINDINGS]) | set(rest[: max(0, MAX_FINDINGS - len(headline))])
    return ranked.loc[[i for i in ranked.index if i in chosen]]


def findings_markdown(family: pd.DataFrame, runs_by_system: dict, setting_of: dict) -> list[str]:
    """The Findings section: the method once, then the bullets."""
    if not len(family):
        return ["## Findings", "", "No comparison of QP-CDF with a baseline was run.", ""]
    chosen = select_findings(family)
    lines = [
        "## Findings",
        "",
        "Generated from `results/study/runs.csv` (`python -m cdfbench study`). Each compares "
        f"{REFERENCE}'s success with a baseline's on the same starts. The unit of evidence is "
        "the field (for the Duffing's one scene, the start): the interval inverts the "
        "sign-flip test across fields, and the p-value is that test (exact over the fields "
        "that differ, up to 16; Monte Carlo beyond), Holm-adjusted over all "
        f"{len(family)} comparisons of {REFERENCE} with a baseline in the study, one "
        "family. `docs/study.md` declares the analysis; pair-level tests are in "
        "`study.md`, supplementary.",
        "",
    ]
    for r in chosen.to_dict("records"):
        lines.append(
            "- " + finding(r, runs_by_system[r["system"]], setting_of[r["system"]], len(family))
        )
    left = len(family) - len(chosen)
    if left:
        lines += [
            "",
            f"The other {left} comparisons, and every metric beside success, are in "
            "[study.md](study.md); the obstacle-blind `nominal` is in the leaderboard only.",
        ]
    return lines + [""]


def leaderboard_rows(runs: pd.DataFrame, summary: pd.DataFrame, setting: str) -> list[dict]:
    """One row per controller at ``setting``; the top success rate is tested against every
    other controller's on the same starts (``p_best`` per row, to be Holm-adjusted)."""
    rows = summary[summary["setting"] == setting].to_dict("records")
    if not rows:
        return []
    top = max(r["success"] for r in rows)
    leaders = [r for r in rows if r["success"] == top]
    for r in rows:
        r["regime"] = speed_regime(r["controller"])
        r["leader"] = len(leaders) == 1 and r is leaders[0]
        r["p_best"] = math.nan
    if len(leaders) == 1:
        leader = leaders[0]["controller"]
        for r in rows:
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
        others = [r.get("p_best_holm", math.nan) for r in rows if not r["leader"]]
        for r in rows:
            r["best"] = r["leader"] and bool(others) and all(p < ALPHA for p in others)
    return len(tests)


def leaderboard_markdown(boards: dict[str, list[dict]], settings: dict[str, str]) -> list[str]:
    family = mark_best(boards)
    lines = [
        "## Leaderboard",
        "",
        "Per system, every controller with its tuned parameters (its defaults where the study "
        "did not tune), on the same starts. Success and collisions with 95% intervals over "
        "the fields (for collisions, the upper bound). **Best** marks the highest success "
        "rate only where the sign-flip test across fields separates it from every other "
        f"controller (Holm over the {family} such tests, 0.05); ties and unseparated leaders "
        "are not marked. Time to goal is the median over the runs that reached, and compares "
        "only within one speed regime: N tracks the LQR nominal (its speed falls near the "
        "goal; no filter tunes that gain), S moves at a tuned gain rescaled to the input "
        "bound.",
        "",
    ]
    for system, rows in boards.items():
        lines += [
            f"### {system} ({settings[system]})",
            "",
            "| controller | success | collisions (95% upper bound) | time to goal, median "
            "of reached [s] (regime) | min clearance, median | compute per step [us] |",
            "|---|---|---|---|---|---|",
        ]
        for r in sorted(rows, key=lambda r: -r["success"]):
            success = f"{_pct(r['success'])} [{_pct(r['success_lo'])}, {_pct(r['success_hi'])}]"
            if r["best"]:
                success = f"**{success} best**"
            mark = REGIME_MARKS.get(r["regime"], "?")
            lines.append(
                f"| {r['controller']} | {success} | {_pct(r['collided'])} "
                f"(<= {_pct(r['collided_hi'])}) | {_num(r['time_success_median'])} ({mark}) | "
                f"{_num(r['min_clearance_median'])} | {_num(r['step_time_us'])} |"
            )
        if system in GUARDED:
            lines += ["", f"Collisions{GUARDED[system]}."]
        lines.append("")
    return lines
