"""Every number of a small fixed report against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from cdfbench.report.markdown import TIME_LIMIT_US, summarise, summary_table

# (suite, controller, solver) -> statuses of its runs on the same starts
STATUSES = {
    ("s", "qp_cdf", "piqp"): ["reached"] * 9 + ["stalled"] * 2 + ["timeout", "collision"],
    ("s", "clf_cbf_qp", "piqp"): ["reached"] * 12 + ["error"],
    ("s", "grad_rho", "none"): ["reached"] * 10 + ["timeout"] * 3,
    ("t", "qp_cdf", "piqp"): ["reached"] * 4 + ["stalled"],
    ("t", "clf_cbf_qp", "piqp"): ["reached"] * 5,
}
SOLVE_SCALE = {"s": 100.0, "t": 1000.0}  # suite t's solves are 10x slower: its own best


def fixed_runs() -> pd.DataFrame:
    """Rows as run_cell writes them: an error row has no metrics, grad rho no solve times,
    and a not-applicable row that every summary must leave out."""
    rng = np.random.default_rng(7)
    rows = []
    for (suite, controller, solver), statuses in STATUSES.items():
        for start, status in enumerate(statuses):
            row = {"suite": suite, "scenario": suite, "seed": 0, "start_index": start,
                   "controller": controller, "solver": solver, "settings": "default",
                   "status": status}  # fmt: skip
            if status != "error":
                row.update(
                    time_to_goal=float(rng.uniform(5, 20)) if status == "reached" else math.nan,
                    min_clearance=float(rng.uniform(-0.1, 1.0)),
                    qp_infeasible_steps=int(rng.integers(0, 30)),
                    n_steps=int(rng.integers(500, 2000)),
                )
                if solver != "none":
                    row.update(
                        solve_time_median_us=float(rng.uniform(0.05, 2) * SOLVE_SCALE[suite]),
                        solve_time_p95_us=float(rng.uniform(2, 9) * SOLVE_SCALE[suite]),
                    )
            rows.append(row)
    rows.append({"suite": "s", "scenario": "s", "seed": 0, "start_index": 0,
                 "controller": "cbf_qp_native", "solver": "piqp", "settings": "default",
                 "status": "not_applicable"})  # fmt: skip
    return pd.DataFrame(rows)


def wilson(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval written out, z = Phi^-1(0.975)."""
    z = 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def median(values) -> float:
    v = sorted(x for x in values if not math.isnan(x))
    if not v:
        return math.nan
    k = len(v)
    return (v[(k - 1) // 2] + v[k // 2]) / 2


def expected_rows(runs: pd.DataFrame) -> dict:
    """Each summary number from its definition, in plain Python."""
    out = {}
    for key, statuses in STATUSES.items():
        suite, controller, solver = key
        g = runs[(runs.suite == suite) & (runs.controller == controller)]
        g = g[g.status != "not_applicable"]
        n, k = len(statuses), statuses.count("reached")
        lo, hi = wilson(k, n)
        charged = [
            TIME_LIMIT_US if s == "error" else t
            for s, t in zip(g["status"], g.get("solve_time_median_us", [math.nan] * n))
            if s == "error" or not math.isnan(t)
        ]
        geo = (
            math.exp(sum(math.log(t + 10.0) for t in charged) / len(charged)) - 10.0
            if charged
            else math.nan
        )
        infeasible = sum(v for v in g["qp_infeasible_steps"] if not math.isnan(v))
        steps = sum(v for v in g["n_steps"] if not math.isnan(v))
        out[key] = {
            "n": n,
            "success": (k / n, lo, hi),
            "rates": tuple(statuses.count(s) / n for s in ("collision", "stalled", "timeout")),
            "errors": statuses.count("error"),
            "ttg": median(g.loc[g.status == "reached", "time_to_goal"]),
            "excluded": n - k,
            "clearance": median(g["min_clearance"]),
            "share": infeasible / max(steps, 1),
            "solve": (median(g["solve_time_median_us"]), median(g["solve_time_p95_us"])),
            "geo": geo,
        }
    for suite in SOLVE_SCALE:
        finite = [v["geo"] for k, v in out.items() if k[0] == suite and not math.isnan(v["geo"])]
        for key, v in out.items():
            if key[0] == suite:
                v["rel"] = v["geo"] / min(finite)
    return out


def test_summary_numbers_are_what_they_claim():
    runs = fixed_runs()
    summary = summarise(runs).set_index(["suite", "controller", "solver"])
    expected = expected_rows(runs)
    assert set(summary.index) == set(STATUSES)  # the not-applicable row is left out
    for key, e in expected.items():
        row = summary.loc[key]
        assert row["n"] == e["n"] and row["errors"] == e["errors"]
        got = (row["success_rate"], row["success_lo"], row["success_hi"])
        assert got == pytest.approx(e["success"], abs=1e-12)
        got = (row["collision_rate"], row["stall_rate"], row["timeout_rate"])
        assert got == pytest.approx(e["rates"])
        assert row["time_to_goal_median"] == pytest.approx(e["ttg"])
        assert row["time_to_goal_excluded"] == e["excluded"]
        assert row["min_clearance_median"] == pytest.approx(e["clearance"])
        assert row["infeasible_step_share"] == pytest.approx(e["share"])
        solve = (row["solve_median_us"], row["solve_p95_us"])
        assert solve == pytest.approx(e["solve"], nan_ok=True)
        assert row["solve_shgeom_us"] == pytest.approx(e["geo"], nan_ok=True)
        assert row["solve_shgeom_rel"] == pytest.approx(e["rel"], nan_ok=True)


def fmt(value, spec):
    return "-" if math.isnan(value) else format(value, spec)


def test_tables_print_every_number():
    runs = fixed_runs()
    summary = summarise(runs)
    expected = expected_rows(runs)
    for suite in SOLVE_SCALE:
        lines = [r for r in summary_table(summary, suite).splitlines() if r.startswith("| ")]
        body = lines[1:]  # after the header
        assert len(body) == sum(1 for key in STATUSES if key[0] == suite)
        for line in body:
            cells = [c.strip() for c in line.strip("|").split("|")]
            e = expected[(suite, cells[0], cells[1])]
            rate, lo, hi = e["success"]
            ttg = fmt(e["ttg"], ".2f") + (f" ({e['excluded']} excl.)" if e["excluded"] else "")
            assert cells[2:] == [
                str(e["n"]),
                f"{rate:.0%} ({lo:.0%}-{hi:.0%})",
                *(f"{r:.0%}" for r in e["rates"]),
                str(e["errors"]),
                ttg,
                fmt(e["clearance"], ".3g"),
                f"{e['share']:.1%}",
                f"{fmt(e['solve'][0], '.0f')} / {fmt(e['solve'][1], '.0f')}",
                fmt(e["rel"], ".2f"),
            ]
    first = summary_table(summary, "s").splitlines()[2]
    assert first.startswith("| qp_cdf | piqp | 13 | 69% (42%-87%) | 8% | 15% | 8% | 0 |")
