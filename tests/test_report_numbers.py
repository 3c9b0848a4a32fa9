"""Every number of a small fixed report against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from cdfbench.report.markdown import TIME_LIMIT_US, summarise, summary_table

STATUSES = {  # controller -> statuses of its 13 runs on the same starts
    "qp_cdf": ["reached"] * 9 + ["stalled"] * 2 + ["timeout", "collision"],
    "clf_cbf_qp": ["reached"] * 12 + ["error"],
}


def fixed_runs() -> pd.DataFrame:
    rng = np.random.default_rng(7)
    rows = []
    for controller, statuses in STATUSES.items():
        for start, status in enumerate(statuses):
            reached = status == "reached"
            rows.append(
                {
                    "suite": "s",
                    "scenario": "a",
                    "seed": 0,
                    "start_index": start,
                    "controller": controller,
                    "solver": "piqp",
                    "settings": "default",
                    "status": status,
                    "time_to_goal": float(rng.uniform(5, 20)) if reached else math.nan,
                    "min_clearance": float(rng.uniform(-0.1, 1.0)),
                    "qp_infeasible_steps": int(rng.integers(0, 30)),
                    "n_steps": int(rng.integers(500, 2000)),
                    "solve_time_median_us": float(rng.uniform(5, 200)),
                    "solve_time_p95_us": float(rng.uniform(200, 900)),
                }
            )
    return pd.DataFrame(rows)


def wilson(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval written out, z = Phi^-1(0.975)."""
    z = 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def test_summary_numbers_are_what_they_claim():
    runs = fixed_runs()
    summary = summarise(runs).set_index("controller")
    geo = {}
    for controller, statuses in STATUSES.items():
        g = runs[runs.controller == controller]
        row = summary.loc[controller]
        n, k = len(statuses), statuses.count("reached")
        assert row["n"] == n
        assert row["success_rate"] == pytest.approx(k / n)
        lo, hi = wilson(k, n)
        assert (row["success_lo"], row["success_hi"]) == pytest.approx((lo, hi), abs=1e-12)
        for name, status in (("collision", "collision"), ("stall", "stalled")):
            assert row[f"{name}_rate"] == pytest.approx(statuses.count(status) / n)
        assert row["timeout_rate"] == pytest.approx(statuses.count("timeout") / n)
        assert row["errors"] == statuses.count("error")
        times = sorted(g.loc[g.status == "reached", "time_to_goal"])
        middle = (times[(k - 1) // 2] + times[k // 2]) / 2
        assert row["time_to_goal_median"] == pytest.approx(middle)
        assert row["time_to_goal_excluded"] == n - k
        clearances = sorted(g["min_clearance"])
        assert row["min_clearance_median"] == pytest.approx(clearances[n // 2])  # n odd
        share = g["qp_infeasible_steps"].sum() / g["n_steps"].sum()
        assert row["infeasible_step_share"] == pytest.approx(share)
        assert row["solve_median_us"] == pytest.approx(sorted(g["solve_time_median_us"])[n // 2])
        assert row["solve_p95_us"] == pytest.approx(sorted(g["solve_time_p95_us"])[n // 2])
        charged = [
            TIME_LIMIT_US if s == "error" else t
            for s, t in zip(g["status"], g["solve_time_median_us"])
        ]
        geo[controller] = math.exp(sum(math.log(t + 10.0) for t in charged) / n) - 10.0
        assert row["solve_shgeom_us"] == pytest.approx(geo[controller])
    best = min(geo.values())
    for controller in STATUSES:
        assert summary.loc[controller, "solve_shgeom_rel"] == pytest.approx(geo[controller] / best)


def test_table_prints_the_summary():
    summary = summarise(fixed_runs())
    table = summary_table(summary, "s")
    line = next(row for row in table.splitlines() if row.startswith("| qp_cdf |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    lo, hi = wilson(9, 13)
    assert cells[:3] == ["qp_cdf", "piqp", "13"]
    assert cells[3] == f"{9 / 13:.0%} ({lo:.0%}-{hi:.0%})" == "69% (42%-87%)"
    assert cells[4:7] == ["8%", "15%", "8%"]  # collision 1/13, stall 2/13, timeout 1/13
    assert cells[7] == "0" and cells[8].endswith("(4 excl.)")
