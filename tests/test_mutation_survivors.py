"""Tests written for the mutants that survived the suite (docs/testing.md): each checks a
number or message that no other test looked at."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdfbench import QPCDF, Ellipse, FunctionObstacle, HeadingLaw, QPStatus, duffing_scenario
from cdfbench.exceptions import InfeasibleQP, ScenarioError
from cdfbench.model.density import compute_cdf_row_terms
from cdfbench.report.stats import shifted_geometric_mean
from cdfbench.solvers import cdf_exact


def general_duffing(**params):
    scenario = duffing_scenario()
    ctrl = QPCDF("cdf_exact", **{**scenario.controllers.get("qp_cdf", {}), **params})
    ctrl.reset(scenario)
    ctrl._law, ctrl._whole_step = None, False  # the general exact step
    return scenario, ctrl


def infeasible_state(ctrl):
    from test_qp_cdf import infeasible_duffing_state

    return infeasible_duffing_state(ctrl, np.random.default_rng(3))


def test_general_exact_step_records_its_times_in_seconds():
    """Build and solve time are parts of the call's own duration, measured outside."""
    import time

    _, ctrl = general_duffing()
    for x in ([1.5, 1.5], infeasible_state(ctrl)):
        start = time.perf_counter()
        _, info = ctrl.control(0.0, np.asarray(x))
        outside = time.perf_counter() - start
        assert 0.0 < info.build_time and 0.0 < info.solve_time
        assert info.build_time + info.solve_time <= outside, (info, outside)


def test_general_exact_step_in_strict_mode_keeps_the_evidence():
    _, lax = general_duffing()
    x = infeasible_state(lax)
    _, strict = general_duffing(strict=True)
    with pytest.raises(InfeasibleQP, match="QP-CDF infeasible") as caught:
        strict.control(2.5, x)
    error = caught.value
    assert error.t == 2.5 and np.array_equal(error.x, x)
    A, b, active = strict.compute_rows(x)
    R = np.zeros_like(A)
    expected = cdf_exact.as_qp_problem(
        A, b, active, strict.coupling(x), R, strict.u_min, strict.u_max, strict.beta - strict.s_min
    )
    assert np.allclose(error.problem.G, expected.G) and np.allclose(error.problem.h, expected.h)


def test_general_exact_step_uses_the_margin():
    """A margin s_min of half of beta shrinks the coupling bound to beta - s_min: the
    optimum is quadprog's on the same QP, not the one with bound beta."""
    from test_qp_cdf import random_states

    scenario, ctrl = general_duffing(s_min=5e-4)
    reference = QPCDF("quadprog", **{**scenario.controllers.get("qp_cdf", {}), "s_min": 5e-4})
    reference.reset(scenario)
    compared = 0
    for x in random_states(ctrl, scenario, np.random.default_rng(1), 60):
        u, info = ctrl.control(0.0, x)
        u_ref, info_ref = reference.control(0.0, x)
        if info.qp_status is QPStatus.OPTIMAL and info_ref.qp_status is QPStatus.OPTIMAL:
            assert np.max(np.abs(u - u_ref)) < 1e-7
            compared += 1
    assert compared >= 20


def test_rows_inside_an_obstacle_are_vacuous():
    scenario = duffing_scenario()
    ctrl = QPCDF("piqp", **scenario.controllers.get("qp_cdf", {}))
    ctrl.reset(scenario)
    inside = scenario.obstacles[0].center
    d, a, active = compute_cdf_row_terms(ctrl.system, ctrl.density, inside)
    assert (d, active) == (0.0, False) and np.array_equal(a, np.zeros(ctrl.system.n_u))


def test_nominal_fallback_applies_the_callable_nominal():
    """A nominal inside the box, at a state where the relaxed QP asks something else."""
    _, probe = general_duffing()
    x = infeasible_state(probe)
    relaxed, _ = probe.control(0.0, x)
    assert abs(relaxed[0] - (-1.234)) > 0.1
    for solver in ("cdf_exact", "piqp"):
        ctrl = QPCDF(solver, nominal=lambda z: np.array([-1.234]), fallback="nominal", eta=0.01)
        ctrl.reset(duffing_scenario())
        u, info = ctrl.control(0.0, x)
        assert info.fallback_used and u == pytest.approx([-1.234], abs=1e-12)


def test_shifted_geometric_mean_of_one_and_of_none():
    assert shifted_geometric_mean([7.0]) == pytest.approx(7.0)
    assert shifted_geometric_mean([3]) == pytest.approx(3.0)
    assert math.isnan(shifted_geometric_mean([]))
    assert shifted_geometric_mean([1.0, 2.0], shift=0.0) == pytest.approx(math.sqrt(2.0))


def test_heading_law_records_its_parameters():
    from baselines import DensityGradient

    law = HeadingLaw(DensityGradient(), k=7.0, omega_max=3.0)
    params = law.params()
    assert params["heading_k"] == 7.0 and params["omega_max"] == 3.0
    assert params["k"] == DensityGradient().k  # the inner controller's


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"axes": (1.0, 0.0), "sensing_margin": 0.5}, r"axes must be > 0, got \[1.0, 0.0\]"),
        ({"axes": (1.0, 1.0)}, "give exactly one of sensing_axes and sensing_margin"),
        (
            {"axes": (1.0, 1.0), "sensing_axes": (2.0, 2.0), "sensing_margin": 0.5},
            "give exactly one of sensing_axes and sensing_margin",
        ),
        (
            {"axes": (1.0, 1.0), "sensing_axes": (2.0, 0.5)},
            r"sensing_axes \[2.0, 0.5\] must exceed axes \[1.0, 1.0\]",
        ),
        (
            {"axes": (1.0, 1.0), "sensing_margin": 0.5, "dims": (0,)},
            r"dims \(0,\) do not match the centre's dimension",
        ),
    ],
)
def test_ellipse_messages_name_the_problem(kwargs, message):
    with pytest.raises(ScenarioError, match=message):
        Ellipse((0.0, 0.0), **kwargs)


def test_rotated_3d_ellipse_is_refused():
    with pytest.raises(ScenarioError, match="rotation angle is supported for 2-D ellipses"):
        Ellipse((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), angle=0.3, sensing_margin=0.5)


def test_ellipse_functions_and_clearance():
    """A rotated ellipse against its definition, and the exact clearance against a dense
    sampling of its boundary."""
    e = Ellipse((1.0, -0.5), (2.0, 0.5), angle=0.4, sensing_axes=(2.5, 1.0))
    rng = np.random.default_rng(0)
    points = rng.uniform(-3, 4, size=(200, 2))
    c, s = math.cos(0.4), math.sin(0.4)
    q = (points - [1.0, -0.5]) @ np.array([[c, -s], [s, c]])
    assert np.allclose(e.c(points), (q[:, 0] / 2.0) ** 2 + (q[:, 1] / 0.5) ** 2 - 1)
    assert np.allclose(e.b(points), (q[:, 0] / 2.5) ** 2 + (q[:, 1] / 1.0) ** 2 - 1)
    h = 1e-6
    for p in points[:20]:
        for f, grad in ((e.c, e.grad_c), (e.b, e.grad_b)):
            fd = [(f(p + h * d) - f(p - h * d)) / (2 * h) for d in np.eye(2)]
            assert np.allclose(grad(p), fd, rtol=1e-6, atol=1e-6)
    t = np.linspace(0, 2 * np.pi, 200_001)
    boundary = np.stack([2.0 * np.cos(t), 0.5 * np.sin(t)], axis=1) @ np.array(
        [[c, s], [-s, c]]
    ) + [1.0, -0.5]
    for p in points[:40]:
        nearest = np.min(np.linalg.norm(boundary - p, axis=1))
        sign = -1.0 if e.c(p) < 0 else 1.0
        assert e.clearance(p) == pytest.approx(sign * nearest, abs=1e-4)


def test_function_obstacle_gradients_and_clearance():
    """A circle of radius 1 as callables: finite-difference gradients, the first-order
    clearance c / ||grad c||, and user-given gradients and clearance used as given."""
    c = lambda x: x @ x - 1.0  # noqa: E731
    b = lambda x: x @ x - 4.0  # noqa: E731
    ob = FunctionObstacle(c, b, n_x=2)
    points = np.array([[0.3, -1.7], [2.0, 0.5], [-0.2, 0.1]])
    assert np.allclose(ob.c(points), [c(p) for p in points])
    assert np.allclose(ob.b(points), [b(p) for p in points])
    assert np.allclose(ob.grad_c(points), 2 * points, atol=1e-6)
    assert np.allclose(ob.grad_b(points), 2 * points, atol=1e-6)
    expected = [c(p) / np.linalg.norm(2 * p) for p in points]
    assert np.allclose(ob.clearance(points), expected, atol=1e-6)
    given = FunctionObstacle(
        c, b, n_x=2, grad_c=lambda x: 3 * x, grad_b=lambda x: 5 * x, clearance=lambda x: 42.0
    )
    assert np.allclose(given.grad_c(points), 3 * points)
    assert np.allclose(given.grad_b(points), 5 * points)
    assert np.allclose(given.clearance(points), 42.0)
    assert given.dims == (0, 1)


def test_obstacle_on_trailing_coordinates():
    """A circle on coordinates (1, 2) of a 3-D state: functions and gradients in place."""
    from cdfbench import Sphere

    ob = Sphere((1.0, -2.0), 0.5, 0.9, dims=(1, 2))
    x = np.array([7.0, 1.3, -1.6])
    assert ob.c(x) == pytest.approx(0.3**2 + 0.4**2 - 0.25)
    h = 1e-6
    for f, grad in ((ob.c, ob.grad_c), (ob.b, ob.grad_b)):
        fd = [(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(3)]
        assert np.allclose(grad(x), fd, atol=1e-6)
    assert grad(x)[0] == 0.0
    assert ob.clearance(x) == pytest.approx(0.5 - 0.5)


def test_contains_is_the_closed_obstacle():
    """On the surface and a hair inside: inside (a collision); a hair outside: not."""
    from cdfbench import Sphere

    ob = Sphere((0.0, 0.0), 1.0, 1.5)
    assert ob.contains(np.array([1.0, 0.0]))
    assert ob.contains(np.array([1.0 - 1e-9, 0.0]))
    assert not ob.contains(np.array([1.0 + 1e-9, 0.0]))
    e = Ellipse((0.0, 0.0), (2.0, 1.0), sensing_margin=0.5)
    assert e.contains(np.array([0.0, 1.0 - 1e-9])) and not e.contains(np.array([0.0, 1.0 + 1e-9]))
