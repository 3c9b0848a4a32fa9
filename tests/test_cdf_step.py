"""The compiled rows and the exact solver inside QP-CDF agree with the general path."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ACCURATE
from test_qp_cdf import ALL_CASES, CASES, GENERAL_CASES, random_states

from cdfbench import QPCDF, QPStatus


def controllers(case, solver, **extra):
    make_scenario, params = ALL_CASES[case]
    scenario = make_scenario()
    params = {**scenario.controllers.get("qp_cdf", {}), **params, **extra}
    ctrl = QPCDF(solver, solver_settings=ACCURATE.get(solver, {}), **params)
    ctrl.reset(scenario)
    return scenario, ctrl


def assert_rows_agree(ctrl, fast, x, rtol=1e-10, atol=1e-12):
    """The compiled rows (``fast``) and the general ones at x: the same active rows and
    values; returns the active flags."""
    ctrl._law = fast
    A1, b1, act1 = ctrl.compute_rows(x)
    ctrl._law = None
    A2, b2, act2 = ctrl.compute_rows(x)
    assert np.array_equal(act1, act2), (x, act1, act2)
    assert np.allclose(A1, A2, rtol=rtol, atol=atol)
    assert np.allclose(b1, b2, rtol=rtol, atol=atol)
    return act1


@pytest.mark.parametrize("case", CASES)
def test_compiled_rows_equal_general_rows(case, rng):
    scenario, ctrl = controllers(case, "cdf_exact")
    assert ctrl._law is not None
    fast = ctrl._law
    for x in random_states(ctrl, scenario, rng, 40):
        assert_rows_agree(ctrl, fast, x)


def general_path(case, **extra):
    """A cdf_exact QP-CDF that takes the general rows and step (_exact_step_general)."""
    scenario, ctrl = controllers(case, "cdf_exact", **extra)
    ctrl._law, ctrl._whole_step = None, False
    return scenario, ctrl


def spy_general_steps(monkeypatch):
    calls = []
    original = QPCDF._exact_step_general

    def spy(self, t, x):
        calls.append(1)
        return original(self, t, x)

    monkeypatch.setattr(QPCDF, "_exact_step_general", spy)
    return calls


def compare_with_quadprog(ctrl, reference, states, other=None):
    """Each state: the same status; the optimum, or the relaxed QP's control, as quadprog's."""
    compared = relaxed = 0
    for x in states:
        u, info = ctrl.control(0.0, x)
        u_ref, info_ref = reference.control(0.0, x)
        if other is not None:
            u_other, info_other = other.control(0.0, x)
            assert info.qp_status == info_other.qp_status
            assert np.allclose(u, u_other, atol=1e-9)
        assert info.qp_status == info_ref.qp_status, x
        if info.qp_status is QPStatus.OPTIMAL:
            assert np.max(np.abs(u - u_ref)) < 1e-8
            assert info.violation < 1e-9
            compared += 1
        elif info.qp_status is QPStatus.INFEASIBLE:
            assert info.fallback_used and info.relaxation > 0
            assert np.max(np.abs(u - u_ref)) < 1e-6  # the same relaxed QP
            assert info.relaxation == pytest.approx(info_ref.relaxation, rel=1e-4, abs=1e-9)
            relaxed += 1
    return compared, relaxed


@pytest.mark.parametrize("case", CASES)
def test_exact_controller_matches_quadprog(case, rng, monkeypatch):
    """The compiled step, the general exact step on the same scene, and quadprog."""
    scenario, exact = controllers(case, "cdf_exact")
    assert exact._whole_step
    _, reference = controllers(case, "quadprog")
    _, general = general_path(case)
    calls = spy_general_steps(monkeypatch)
    states = random_states(exact, scenario, rng, 60)
    compared, _ = compare_with_quadprog(exact, reference, states, other=general)
    assert compared >= 20
    assert len(calls) == len(states)  # the general path ran on every state, the compiled never


@pytest.mark.parametrize("case", GENERAL_CASES)
def test_general_exact_path_matches_quadprog(case, rng, monkeypatch):
    """Ellipses, a user system and a callable nominal: only the general path serves them."""
    scenario, exact = controllers(case, "cdf_exact")
    assert not exact._whole_step
    _, reference = controllers(case, "quadprog")
    calls = spy_general_steps(monkeypatch)
    states = random_states(exact, scenario, rng, 60)
    compared, _ = compare_with_quadprog(exact, reference, states)
    assert compared >= 20 and len(calls) == len(states)


@pytest.mark.parametrize("case", ["duffing", *GENERAL_CASES])
def test_general_exact_path_relaxes_infeasible_qps_as_quadprog(case, rng, monkeypatch):
    """beta = 0.5 makes many QPs infeasible; a light relaxation weight keeps the relaxed
    optima off the input bounds, so a wrong relaxed QP cannot hide behind the clip."""
    params = {"beta": 0.5, "relax_weight": 1.0}
    scenario, general = general_path(case, **params)
    _, reference = controllers(case, "quadprog", **params)
    calls = spy_general_steps(monkeypatch)
    states = random_states(general, scenario, rng, 80)
    _, relaxed = compare_with_quadprog(general, reference, states)
    assert relaxed >= 10 and len(calls) == len(states)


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
    assert ctrl._whole_step
    for bad in ([np.nan, 0.0], [np.inf, 1.0], [0.0, 1e200]):
        with pytest.raises(ControllerError, match="cannot use"):
            ctrl.control(0.0, np.array(bad))
    with pytest.raises(ControllerError, match="cannot use"):
        ctrl.control(0.0, np.zeros(3))  # wrong shape
    u, info = ctrl.control(0.0, [0.5, 0.5])  # a list is converted
    assert np.all(np.isfinite(u)) and info.qp_status in (QPStatus.OPTIMAL, QPStatus.INFEASIBLE)


def test_inactive_rows_do_not_read_what_the_work_arrays_held():
    """Inside an obstacle every row is inactive (rho = 0), so the QP returns the nominal.
    The solver multiplies each block's row by mu = 0 there: a row left as the memory held
    it (NaN in an uninitialised array) once made that coordinate NaN, depending on which
    tests ran before (the CI failure of issue 34)."""
    from cdfbench import Circle, Scenario, SingleIntegrator

    scene = Scenario(
        name="inside",
        system=SingleIntegrator(2),
        target=[6.0, 0.0],
        initial_states=[[-3.0, 0.0]],
        obstacles=[Circle([0.0, 0.0], 1.0, 1.5)],
    )
    ctrl = QPCDF("cdf_exact")
    ctrl.reset(scene)
    work, vec, active = ctrl._work
    work[:], vec[:] = np.nan, np.nan
    u, info = ctrl.control(0.0, np.array([-0.9, 0.1]))
    assert info.qp_status == QPStatus.OPTIMAL and not active.any()
    assert np.array_equal(u, np.clip(ctrl.lqr(np.array([-0.9, 0.1])), ctrl.u_min, ctrl.u_max))


@pytest.mark.parametrize("case", CASES)
def test_compiled_rows_equal_general_rows_at_the_boundaries(case, rng):
    """States within 1e-4 of an obstacle's surface or of its sensing ring's edge, inside
    and outside: the same active rows and values (z_j may cross the surface)."""
    scenario, ctrl = controllers(case, "cdf_exact")
    fast = ctrl._law
    n = scenario.system.n_x
    checked = inside = 0
    for ob in scenario.obstacles:
        for radius in (ob.radius, ob.sensing_radius):
            for offset in (-1e-4, -1e-7, 1e-7, 1e-4):
                direction = rng.normal(size=n)
                x = ob.center + (radius + offset) * direction / np.linalg.norm(direction)
                ctrl._law = fast
                A1, b1, act1 = ctrl.compute_rows(x)
                ctrl._law = None
                A2, b2, act2 = ctrl.compute_rows(x)
                assert np.array_equal(act1, act2), (x, act1, act2)
                assert np.allclose(A1[act1], A2[act2], rtol=1e-8, atol=1e-10)
                assert np.allclose(b1[act1], b2[act2], rtol=1e-8, atol=1e-10)
                checked += 1
                inside += int(not act1.all())
    assert checked >= 8 and inside >= 2


@pytest.mark.parametrize("case", ["duffing", "dubins_plane"])
def test_compiled_step_uses_the_margin(case, rng):
    """s_min = beta / 2 narrows the coupling to beta - s_min: the compiled step's optimum is
    quadprog's on that QP (the default s_min, 1e-10, is below every tolerance)."""
    scenario, exact = controllers(case, "cdf_exact", s_min=5e-4)
    assert exact._whole_step
    _, reference = controllers(case, "quadprog", s_min=5e-4)
    compared, _ = compare_with_quadprog(exact, reference, random_states(exact, scenario, rng, 60))
    assert compared >= 20


@pytest.mark.parametrize("case", ["duffing", "single_integrator_3d"])
def test_compiled_rows_equal_general_rows_near_the_rings_outer_edge(case, rng):
    """Within 0.01 (squared units) of the sensing ring's outer edge the bump is nearly flat
    but not quite (the Duffing ring is 0.24 wide: the gradient there is ~1e-7)."""
    scenario, ctrl = controllers(case, "cdf_exact")
    fast = ctrl._law
    ob = scenario.obstacles[0]
    n = scenario.system.n_x
    for gap in (0.002, 0.005, 0.008, 0.0099):
        for _ in range(3):
            direction = rng.normal(size=n)
            x = ob.center + np.sqrt(ob.sensing_radius**2 - gap) * direction / np.linalg.norm(
                direction
            )
            assert_rows_agree(ctrl, fast, x)


def test_the_compiled_lqr_clips_to_the_bounds_as_numpy_does(rng):
    """The local LQR every compiled law hands over to: u_eq - K (x - x_T) clipped into
    [lo, hi], with some states far enough out that each bound is active."""
    from cdfbench.solvers.cdf_step import lqr_control

    K, target, u_eq = rng.normal(size=(2, 3)), rng.normal(size=3), rng.normal(size=2)
    lo, hi = np.array([-1.0, -0.5]), np.array([0.5, 1.0])
    u, clipped = np.empty(2), set()
    for x in rng.normal(scale=2.0, size=(200, 3)):
        raw = u_eq - K @ (x - target)
        lqr_control(x, target, K, u_eq, lo, hi, u)
        assert np.allclose(u, np.clip(raw, lo, hi), rtol=0.0, atol=1e-12)  # the sum's order
        clipped |= {(i, raw[i] > hi[i]) for i in range(2) if not lo[i] <= raw[i] <= hi[i]}
    assert len(clipped) == 4  # each input clipped at each bound
