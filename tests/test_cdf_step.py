"""The compiled rows and the exact solver inside QP-CDF agree with the general path."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ACCURATE
from test_qp_cdf import CASES, random_states

from cdfbench import QPCDF, QPStatus


def controllers(case, solver, **extra):
    make_scenario, params = CASES[case]
    scenario = make_scenario()
    params = {**scenario.controllers.get("qp_cdf", {}), **params, **extra}
    ctrl = QPCDF(solver, solver_settings=ACCURATE.get(solver, {}), **params)
    ctrl.reset(scenario)
    return scenario, ctrl


@pytest.mark.parametrize("case", CASES)
def test_compiled_rows_equal_general_rows(case, rng):
    scenario, ctrl = controllers(case, "cdf_exact")
    assert ctrl._fast is not None
    fast = ctrl._fast
    for x in random_states(ctrl, scenario, rng, 40):
        ctrl._fast = fast
        A1, b1, act1 = ctrl.compute_rows(x)
        ctrl._fast = None
        A2, b2, act2 = ctrl.compute_rows(x)
        assert np.array_equal(act1, act2)
        assert np.allclose(A1, A2, rtol=1e-10, atol=1e-12)
        assert np.allclose(b1, b2, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("case", CASES)
def test_exact_controller_matches_quadprog(case, rng):
    scenario, exact = controllers(case, "cdf_exact")
    _, reference = controllers(case, "quadprog")
    _, general = controllers(case, "cdf_exact")
    general._fast = None  # the exact solver on the general rows
    compared = relaxed = 0
    for x in random_states(exact, scenario, rng, 60):
        u, info = exact.control(0.0, x)
        u_ref, info_ref = reference.control(0.0, x)
        u_gen, info_gen = general.control(0.0, x)
        assert info.qp_status == info_gen.qp_status
        assert np.allclose(u, u_gen, atol=1e-9)
        if info_ref.qp_status is QPStatus.OPTIMAL:
            assert info.qp_status is QPStatus.OPTIMAL
            assert np.max(np.abs(u - u_ref)) < 1e-8
            assert info.violation < 1e-9
            compared += 1
        else:
            assert info.qp_status is QPStatus.INFEASIBLE and info.fallback_used
            assert info.relaxation > 0
            relaxed += 1
    assert compared >= 20


def test_exact_solver_in_strict_mode_raises(rng):
    from test_qp_cdf import infeasible_duffing_state

    from cdfbench.exceptions import InfeasibleQP

    scenario, ctrl = controllers("duffing", "cdf_exact")
    x = infeasible_duffing_state(ctrl, rng)
    _, strict = controllers("duffing", "cdf_exact", strict=True)
    with pytest.raises(InfeasibleQP):
        strict.control(0.0, x)


def test_hold_fallback_keeps_the_previous_control(rng):
    from test_qp_cdf import infeasible_duffing_state

    scenario, probe = controllers("duffing", "cdf_exact")
    x_bad = infeasible_duffing_state(probe, rng)
    for solver in ("cdf_exact", "piqp"):
        _, ctrl = controllers("duffing", solver, fallback="hold")
        x_good = np.array([1.5, 1.5])
        u_good, info = ctrl.control(0.0, x_good)
        assert info.qp_status is QPStatus.OPTIMAL
        u, info = ctrl.control(0.0, x_bad)
        assert info.fallback_used and np.array_equal(u, u_good), solver


def test_fast_path_refuses_non_finite_states():
    from cdfbench.exceptions import ControllerError

    scenario, ctrl = controllers("duffing", "cdf_exact")
    assert ctrl._kernel is not None
    for bad in ([np.nan, 0.0], [np.inf, 1.0], [0.0, 1e200]):
        with pytest.raises(ControllerError, match="cannot use"):
            ctrl.control(0.0, np.array(bad))
    with pytest.raises(ControllerError, match="cannot use"):
        ctrl.control(0.0, np.zeros(3))  # wrong shape
    u, info = ctrl.control(0.0, [0.5, 0.5])  # a list is converted
    assert np.all(np.isfinite(u)) and info.qp_status in (QPStatus.OPTIMAL, QPStatus.INFEASIBLE)
