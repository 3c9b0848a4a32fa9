"""MPC-CBF's compiled path (``mpc_exact``): the dual active-set solver against the libraries,
the compiled QP against qpsolvers' on the same states, the batched path against one at a
time."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
from test_batch import assert_same_run
from test_double_integrator import one_circle

from cdfbench import make_controller, rollout
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.sim.batch import rollout_batch
from cdfbench.solvers.dense_qp import INFEASIBLE, OPTIMAL, solve_dense
from cdfbench.solvers.qp import preset_settings, relax_rows, solve


def random_qp(rng, feasible: bool):
    n, m = int(rng.integers(1, 20)), int(rng.integers(0, 60))
    M = rng.normal(size=(n, n))
    H = M @ M.T + 0.01 * np.eye(n)
    q, C = 10.0 * rng.normal(size=n), rng.normal(size=(m, n))
    d = np.abs(rng.normal(size=m)) * 0.1 if feasible else rng.normal(size=m) * 3.0
    lb, ub = -rng.uniform(0.0, 2.0, n), rng.uniform(0.0, 2.0, n)
    lb[0] = -np.inf  # a free side
    if m > 2:
        C[1], d[1] = 2.0 * C[0], 2.0 * d[0]  # a dependent row
    return H, q, C, d, lb, ub


@pytest.mark.parametrize("feasible", [True, False])
def test_dense_qp_matches_quadprog_and_daqp(feasible):
    """The optimum to 1e-8 where the libraries find one, infeasibility where they find none;
    and a warm start (the active set, part of it, or junk) changes nothing."""
    rng = np.random.default_rng(7 if feasible else 8)
    outcomes = {OPTIMAL: 0, INFEASIBLE: 0}
    for _ in range(300):
        H, q, C, d, lb, ub = random_qp(rng, feasible)
        status, w, active, lam = solve_dense(H, q, C, d, lb, ub)
        assert status in outcomes  # never the iteration limit on these
        outcomes[status] += 1
        for solver in ("quadprog", "daqp"):
            ref = qpsolvers.solve_qp(H, q, C if d.size else None, d if d.size else None, lb=lb,
                                     ub=ub, solver=solver)  # fmt: skip
            if ref is None:
                assert status == INFEASIBLE
                continue
            assert status == OPTIMAL
            assert np.max(np.abs(w - ref)) <= 1e-8 * (1.0 + np.max(np.abs(ref)))
        if status == OPTIMAL:
            assert np.all(lam >= -1e-10)  # dual feasible
            assert np.all(C @ w <= d + 1e-9) and np.all(lb - 1e-12 <= w) and np.all(w <= ub + 1e-12)
            for warm in (active, active[:-1], rng.integers(-1, d.size + 2 * q.size + 3, size=4)):
                again = solve_dense(H, q, C, d, lb, ub, warm=warm)
                assert again[0] == OPTIMAL and np.allclose(again[1], w, rtol=0, atol=1e-9)
    assert outcomes[OPTIMAL] > 100 if feasible else outcomes[INFEASIBLE] > 100


def fresh(controller):
    """Forget the plan, the held input and the warm start: each state is a first solve."""
    controller._plan, controller._held = None, None
    controller._next_solve = -np.inf
    if getattr(controller, "_work", None) is not None:
        controller._work.state[0] = 0.0
        controller._work.solver.warm_count[0] = 0


@pytest.mark.parametrize(
    "x, expected",
    [
        ([-3.0, 0.1, 0.0, 0.0], "optimal"),  # the box active, the circle's rows not
        ([-2.4, 0.05, 0.8, 0.0], "optimal"),  # the circle's rows active
        ([-1.6, 0.05, 2.0, 0.0], "infeasible"),  # too fast to brake: the relaxed QP
        ([-1.3, 0.3, 2.5, 0.0], "infeasible"),
    ],
)
def test_mpc_exact_solves_the_qpsolvers_problem(x, expected):
    """At feasible, active and infeasible states of the double integrator's circle: the
    compiled QP's inputs (the relaxed QP's where infeasible) equal piqp's and clarabel's at
    high accuracy to 1e-6, and the whole solution quadprog's to 1e-9 (the interior-point
    solvers leave an inactive slack at ~1e-6, not 0); the first input is the control."""
    scene = one_circle()
    exact = make_controller("mpc_cbf", scene, solver="mpc_exact")
    exact.reset(scene)
    u, info = exact.control(0.0, np.array(x))
    assert info.qp_status.value == expected and info.solver == "mpc_exact"
    reference = make_controller("mpc_cbf", scene, solver="piqp")
    reference.reset(scene)
    problem, rows = reference.build_qp(0.0, np.array(x))
    if expected == "infeasible":
        problem = relax_rows(problem, rows, reference.relax_weight)
        assert info.relaxation > 1e-6 and info.fallback_used
    mine = (exact._work.solver if expected == "optimal" else exact._work.solver_relaxed).w
    inputs = exact.horizon * exact.n_u
    for solver in ("piqp", "clarabel", "quadprog"):
        theirs = solve(problem, solver, **preset_settings("high_accuracy", solver))
        assert theirs.found
        assert np.max(np.abs(mine[:inputs] - theirs.x[:inputs])) <= 1e-6, solver
        if solver == "quadprog":
            assert np.max(np.abs(mine - theirs.x)) <= 1e-9
    assert np.allclose(u, np.clip(mine[:2], -2.0, 2.0), atol=0)
    assert info.violation <= 1e-9  # the rows it was solved under hold


def test_mpc_exact_equals_the_libraries_along_rollouts():
    """On random fields of both integrators, at every 10th state of a rollout, linearised
    along the LQR's rollout or along a given plan: the status of qpsolvers' path (piqp) and
    the solution (or the relaxed one) of quadprog and daqp to 1e-8."""
    statuses, rng = set(), np.random.default_rng(3)
    for system in ("single_integrator", "double_integrator"):
        scene = random_scenarios(100, n_fields=1, n_starts=2, systems=(system,))[0]
        exact = make_controller("mpc_cbf", scene, solver="mpc_exact")
        exact.reset(scene)
        exact.eta = 0.0  # a QP at every state
        reference = make_controller("mpc_cbf", scene, solver="piqp")
        reference.reset(scene)
        reference.eta = 0.0
        for x0 in scene.initial_states:
            traj = rollout(scene, make_controller("mpc_cbf", scene, solver="mpc_exact"), x0)
            for j, x in enumerate(traj.x[:-1:10]):
                fresh(exact)
                fresh(reference)
                if j % 2:  # linearised along a given plan (shifted by a period), not the LQR's
                    plan = rng.uniform(-2.0, 2.0, size=(exact.horizon, exact.n_u))
                    exact._work.plan[:], exact._work.state[0] = plan, 1.0
                    reference._plan = plan
                _, info = exact.control(0.0, x)
                statuses.add(info.qp_status.value)
                problem, rows = reference.build_qp(0.0, x)  # before control() moves its plan
                _, theirs = reference.control(0.0, x)  # qpsolvers' path tells the status too
                assert theirs.qp_status == info.qp_status
                relaxed = info.qp_status.value != "optimal"
                if relaxed:
                    problem = relax_rows(problem, rows, reference.relax_weight)
                mine = (exact._work.solver_relaxed if relaxed else exact._work.solver).w
                for solver in ("quadprog", "daqp"):
                    theirs = solve(problem, solver)
                    assert np.max(np.abs(mine - theirs.x)) <= 1e-8 * (1 + np.abs(theirs.x).max())
    assert statuses == {"optimal", "infeasible"}  # both paths exercised


def test_warm_started_solves_equal_quadprog():
    """The solves of a rollout as they happen (the plan shifted, the last active rows moved
    one period on, tried as the active set): each equals quadprog's solution of the same QP,
    and the warm start is exercised (its KKT shortcut taken at most solves)."""
    from cdfbench.studies.perf import mpc_solve_states

    scene, records = mpc_solve_states("single_integrator", 60)
    exact = make_controller("mpc_cbf", scene, solver="mpc_exact")
    exact.reset(scene)
    reference = make_controller("mpc_cbf", scene, solver="piqp")
    reference.reset(scene)
    work, warm_hits = exact._work, 0
    for x, plan, warm in records:
        work.plan[:], work.state[0] = plan, 1.0
        work.solver.warm[: warm.size], work.solver.warm_count[0] = warm, warm.size
        exact._held = None
        _, info = exact.control(0.0, x)
        assert info.qp_status.value == "optimal"
        reference._plan = plan
        problem, _ = reference.build_qp(0.0, x)
        theirs = solve(problem, "quadprog")
        assert np.max(np.abs(work.solver.w - theirs.x)) <= 1e-8 * (1 + np.abs(theirs.x).max())
        moved = set(work.solver.active[: int(work.solver.warm_count[0])].tolist())
        warm_hits += moved == set(warm_rows_after_shift(warm, exact))
    assert len(records) > 30 and warm_hits > len(records) / 2


def warm_rows_after_shift(warm, controller):
    """The rows the law's warm start tries: ``warm`` moved one period on."""
    N, m = controller.horizon, controller.n_u
    n_cbf = controller._work.qp.C.shape[0]
    rows = []
    for row in warm:
        block, k, width = (
            (row - row % N, row % N, 1)
            if row < n_cbf
            else (n_cbf + (row - n_cbf) % (2 * m), (row - n_cbf) // (2 * m), 2 * m)
        )
        rows += [block + (k - 1) * width] if k > 0 else []
        rows += [block + k * width] if k == N - 1 else []
    return rows


@pytest.mark.parametrize("system", ["single_integrator", "double_integrator", "dubins"])
def test_batched_mpc_cbf_equals_one_at_a_time(system):
    """The batched law (hand-over, the held input, the warm start, the relaxed QP) gives
    the one-at-a-time outcomes step for step."""
    scene = random_scenarios(0, n_fields=1, n_starts=4, systems=(system,))[0]
    x0s = np.array(scene.initial_states)
    if system == "double_integrator":  # a start too fast to brake: relaxed QPs
        x0s = np.vstack([x0s, [[*x0s[0, :2], 2.0, 0.0]]])
    batch = rollout_batch(scene, x0s, make_controller("mpc_cbf", scene, solver="mpc_exact"))
    for i, x0 in enumerate(x0s):
        traj = rollout(scene, make_controller("mpc_cbf", scene, solver="mpc_exact"), x0)
        assert_same_run(batch, i, scene, traj, final_atol=1e-9)
        modes = {info.mode for info in traj.infos}
        assert "hold" in modes  # the input is held between solves
        if traj.status == "reached":
            assert "local" in modes  # and handed over to the LQR near the target
    if system == "double_integrator":
        assert batch["qp_infeasible_steps"].sum() > 0


def test_batched_mpc_cbf_refuses_what_it_cannot_run():
    from cdfbench.exceptions import CdfbenchError

    scene = random_scenarios(0, n_fields=1, n_starts=1, systems=("single_integrator",))[0]
    with pytest.raises(CdfbenchError, match="mpc_exact"):
        rollout_batch(scene, np.array(scene.initial_states),
                      make_controller("mpc_cbf", scene, solver="piqp"))  # fmt: skip
