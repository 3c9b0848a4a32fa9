"""The report's opening: one Holm family over every system, at most 12 findings with each
system's headline, the nominal left out, and "best" only where the test separates it."""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest

from cdfbench.report.findings import (
    MAX_FINDINGS,
    leaderboard_rows,
    mark_best,
    primary_family,
    select_findings,
    speed_regime,
)
from cdfbench.report.paired import holm


def table(rows):
    """Rows as paired_table writes them (the columns the findings read)."""
    base = {"n": 100, "success_a": 0.9, "success_b": 0.8, "difference_lo": -0.1,
            "difference_hi": 0.3, "fields": 10, "fields_a": 3, "fields_b": 1}  # fmt: skip
    return pd.DataFrame([{**base, **r} for r in rows])


def test_one_family_over_every_system_and_no_nominal():
    tables = {
        "a": table([{"against": "clf_cbf_qp", "difference": 0.1, "p_success_fields": 0.03},
                    {"against": "nominal", "difference": 0.7, "p_success_fields": 0.001}]),
        "b": table([{"against": "clf_cbf_qp", "difference": -0.2, "p_success_fields": 0.04}]),
    }  # fmt: skip
    family = primary_family(tables)
    assert list(family["against"]) == ["clf_cbf_qp", "clf_cbf_qp"]
    assert np.allclose(family["p_family"], holm(np.array([0.03, 0.04])))
    assert (family["p_family"] > 0.05).all()  # each alone would be "separated"


def test_at_most_twelve_findings_and_every_systems_headline():
    rows = {}
    for s in range(4):  # 4 systems x 6 baselines: 24 comparisons
        rows[f"s{s}"] = table(
            [
                {"against": b, "difference": 0.05 * k + 0.01 * s, "p_success_fields": 1e-4 * k}
                for k, b in enumerate(
                    ["apf", "nav_fn", "grad_rho", "hocbf", "mpc_cbf", "clf_cbf_qp"], start=1
                )
            ]  # fmt: skip
        )
    family = primary_family(rows)
    chosen = select_findings(family)
    assert len(chosen) == MAX_FINDINGS
    for s in range(4):  # clf_cbf_qp: the weakest evidence, still each system's headline
        assert ((chosen["system"] == f"s{s}") & (chosen["against"] == "clf_cbf_qp")).any()
    separated = chosen["p_family"] < 0.05
    assert list(separated) == sorted(separated, reverse=True)  # separated ones first


def test_the_barrier_headline_falls_back_to_hocbf():
    family = primary_family(
        {"di": table([{"against": "mpc_cbf", "difference": -0.8, "p_success_fields": 0.002},
                      {"against": "hocbf", "difference": -0.1, "p_success_fields": 0.5}])}
    )  # fmt: skip
    assert "hocbf" in set(select_findings(family)["against"])


def test_best_only_where_the_leader_is_separated_from_every_other():
    def row(name, success, p):
        return {"controller": name, "success": success, "leader": p is None, "p_best": p
                if p is not None else math.nan}  # fmt: skip

    boards = {
        "clear": [row("x", 1.0, None), row("y", 0.2, 1e-4), row("z", 0.1, 1e-4)],
        "close": [row("x", 1.0, None), row("y", 0.95, 0.3)],
    }
    assert mark_best(boards) == 3
    assert [r["best"] for r in boards["clear"]] == [True, False, False]
    assert [r["best"] for r in boards["close"]] == [False, False]


def test_a_tie_at_the_top_has_no_leader():
    runs = pd.DataFrame(
        {
            "controller": ["a", "b"] * 4,
            "setting": "tuned",
            "scene": np.repeat(["f0", "f1"], 4),
            "start": [0, 0, 1, 1] * 2,
            "cluster": np.repeat([0, 1], 4),
            "success": True,
            "time_to_goal": 1.0,
            "min_clearance": 0.1,
            "path_length": 1.0,
            "control_effort": 1.0,
        }  # fmt: skip
    )
    summary = pd.DataFrame({"controller": ["a", "b"], "setting": "tuned", "success": 1.0})
    rows = leaderboard_rows(runs, summary, "tuned")
    assert not any(r["leader"] for r in rows) and all(math.isnan(r["p_best"]) for r in rows)


@pytest.mark.parametrize(
    "name, regime",
    [("qp_cdf", "nominal"), ("clf_cbf_qp", "nominal"), ("mpc_cbf", "nominal"),
     ("nominal", "nominal"), ("apf", "saturated"), ("nav_fn", "saturated"),
     ("grad_rho", "saturated"), ("no_such_controller", "unstated")],
)  # fmt: skip
def test_speed_regimes(name, regime):
    assert speed_regime(name) == regime


def test_latex_tables_are_booktabs_and_escaped(tmp_path):
    from cdfbench.exceptions import CdfbenchError
    from cdfbench.report.latex import write_latex
    from cdfbench.report.study_report import COMPARISON_COLUMNS, LEADERBOARD_COLUMNS

    with pytest.raises(CdfbenchError, match="run `python -m cdfbench study`"):
        write_latex(tmp_path, tmp_path / "tex")
    board = pd.DataFrame(
        [["single_integrator", "tuned", "qp_cdf", 0.953, 0.893, 0.998, 0.0, 0.071, 8.41,
          "nominal", 0.082, 1.6, False],
         ["single_integrator", "tuned", "apf", 1.0, 0.929, 1.0, 0.0, 0.071, 5.69,
          "saturated", 0.057, 0.56, False]], columns=LEADERBOARD_COLUMNS)  # fmt: skip
    board.to_csv(tmp_path / "leaderboard.csv", index=False)
    comparisons = pd.DataFrame(
        [["single_integrator", "clf_cbf_qp", 1000, 0.953, 1.0, -0.047, -0.102, 0.0, 50, 0, 4,
          0.125, 1.0, 0, 47, 5.3e-13],
         ["single_integrator", "grad_rho", 1000, 0.953, 0.75, 0.203, 0.1, 0.304, 50, 29, 2,
          2.0e-4, 0.006, 233, 30, 1e-38]], columns=COMPARISON_COLUMNS)  # fmt: skip
    comparisons.to_csv(tmp_path / "comparisons.csv", index=False)
    written = write_latex(tmp_path, tmp_path / "tex")
    assert [p.name for p in written] == ["leaderboard_single_integrator.tex",
                                         "comparisons_single_integrator.tex"]  # fmt: skip
    for path in written:
        tex = path.read_text()
        assert all(rule in tex for rule in ("\\toprule", "\\midrule", "\\bottomrule"))
        assert "single\\_integrator" in tex and "\\begin{table}" in tex
        assert re.search(r"(?<!\\)%", tex) is None, tex  # a bare % comments out the row
    assert "qp\\_cdf" in written[0].read_text() and "8.41 (N)" in written[0].read_text()
    assert "-4.7 [-10.2, +0.0]" in written[1].read_text()
    assert "4 of 50 (0 / 4)" in written[1].read_text()
    assert "2.0e-04 (floor)" in written[1].read_text()  # 31 fields: Monte Carlo
