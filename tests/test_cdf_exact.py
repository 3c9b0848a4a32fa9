"""The structure-exploiting solver against clarabel and quadprog at high accuracy."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
from conftest import ACCURATE

from cdfbench.solvers import cdf_exact
from cdfbench.solvers.qp import solve

REFERENCES = [s for s in ("clarabel", "quadprog") if s in qpsolvers.available_solvers]
BETA_P = 1e-3 - 1e-10
# quadprog (active set, dual) is exact to rounding; an interior-point gap of 1e-10 leaves
# errors up to ~sqrt(gap) in x where the optimum is interior, so clarabel's bound is looser
TOLERANCE = {"quadprog": 1e-8, "clarabel": 1e-6}


def random_instance(rng, n, m, hard=False):
    """Blocks u^0..u^n as QP-CDF builds them: trace coefficients from a random g / eps."""
    eps = 1e-3
    g = rng.normal(size=(n, m)) * (rng.random((n, m)) < 0.8)
    C = np.zeros((n + 1, m))
    C[1:] = g / eps
    C[0] = -g.sum(axis=0) / eps
    A = rng.normal(scale=rng.choice([0.1, 1.0, 10.0]), size=(n + 1, m))
    if rng.random() < 0.2:
        A[rng.integers(n + 1), :] = 0.0  # a row the input cannot act on
    b = rng.normal(scale=2.0 if hard else 0.5, size=n + 1)
    active = rng.random(n + 1) < 0.9
    R = np.zeros((n + 1, m))
    R[0] = rng.uniform(-3, 3, size=m) * (rng.random() < 0.7)
    lo, hi = -2.0 * np.ones(m), 2.0 * np.ones(m)
    return A, b, active, C, R, lo, hi


def reference(problem, solver):
    return solve(problem, solver, **ACCURATE.get(solver, {}))


@pytest.mark.parametrize("solver", REFERENCES)
@pytest.mark.parametrize("n, m", [(1, 1), (2, 1), (2, 2), (3, 3), (5, 2)])
def test_matches_reference_on_random_instances(solver, n, m):
    rng = np.random.default_rng(100 * n + m)
    agree = infeasible = 0
    for _ in range(300 if solver == "clarabel" else 150):
        inst = random_instance(rng, n, m, hard=rng.random() < 0.3)
        status, U = cdf_exact.solve(*inst, BETA_P)
        ref = reference(cdf_exact.as_qp_problem(*inst, BETA_P), solver)
        if status == cdf_exact.INFEASIBLE:
            assert not ref.found, "exact says infeasible, reference solved it"
            infeasible += 1
            continue
        assert ref.found, "exact solved it, reference did not"
        assert np.max(np.abs(U.ravel() - ref.x)) < TOLERANCE[solver]
        agree += 1
    assert agree > 50 and infeasible > 5


@pytest.mark.parametrize("n, m", [(2, 1), (2, 2), (3, 3)])
def test_relaxed_matches_reference(n, m):
    """With the 1e6 slack weight quadprog is sometimes off (seen: 6e-4 in u at a worse
    objective), so the check is: feasible, an objective no worse than any reference's (which,
    the objective being strictly convex, makes it the optimum), and close to each."""
    from cdfbench.solvers.qp import constraint_violation

    rng = np.random.default_rng(7 + n * m)
    weight = 1e6
    for _ in range(200):
        inst = random_instance(rng, n, m, hard=True)
        status, U = cdf_exact.solve(*inst, BETA_P, relax_weight=weight)
        assert status == cdf_exact.OPTIMAL  # the relaxed QP is always feasible
        problem = cdf_exact.as_qp_problem(*inst, BETA_P, relax_weight=weight)
        A, b, active = inst[:3]
        sigma = np.maximum(0.0, b - np.sum(A * U, axis=1))[active]
        x = np.concatenate([U.ravel(), sigma])
        assert constraint_violation(problem, x) < 1e-9

        R = inst[4]

        def objective(blocks, A=A, b=b, active=active, R=R):  # slacks from U: no rounding gain
            sig = np.maximum(0.0, b - np.sum(A * blocks, axis=1))[active]
            return np.sum((blocks - R) ** 2) + weight * np.sum(sig**2)

        found = [
            r.x[: U.size].reshape(U.shape)
            for r in map(lambda s: reference(problem, s), REFERENCES)
            if r.found
        ]
        best = min(found, key=objective)
        # W = 1e6 turns 1e-9 of rounding in u into ~1e-6 of the objective
        assert objective(U) <= objective(best) + 1e-6 * (1 + objective(best))
        assert np.max(np.abs(U - best)) < 1e-6  # the references' own accuracy here
        assert cdf_exact.max_slack(A, b, active, U) == pytest.approx(sigma.max(initial=0))


def test_boundary_cases():
    """Coupling exactly at the bound, a half-space met only at a box corner, no rows."""
    lo, hi = -np.ones(1), np.ones(1)
    C = np.array([[-1000.0], [0.0], [1000.0]])
    A = np.array([[1.0], [1.0], [1.0]])
    R = np.array([[0.3], [0.0], [0.0]])
    # every row needs u^j >= 1: only the corner u = 1 works, and then tau = 0
    b = np.ones(3)
    status, U = cdf_exact.solve(A, b, np.ones(3, bool), C, R, lo, hi, BETA_P)
    assert status == cdf_exact.OPTIMAL and np.allclose(U, 1.0)
    # slightly beyond the corner: infeasible
    status, _ = cdf_exact.solve(A, b + 1e-9, np.ones(3, bool), C, R, lo, hi, BETA_P)
    assert status == cdf_exact.INFEASIBLE
    # no active rows: the cost and the coupling alone
    status, U = cdf_exact.solve(A, b, np.zeros(3, bool), C, R, lo, hi, BETA_P)
    ref = reference(
        cdf_exact.as_qp_problem(A, b, np.zeros(3, bool), C, R, lo, hi, BETA_P), REFERENCES[-1]
    )
    assert status == cdf_exact.OPTIMAL and np.allclose(U.ravel(), ref.x, atol=1e-9)
    assert abs(C.ravel() @ U.ravel()) <= BETA_P * (1 + 1e-9)


def test_parallel_free_coordinate_is_not_a_newton_step_to_infinity():
    """One free coordinate parallel to a: the slope of tau is 0 there, but the textbook
    formula leaves rounding noise (-9e-10), and a Newton step on it went to lam ~ 1e12 and
    returned a wrong "optimum" (seen on a random instance; quadprog: infeasible)."""
    A = np.array([[-8.0248978], [11.72614992], [17.006242]])
    b = np.array([0.14053209, 0.64164417, 0.56597377])
    C = np.array([[2282.86776013], [-2282.86776013], [0.0]])
    R = np.array([[-1.4332854], [0.0], [0.0]])
    inst = (A, b, np.ones(3, bool), C, R, -2.0 * np.ones(1), 2.0 * np.ones(1))
    status, _ = cdf_exact.solve(*inst, BETA_P)
    assert status == cdf_exact.INFEASIBLE
    ref = reference(cdf_exact.as_qp_problem(*inst, BETA_P), REFERENCES[-1])
    assert not ref.found


def test_newton_needs_few_evaluations():
    """The search lands on the root's piece quickly: a regression guard on speed that does
    not time anything (the old false-position search took 5.7 evaluations on average)."""
    rng = np.random.default_rng(5)
    evals = []
    for _ in range(600):
        inst = random_instance(rng, 2, 2)
        U, scratch = np.empty_like(inst[0]), np.empty(6)
        qp = cdf_exact.CDFQP(*inst)
        status, _, count = cdf_exact.solve_cdf_exact(qp, BETA_P, 0.0, U, scratch)
        if status == cdf_exact.OPTIMAL:
            evals.append(count)
    assert len(evals) > 200 and np.mean(evals) < 3.5


def test_violation_and_max_slack_measure_what_they_say():
    """Both against the constraints written out, on blocks that break each kind."""
    A = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    b = np.array([0.5, 1.0, 0.0])
    active = np.array([True, True, False])
    C = np.array([[-100.0, 0.0], [100.0, 0.0], [0.0, 100.0]])
    lo, hi = -np.ones(2), np.ones(2)
    U = np.array([[0.2, 0.0], [0.0, 0.1], [-5.0, 0.0]])  # row 0 short by 0.3, row 1 by 0.8
    assert cdf_exact.max_slack(A, b, active, U) == pytest.approx(0.8)  # row 2 is inactive
    tau = np.sum(C * U)  # -20: the coupling is broken by 20 - beta_p
    worst = max(0.8, 4.0, abs(tau) - BETA_P)  # the box: -5 is 4 below lo
    assert cdf_exact.violation(A, b, active, C, U, lo, hi, BETA_P) == pytest.approx(worst)
    inside = np.array([[0.6, 0.0], [0.6, 0.6], [0.0, 0.0]])  # tau = -60 + 60 = 0
    coupling_only = inside + np.array([[0.0, 0.0], [0.005, 0.0], [0.0, 0.0]])  # tau = 0.5
    assert cdf_exact.violation(A, b, active, C, inside, lo, hi, BETA_P) == 0.0
    assert cdf_exact.violation(A, b, active, C, coupling_only, lo, hi, BETA_P) == pytest.approx(
        0.5 - BETA_P
    )


def test_coupling_just_beyond_its_bound_is_enforced():
    """No rows, the pulls 1.5 beta apart through the coupling: the optimum moves tau onto
    the bound (the projection), it is not accepted as it is."""
    C = np.array([[-1000.0], [1000.0]])
    R = np.array([[0.0], [1.5 * BETA_P / 1000.0]])
    inst = (np.zeros((2, 1)), np.zeros(2), np.zeros(2, bool), C, R, -np.ones(1), np.ones(1))
    status, U = cdf_exact.solve(*inst, BETA_P)
    assert status == cdf_exact.OPTIMAL
    assert np.sum(C * U) == pytest.approx(BETA_P, rel=1e-9)
    ref = reference(cdf_exact.as_qp_problem(*inst, BETA_P), "quadprog")
    assert np.allclose(U.ravel(), ref.x, atol=1e-12)


def test_a_row_missed_by_a_hair_is_met_exactly():
    """The pull misses its half-space by 1e-7: the block moves onto it, to rounding."""
    A = np.array([[1.0], [0.0]])
    R = np.array([[0.3], [0.3]])
    b = np.array([0.3 + 1e-7, 0.0])
    inst = (A, b, np.array([True, False]), np.zeros((2, 1)), R, -np.ones(1), np.ones(1))
    status, U = cdf_exact.solve(*inst, BETA_P)
    assert status == cdf_exact.OPTIMAL
    assert U[0, 0] == pytest.approx(0.3 + 1e-7, abs=1e-15) and U[1, 0] == 0.3
    assert cdf_exact.max_slack(*inst[:3], U) <= 1e-16


def test_newton_needs_few_evaluations_on_relaxed_qps():
    """The relaxed QP's tau has slope -gap / (2 (a.a + 1/W)) on a piece: with the 1/W term
    the Newton steps land in few evaluations (counted, not timed)."""
    rng = np.random.default_rng(6)
    evals = []
    for _ in range(400):
        inst = random_instance(rng, 2, 2, hard=True)
        U, scratch = np.empty_like(inst[0]), np.empty(6)
        qp = cdf_exact.CDFQP(*inst)
        status, lam, count = cdf_exact.solve_cdf_exact(qp, BETA_P, 1.0, U, scratch)
        if status == cdf_exact.OPTIMAL and lam != 0.0:
            evals.append(count)
    assert len(evals) > 100 and np.mean(evals) < 4.0, np.mean(evals)
