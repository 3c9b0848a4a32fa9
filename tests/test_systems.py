"""Divergences and linearisations of the built-in systems against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench.model.lqr import compute_lqr
from cdfbench.model.systems import (
    DoubleIntegrator,
    DubinsCar,
    Duffing,
    KinematicBicycle,
    SingleIntegrator,
    UserSystem,
)

SYSTEMS = {
    "duffing": Duffing(0.1),
    "duffing_damped": Duffing(0.7),
    "single_integrator_3": SingleIntegrator(3),
    "dubins": DubinsCar(),
    "double_integrator": DoubleIntegrator(2),
    "double_integrator_3": DoubleIntegrator(3),
    "bicycle": KinematicBicycle(),
    "bicycle_long": KinematicBicycle(wheelbase=2.5, max_steer=0.5),
}


def as_user_system(system):
    """The same f and g with no closed forms: the finite-difference path."""
    return UserSystem(system.f, system.g, system.n_x, system.n_u)


@pytest.mark.parametrize("name", SYSTEMS)
def test_divergences_match_finite_differences(name, rng):
    system = SYSTEMS[name]
    fd_system = as_user_system(system)
    for x in rng.uniform(-2, 2, size=(50, system.n_x)):
        assert system.div_f(x) == pytest.approx(fd_system.div_f(x), abs=1e-6)
        assert np.allclose(system.div_g(x), fd_system.div_g(x), atol=1e-6)


@pytest.mark.parametrize("name", SYSTEMS)
def test_jacobians_match_finite_differences(name, rng):
    system = SYSTEMS[name]
    fd_system = as_user_system(system)
    for x in rng.uniform(-2, 2, size=(20, system.n_x)):
        u = rng.uniform(-1, 1, size=system.n_u)
        A, B = system.jacobians(x, u)
        A_fd, B_fd = fd_system.jacobians(x, u)
        assert np.allclose(A, A_fd, atol=1e-6)
        assert np.allclose(B, B_fd)


def test_user_system_divergence_is_right():
    """A field with a known divergence: f = (x0^2, sin x1), g = [(x1, 0), (0, x0 x1)]."""
    system = UserSystem(
        lambda x: [x[0] ** 2, np.sin(x[1])],
        lambda x: [[x[1], 0.0], [0.0, x[0] * x[1]]],
        n_x=2,
        n_u=2,
    )
    x = np.array([0.7, -0.4])
    assert system.div_f(x) == pytest.approx(2 * 0.7 + np.cos(-0.4), abs=1e-8)
    assert np.allclose(system.div_g(x), [0.0, 0.7], atol=1e-8)


def test_duffing_lqr_uses_the_true_jacobian():
    """At x_T = (1, 0): A = [[0, 1], [-2, -0.1]] (the authors' code had -1, a slip)."""
    system = Duffing(0.1)
    A, _ = system.jacobians(np.array([1.0, 0.0]), np.zeros(1))
    assert np.allclose(A, [[0, 1], [-2, -0.1]])
    lqr = compute_lqr(system, (1.0, 0.0))
    B = system.g(np.zeros(2))
    residual = A.T @ lqr.P + lqr.P @ A - lqr.P @ B @ B.T @ lqr.P + np.eye(2)
    assert np.allclose(residual, 0, atol=1e-9)
    assert np.all(np.linalg.eigvals(A - B @ lqr.K).real < 0)


@pytest.mark.parametrize("system", [Duffing(0.1), DoubleIntegrator(2)], ids=lambda s: s.name)
def test_lqr_does_not_depend_on_the_last_bits_of_the_riccati_solution(monkeypatch, system):
    """D14: LAPACK's P differs by a few ulps with the BLAS kernels a CPU selects, and the
    Duffing runs move with them; P and K are rounded to 12 digits, so P's a few ulps apart
    give the same controller, bit for bit, and the rounding keeps the CARE's residual tiny."""
    import scipy.linalg

    from cdfbench.model import lqr as lqr_module

    target = np.zeros(system.n_x)
    target[0] = 1.0
    reference = compute_lqr(system, target)
    assert np.array_equal(reference.P, lqr_module.canonical(reference.P))
    solve = scipy.linalg.solve_continuous_are
    try:
        for ulps in (-3, -1, 1, 3):

            def off_by_ulps(*args, ulps=ulps):
                P = solve(*args)
                return P + ulps * np.spacing(P)

            monkeypatch.setattr(scipy.linalg, "solve_continuous_are", off_by_ulps)
            lqr_module._solve.cache_clear()  # solved again, not the cached answer
            other = compute_lqr(system, target)
            assert np.array_equal(other.P, reference.P) and np.array_equal(other.K, reference.K)
    finally:  # no perturbed solution stays cached for the tests after this one
        lqr_module._solve.cache_clear()
    A, B = system.jacobians(target, np.zeros(system.n_u))
    P = reference.P
    residual = A.T @ P + P @ A - P @ B @ B.T @ P + np.eye(system.n_x)
    assert np.abs(residual).max() < 1e-10


def test_single_integrator_lqr_is_identity():
    lqr = compute_lqr(SingleIntegrator(2), (10.0, 0.0))
    assert np.allclose(lqr.P, np.eye(2)) and np.allclose(lqr.K, np.eye(2))


def test_non_equilibrium_target_is_rejected():
    from cdfbench.exceptions import ScenarioError

    with pytest.raises(ScenarioError, match="not an equilibrium"):
        compute_lqr(Duffing(0.1), (0.5, 1.0))  # x1' = x2 = 1 cannot be held


def test_lqr_of_a_scalar_integrator_with_weights():
    """x' = u, cost q x^2 + r u^2: P = sqrt(q r), K = sqrt(q / r) (the scalar CARE)."""
    q, r = 4.0, 0.25
    lqr = compute_lqr(SingleIntegrator(1), [0.0], Q=[[q]], R=[[r]])
    assert lqr.P[0, 0] == pytest.approx(np.sqrt(q * r))
    assert lqr.K[0, 0] == pytest.approx(np.sqrt(q / r))


def test_the_lqr_cache_gives_each_caller_its_own_arrays_and_the_fresh_answer():
    """The CARE is solved once per (A, B, Q, R): a second call equals a fresh solve, and
    writing into one controller's gain does not reach the next one's."""
    from cdfbench.model import lqr as lqr_module

    system = Duffing()
    first = compute_lqr(system, (1.0, 0.0))
    first.K[0, 0] += 1.0
    again = compute_lqr(system, (1.0, 0.0))
    lqr_module._solve.cache_clear()
    fresh = compute_lqr(system, (1.0, 0.0))
    assert np.array_equal(again.K, fresh.K) and np.array_equal(again.P, fresh.P)
    assert not np.array_equal(first.K, again.K)
    other = compute_lqr(system, (1.0, 0.0), Q=2 * np.eye(2))
    assert not np.allclose(other.P, fresh.P)
