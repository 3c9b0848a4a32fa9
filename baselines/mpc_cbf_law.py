"""MPC-CBF's compiled law (``mpc_exact``): the condensed QP of :mod:`baselines.mpc_cbf` for
circle and sphere obstacles, built and solved in numba, for ``control()`` and the batched
rollouts alike.

The QP is the one :meth:`baselines.mpc_cbf.MPCCBF.build_qp` poses (the same linearisation
points, rows and cost; the input box as the solver's bounds), solved by the dual active-set
method of :mod:`cdfbench.solvers.dense_qp` warm started from the last solve's active rows; when it
has no solution, the relaxed QP of :func:`cdfbench.solvers.qp.relax_rows` (a slack on every
CBF row, cost W sigma^2) is solved the same way. Two records carry everything: the model
(fixed per scenario) and the work arrays (scratch and the plan, per trajectory).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, types
from numba.experimental import structref

from cdfbench.model import batched
from cdfbench.solvers.cdf_step import lqr_control
from cdfbench.solvers.dense_qp import (
    OPTIMAL,
    DenseQP,
    inverse_cholesky_transpose,
    qp_work,
    solve_dense_qp,
)

SOLVED, INFEASIBLE, SOLVER_ERROR, FAILED = 0, 1, 2, 3  # what mpc_cbf_solve returns
INFEASIBLE_SLACK = 1e-7  # relative: a least slack above it is an infeasible QP (qp_base's)

MPCModel = namedtuple(
    "MPCModel",
    [
        "A", "B",  # the zero-order-hold pair over one period
        "Phi", "Gamma",  # X = Phi x0 + Gamma U
        "F",  # 2 Gamma^T Qbar: the cost's q = F (Phi x0 - X_T)
        "X_T",  # the target, tiled over the horizon
        "lb", "ub",  # the input box, tiled
        "J0", "J0_relaxed",  # L^{-T} of H and of the relaxed QP's block-diagonal H
        "target", "K", "u_eq",  # the LQR whose rollout gives the first linearisation points
        "centres", "r2",  # the grown spheres on the first nd coordinates
        "keep",  # 1 - gamma
        "step",  # (n_obs, nd): each centre's move over a period the prediction assumes
        # (its velocity times T: the time term; zero: the frozen reading)
    ],
)  # fmt: skip
MPCWork = namedtuple(
    "MPCWork",
    [
        "plan",  # (N, m): the last solution's inputs
        "state",  # [has a plan]
        "points", "offsets",  # (N + 1, n): linearisation points, the states' U-free parts
        "qp", "relaxed",  # DenseQP records: the QP (its CBF rows; the box as bounds) and
        # the relaxed QP over (U, sigma)
        "solver", "solver_relaxed",  # their QPWork records
    ],
)  # fmt: skip


def make_model(A, B, Phi, Gamma, Qbar, H, X_T, lb, ub, target, K, u_eq, centres, r2, gamma,
               weight, step=None) -> MPCModel:  # fmt: skip
    """The model record of one MPC-CBF design on one scene (arrays contiguous, for numba)."""
    n_rows = centres.shape[0] * (Phi.shape[0] // A.shape[0])  # a CBF row per obstacle, step
    J0 = inverse_cholesky_transpose(H)
    relaxed = np.zeros((H.shape[0] + n_rows,) * 2)
    relaxed[: H.shape[0], : H.shape[0]] = J0
    relaxed[H.shape[0] :, H.shape[0] :] = np.eye(n_rows) / math.sqrt(2.0 * weight)
    c = np.ascontiguousarray
    return MPCModel(c(A), c(B), c(Phi), c(Gamma), c(2.0 * Gamma.T @ Qbar), c(X_T), c(lb), c(ub),
                    J0, relaxed, c(target, dtype=float), c(K),
                    c(u_eq, dtype=float), c(centres, dtype=float), c(r2, dtype=float),
                    1.0 - gamma,
                    np.zeros(centres.shape) if step is None else c(step, dtype=float))  # fmt: skip


@njit(cache=True)
def make_work(model):
    """Fresh work arrays (no plan, no warm start) for ``model``; compiled, so that each
    batched trajectory makes its own."""
    n, m = model.B.shape
    N = model.Phi.shape[0] // n
    nv, n_cbf = N * m, model.centres.shape[0] * N
    qp = DenseQP(model.J0, np.zeros(nv), np.zeros((n_cbf, nv)), np.zeros(n_cbf), model.lb,
                 model.ub)  # fmt: skip
    lb, ub = np.zeros(nv + n_cbf), np.full(nv + n_cbf, np.inf)
    lb[:nv], ub[:nv] = model.lb, model.ub
    C_relaxed = np.zeros((n_cbf, nv + n_cbf))
    for row in range(n_cbf):  # the slacks' block, -I, fixed; the rest is the QP's rows
        C_relaxed[row, nv + row] = -1.0
    relaxed = DenseQP(model.J0_relaxed, np.zeros(nv + n_cbf), C_relaxed, qp.d, lb, ub)
    return MPCWork(
        np.zeros((N, m)),
        np.zeros(1),
        np.zeros((N + 1, n)),
        np.zeros((N + 1, n)),
        qp,
        relaxed,
        qp_work(nv, 2 * nv),
        qp_work(nv + n_cbf, 0),
    )


@njit(cache=True, error_model="numpy")
def _guess(x, model, work):
    """The linearisation points x_0 .. x_N: the last plan shifted by a period (its last
    input repeated), or the LQR's clipped rollout; and the states' U-free parts Phi x."""
    n, m = model.B.shape
    N = work.plan.shape[0]
    points, offsets = work.points, work.offsets
    for i in range(n):
        points[0, i] = offsets[0, i] = x[i]
    for k in range(N):
        for i in range(n):
            v = 0.0
            for j in range(n):
                v += model.Phi[k * n + i, j] * x[j]
            offsets[k + 1, i] = v
    u = np.empty(m)
    if work.state[0] > 0.0:
        for k in range(N):
            for i in range(n):
                v = offsets[k + 1, i]
                for s in range(N):
                    t = min(s + 1, N - 1)  # the shifted plan
                    for j in range(m):
                        v += model.Gamma[k * n + i, s * m + j] * work.plan[t, j]
                points[k + 1, i] = v
        return
    for k in range(N):
        for j in range(m):
            v = model.u_eq[j]
            for i in range(n):
                v -= model.K[j, i] * (points[k, i] - model.target[i])
            u[j] = min(max(v, model.lb[j]), model.ub[j])
        for i in range(n):
            v = 0.0
            for j in range(n):
                v += model.A[i, j] * points[k, j]
            for j in range(m):
                v += model.B[i, j] * u[j]
            points[k + 1, i] = v


@njit(cache=True, error_model="numpy")
def mpc_cbf_rows(x, model, work):
    """Fill the QP (q; C U <= d: the CBF rows, obstacle by obstacle and step by step; the box
    is the QP's bounds) at x, as MPCCBF.build_qp; returns the smallest barrier value at x.
    Obstacle o is where it is predicted at step k: centres[o] + k step[o]."""
    n, m = model.B.shape
    N = work.plan.shape[0]
    nv = N * m
    nd = model.centres.shape[1]
    _guess(x, model, work)
    q, C, d = work.qp.q, work.qp.C, work.qp.d
    for s in range(nv):
        v = 0.0
        for r in range(N * n):
            v += model.F[s, r] * (work.offsets[1 + r // n, r % n] - model.X_T[r])
        q[s] = v
    a = np.empty(nd)
    a_prev, a_row = np.empty(nv), np.empty(nv)
    barrier_min = np.inf
    for o in range(model.centres.shape[0]):
        rad = math.sqrt(model.r2[o])
        ray = 0.0
        for i in range(nd):
            ray += (x[i] - model.centres[o, i]) ** 2
        barrier_min = min(barrier_min, ray - model.r2[o])
        ray = math.sqrt(ray)
        lin_prev = 0.0
        for k in range(N + 1):
            c_at = -model.r2[o]
            for i in range(nd):
                c_at += (work.points[k, i] - model.centres[o, i] - k * model.step[o, i]) ** 2
            # inside: moved to the surface point facing x, from where the obstacle is
            # predicted (x's direction from its centre now: the obstacle's frame)
            inside = k > 0 and c_at <= 0.0
            lin = 0.0
            c_at = -model.r2[o]
            for i in range(nd):
                centre = model.centres[o, i] + k * model.step[o, i]
                at = work.points[k, i]
                if inside:
                    at = centre + rad * (x[i] - model.centres[o, i]) / ray
                a[i] = 2.0 * (at - centre)
                c_at += (at - centre) ** 2
                lin += a[i] * (work.offsets[k, i] - at)
            lin += c_at  # h_lin(x_k) = a_k Gamma_k U + lin_k
            for s in range(nv):
                v = 0.0
                if k > 0:
                    for i in range(nd):
                        v += a[i] * model.Gamma[(k - 1) * n + i, s]
                a_row[s] = v
            if k > 0:  # h(x_k) >= keep h(x_{k-1})
                row = o * N + k - 1
                for s in range(nv):
                    C[row, s] = -(a_row[s] - model.keep * a_prev[s])
                d[row] = lin - model.keep * lin_prev
            for s in range(nv):
                a_prev[s] = a_row[s]
            lin_prev = lin
    return barrier_min


@njit(cache=True, error_model="numpy")
def _relaxed_rows(work):
    """The relaxed QP over (U, sigma): C U - sigma <= d, sigma >= 0 and the box as bounds
    (its d is the QP's own array, its slack block and zero slack costs set by make_work):
    the QP's cost and rows copied in."""
    qp, relaxed = work.qp, work.relaxed
    nv, n_cbf = qp.q.size, qp.C.shape[0]
    for s in range(nv):
        relaxed.q[s] = qp.q[s]
    for row in range(n_cbf):
        for s in range(nv):
            relaxed.C[row, s] = qp.C[row, s]


@njit(cache=True, error_model="numpy")
def mpc_cbf_solve(x, model, work, u):
    """One MPC-CBF solve at x: u gets the first input (unclipped), the plan the solution.

    Returns:
        (outcome, largest slack, smallest barrier at x): the outcome SOLVED, INFEASIBLE
        (u from the relaxed QP, whose least slack exceeds INFEASIBLE_SLACK), SOLVER_ERROR
        (the solver stopped, or proved infeasible a QP whose least slack is ~0; u from the
        relaxed QP) or FAILED (neither solved; u = 0, the plan kept); the slack 0 if solved, NaN
        if failed.
    """
    barrier_min = mpc_cbf_rows(x, model, work)
    outcome, slack = solve_rows(work, u)
    return outcome, slack, barrier_min


@njit(cache=True, error_model="numpy")
def _shift_warm(solver, n_cbf, N, m):
    """The last optimum's active rows, moved one period on (as the plan is): step k's rows
    become step k - 1's, step 0's go, the last step's stay as well. Rows are numbered as
    :mod:`cdfbench.solvers.dense_qp` does: the CBF rows (o N + k), then the bounds
    (n_cbf + 2 (k m + j) + side)."""
    n_warm = int(solver.warm_count[0])
    old = solver.warm[:n_warm].copy()
    shifted = 0
    for a in range(n_warm):
        row = old[a]
        if row < n_cbf:
            block, k, width = row - row % N, row % N, 1
        else:
            bound = row - n_cbf
            block, k, width = n_cbf + bound % (2 * m), bound // (2 * m), 2 * m
        for new_k in (k - 1, k):
            keep = (new_k == k - 1 and k > 0) or (new_k == k and k == N - 1)
            if keep and shifted < solver.warm.size:
                solver.warm[shifted] = block + new_k * width
                shifted += 1
    solver.warm_count[0] = shifted


@njit(cache=True, error_model="numpy")
def solve_rows(work, u):
    """Solve the QP in work (filled) as :func:`mpc_cbf_solve` does; (outcome, slack)."""
    N, m = work.plan.shape
    nv = N * m
    solver = work.solver
    _shift_warm(solver, work.qp.C.shape[0], N, m)
    status, na = solve_dense_qp(work.qp, solver)
    if status == OPTIMAL:
        for a in range(na):
            solver.warm[a] = solver.active[a]
        solver.warm_count[0] = na
        solution, outcome, slack = solver.w, SOLVED, 0.0
    else:
        solver.warm_count[0] = 0
        _relaxed_rows(work)
        relaxed, _ = solve_dense_qp(work.relaxed, work.solver_relaxed)
        if relaxed != OPTIMAL:
            for j in range(m):
                u[j] = 0.0
            return FAILED, np.nan
        solution = work.solver_relaxed.w
        slack, scale = 0.0, 0.0
        for s in range(nv, solution.size):
            slack = max(slack, solution[s])
        for row in range(work.qp.d.size):
            scale = max(scale, abs(work.qp.d[row]))
        # as QPController.solve_step tells them: infeasible when the least slack is not ~0
        infeasible = status == 1 and slack > INFEASIBLE_SLACK * (1.0 + scale)
        outcome = INFEASIBLE if infeasible else SOLVER_ERROR
    for k in range(N):
        for j in range(m):
            work.plan[k, j] = solution[k * m + j]
    work.state[0] = 1.0
    for j in range(m):
        u[j] = solution[j]
    return outcome, slack


@njit(cache=True, error_model="numpy")
def violation(work, outcome):
    """The largest violation of the rows and bounds the answer was solved under (the
    relaxed QP's when it was relaxed; NaN if neither solved)."""
    if outcome == FAILED:
        return np.nan
    qp, w = (work.qp, work.solver.w) if outcome == SOLVED else (work.relaxed, work.solver_relaxed.w)
    worst = 0.0
    for row in range(qp.C.shape[0]):
        v = -qp.d[row]
        for i in range(w.size):
            v += qp.C[row, i] * w[i]
        worst = max(worst, v)
    for i in range(w.size):
        worst = max(worst, qp.lb[i] - w[i], w[i] - qp.ub[i])
    return worst


# control() from Python: one structref holds both records, so a call unboxes one pointer
# (a namedtuple of 50 arrays costs 11 us to type at every call, the solve about 20)
@structref.register
class MPCHandleType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class MPCHandle(structref.StructRefProxy):
    """(model, work) for :func:`handle_step` and :func:`handle_solve_rows`."""


structref.define_proxy(MPCHandle, MPCHandleType, ["model", "work"])


@njit(cache=True)
def new_handle(model, work):
    """A handle on the two records (their arrays shared, not copied), made in compiled
    code: the proxy's own constructor compiles anew in every process, a second."""
    return MPCHandle(model, work)


@njit(cache=True, error_model="numpy")
def handle_step(x, handle, u):
    """:func:`mpc_cbf_solve` and :func:`violation` in one call."""
    outcome, slack, barrier_min = mpc_cbf_solve(x, handle.model, handle.work, u)
    return outcome, slack, barrier_min, violation(handle.work, outcome)


@njit(cache=True, error_model="numpy")
def handle_solve_rows(handle, u):
    """:func:`solve_rows` (the rows filled from Python) and :func:`violation`."""
    outcome, slack = solve_rows(handle.work, u)
    return outcome, slack, violation(handle.work, outcome)


__all__ = ["FAILED", "INFEASIBLE", "MPCHandle", "MPCModel", "MPCWork", "SOLVED",
           "SOLVER_ERROR", "handle_solve_rows", "handle_step", "make_model", "make_work",
           "mpc_cbf_rows", "mpc_cbf_solve", "new_handle", "solve_rows", "violation"]  # fmt: skip


# the batched loop's record (cdfbench.model.batched): the model's fields (it serves as the
# model: numba's parallel loop cannot take a record nested in another), then the hand-over
# radius (0: none), the control period and the input box of MPCCBF
MPCCBFLaw = namedtuple("MPCCBFLaw", (*MPCModel._fields, "eta", "period", "lo", "hi"))


@njit(cache=True)
def _batched_work(law, n, m):
    """The plan and scratch, the input held over a period, [next solve time, held or not]."""
    return make_work(law), np.zeros(m), np.array([-np.inf, 0.0])


@njit(cache=True, error_model="numpy")
def _batched_step(law, work, x, now, u):
    """As MPCCBF.control with mpc_exact: the LQR within eta, the held input within a period,
    else a solve (its input clipped and held)."""
    clock, m = work[2], u.size  # the plan's records read only when it solves
    target = law.target
    dist = 0.0
    for i in range(x.size):
        dist += (x[i] - target[i]) ** 2
    if law.eta > 0.0 and math.sqrt(dist) <= law.eta:
        lqr_control(x, target, law.K, law.u_eq, law.lo, law.hi, u)
        return batched.SOLVED
    held = work[1]
    if clock[1] > 0.0 and now < clock[0] - 1e-9:
        for i in range(m):
            u[i] = held[i]
        return batched.SOLVED
    outcome, _, _ = mpc_cbf_solve(x, law, work[0], u)
    if outcome != SOLVED and outcome != INFEASIBLE:
        return batched.UNSOLVED  # the solver stopped short: the one-at-a-time path's
    lo, hi = law.lo, law.hi
    for i in range(m):
        u[i] = min(max(u[i], lo[i]), hi[i])
        held[i] = u[i]
    clock[0], clock[1] = now + law.period, 1.0
    return batched.RELAXED if outcome == INFEASIBLE else batched.SOLVED


batched.register_law(MPCCBFLaw, work=_batched_work, step=_batched_step)
