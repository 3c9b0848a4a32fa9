r"""A compiled dense QP solver for the predictive filters' small QPs: the dual active-set
method of Goldfarb and Idnani (1983), the algorithm of the ``quadprog`` package, in numba so
that a compiled rollout can call it.

It solves min 1/2 w^T H w + q^T w subject to C w <= d and lb <= w <= ub for a positive
definite H, given J0 = L^{-T} (H = L L^T; the MPC's H is fixed per scenario, so L is
factored once). It starts at the unconstrained minimum and adds one violated row at a time,
keeping every iterate dual feasible; the active rows' normals are kept as J^T N = [R; 0]
(J orthogonal in H's metric, R upper triangular) and updated by Givens rotations. A row it
cannot add (no primal step along it and no multiplier to drop) proves the QP infeasible.
Bounds are rows too (index n_rows + 2 i: w_i <= ub_i, n_rows + 2 i + 1: -w_i <= -lb_i) but
cost one comparison to check, not a dot product.

The warm rows (the previous solve's active set) are tried first as the active set itself:
one KKT solve and a check of every row and multiplier. If they are not the optimum's, they
are the first rows added while they are violated. Any order of adding violated rows reaches
the same unique optimum, so a warm start changes only how soon. ``tests/test_mpc_exact.py``
checks the optimum against quadprog and daqp on random feasible and infeasible QPs, and the
MPC's QPs against quadprog, daqp, piqp and clarabel.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

OPTIMAL, INFEASIBLE, ITERATION_LIMIT = 0, 1, 2
FEASIBILITY_TOL = 1e-10  # a row holds when its excess is <= FEASIBILITY_TOL (1 + |d_i|)
ZERO_STEP = 1e-14  # ||J2^T n||^2 below this: no primal step along the added row

# the QP: J0 = L^{-T} (n, n), q (n,), C (n_rows, n), d (n_rows,), lb, ub (n,) (+-inf: none)
DenseQP = namedtuple("DenseQP", ["J0", "q", "C", "d", "lb", "ub"])
# the solver's arrays: the solution w (n,), the active rows and their multipliers (n and
# n + 1), the warm rows (any length) and how many are set (warm_count[0]), and scratch
QPWork = namedtuple("QPWork", ["w", "lam", "active", "warm", "warm_count", "J", "R", "dvec", "z",
                               "r", "row"])  # fmt: skip


@njit(cache=True)
def qp_work(n, n_warm):
    """Fresh solver arrays for n variables and up to n_warm warm rows (compiled, so that a
    batched trajectory can make its own)."""
    return QPWork(np.zeros(n), np.zeros(n + 1), np.zeros(n, dtype=np.int64),
                  np.zeros(n_warm, dtype=np.int64), np.zeros(1, dtype=np.int64),
                  np.zeros((n, n)), np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(n),
                  np.zeros(n))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _excess(qp, index, w):
    """C_i w - d_i of row ``index`` (a bound's for index >= n_rows); -inf: no such bound."""
    n_rows = qp.C.shape[0]
    if index < n_rows:
        v = -qp.d[index]
        for i in range(w.size):
            v += qp.C[index, i] * w[i]
        return v
    j, lower = (index - n_rows) // 2, (index - n_rows) % 2
    return qp.lb[j] - w[j] if lower else w[j] - qp.ub[j]


@njit(cache=True, error_model="numpy")
def _rhs(qp, index):
    n_rows = qp.C.shape[0]
    if index < n_rows:
        return qp.d[index]
    j, lower = (index - n_rows) // 2, (index - n_rows) % 2
    return -qp.lb[j] if lower else qp.ub[j]


@njit(cache=True, error_model="numpy")
def _row(qp, index, out):
    """out = the coefficients of row ``index`` (a bound's: +-e_j)."""
    n_rows = qp.C.shape[0]
    if index < n_rows:
        for i in range(out.size):
            out[i] = qp.C[index, i]
        return
    for i in range(out.size):
        out[i] = 0.0
    j, lower = (index - n_rows) // 2, (index - n_rows) % 2
    out[j] = -1.0 if lower else 1.0


@njit(cache=True, error_model="numpy")
def _rotation(a, b):
    """(c, s, rho) with c a + s b = rho and -s a + c b = 0."""
    rho = math.hypot(a, b)
    if rho == 0.0:
        return 1.0, 0.0, 0.0
    return a / rho, b / rho, rho


@njit(cache=True, error_model="numpy")
def _rotate_columns(J, i, j, c, s):
    """Columns i, j of J become c J_i + s J_j and -s J_i + c J_j."""
    for r in range(J.shape[0]):
        a, b = J[r, i], J[r, j]
        J[r, i] = c * a + s * b
        J[r, j] = -s * a + c * b


@njit(cache=True, error_model="numpy")
def _drop(work, na, l):
    """Remove the l-th of the na active rows; returns na - 1. lam[na] (the multiplier of the
    row being added) moves down with the others."""
    J, R, active, lam = work.J, work.R, work.active, work.lam
    for j in range(l, na - 1):
        active[j] = active[j + 1]
        for i in range(na):
            R[i, j] = R[i, j + 1]
    for j in range(l, na + 1):
        lam[j] = lam[j + 1] if j + 1 <= na else 0.0
    for j in range(l, na - 1):  # R is Hessenberg from column l: rotate rows j, j + 1 back
        c, s, rho = _rotation(R[j, j], R[j + 1, j])
        R[j, j], R[j + 1, j] = rho, 0.0
        for k in range(j + 1, na - 1):
            a, b = R[j, k], R[j + 1, k]
            R[j, k] = c * a + s * b
            R[j + 1, k] = -s * a + c * b
        _rotate_columns(J, j, j + 1, c, s)
    for i in range(na):
        R[i, na - 1] = 0.0
    return na - 1


@njit(cache=True, error_model="numpy")
def _holds(qp, w):
    """Whether every row and bound holds at w (within FEASIBILITY_TOL)."""
    n_rows, n = qp.C.shape[0], w.size
    for index in range(n_rows + 2 * n):
        if not _excess(qp, index, w) <= FEASIBILITY_TOL * (1.0 + abs(_rhs(qp, index))):
            return False  # violated, or NaN
    return True


@njit(cache=True, error_model="numpy")
def _on_warm_rows(qp, work, k):
    """The optimum if warm[:k] is its active set: w (w0 = -H^{-1} q on entry) minimises the
    cost on C_A w = d_A: lam = -(C_A H^{-1} C_A^T)^{-1} (d_A - C_A w0), w = w0 - H^{-1} C_A^T
    lam. True if lam >= 0 and every row holds. J and R serve as scratch (M = C_A J0 and the
    Cholesky factor of M M^T)."""
    n, n_index = qp.q.size, qp.C.shape[0] + 2 * qp.q.size
    M, S, lam, w, row = work.J, work.R, work.lam, work.w, work.row
    for a in range(k):
        index = work.warm[a]
        if not (0 <= index < n_index and math.isfinite(_rhs(qp, index))):
            return False  # no such row, or an absent (infinite) bound
        _row(qp, index, row)
        for j in range(n):
            v = 0.0
            for i in range(n):
                v += row[i] * qp.J0[i, j]
            M[a, j] = v
        lam[a] = _excess(qp, index, w)  # -(d_A - C_A w0)
    for a in range(k):  # S = M M^T = L L^T, in place
        for b in range(a + 1):
            v = 0.0
            for j in range(n):
                v += M[a, j] * M[b, j]
            for c in range(b):
                v -= S[a, c] * S[b, c]
            if a == b:
                if v <= ZERO_STEP:
                    return False  # dependent rows
                S[a, a] = math.sqrt(v)
            else:
                S[a, b] = v / S[b, b]
    for a in range(k):  # lam = S^{-1} (C_A w0 - d_A)
        v = lam[a]
        for c in range(a):
            v -= S[a, c] * lam[c]
        lam[a] = v / S[a, a]
    for a in range(k - 1, -1, -1):
        v = lam[a]
        for c in range(a + 1, k):
            v -= S[c, a] * lam[c]
        lam[a] = v / S[a, a]
        if not lam[a] >= -FEASIBILITY_TOL:
            return False  # a multiplier of the wrong sign, or NaN
    for j in range(n):  # w -= J0 (M^T lam)
        v = 0.0
        for a in range(k):
            v += M[a, j] * lam[a]
        for i in range(n):
            w[i] -= qp.J0[i, j] * v
    return _holds(qp, w)


@njit(cache=True, error_model="numpy")
def solve_dense_qp(qp, work):
    """min 1/2 w^T H w + q^T w s.t. C w <= d, lb <= w <= ub (the module docstring).

    ``work.w`` gets the optimum, ``work.active[:na]`` its active rows (bounds numbered
    after the rows) and ``work.lam[:na]`` their multipliers; the first
    ``work.warm_count[0]`` entries of ``work.warm`` are tried first.

    Returns:
        (status, na): OPTIMAL, INFEASIBLE (w is then the last iterate) or ITERATION_LIMIT.
    """
    J0, q, C = qp.J0, qp.q, qp.C
    w, lam, active, J, R, dvec, z, r, row = (work.w, work.lam, work.active, work.J, work.R,
                                             work.dvec, work.z, work.r, work.row)  # fmt: skip
    n, n_rows = q.size, C.shape[0]
    n_index = n_rows + 2 * n
    for i in range(n):  # w = -H^{-1} q = -J0 J0^T q
        z[i] = 0.0
        for k in range(n):
            z[i] += J0[k, i] * q[k]
    for i in range(n):
        w[i] = 0.0
        for k in range(n):
            w[i] -= J0[i, k] * z[k]
    n_warm = min(int(work.warm_count[0]), work.warm.size)
    if 0 < n_warm <= n:  # the warm rows may be the active set: one KKT solve tells
        for i in range(n):
            dvec[i] = w[i]  # w0, kept
        if _on_warm_rows(qp, work, n_warm):
            for a in range(n_warm):
                active[a] = work.warm[a]
            return OPTIMAL, n_warm
        for i in range(n):
            w[i] = dvec[i]
    for i in range(n):
        for j in range(n):
            J[i, j] = J0[i, j]
            R[i, j] = 0.0
    na = 0
    for _ in range(10 * (n + n_index) + 10):  # an iteration limit, never met in the tests
        p, worst = -1, 0.0  # the row to add: a violated warm row first, else the worst
        for pass_ in range(2):
            for idx in range(n_warm if pass_ == 0 else n_index):
                index = work.warm[idx] if pass_ == 0 else idx
                if not 0 <= index < n_index:
                    continue
                excess = _excess(qp, index, w)
                if excess > FEASIBILITY_TOL * (1.0 + abs(_rhs(qp, index))) and excess > worst:
                    is_active = False
                    for a in range(na):
                        is_active = is_active or active[a] == index
                    if not is_active:
                        p, worst = index, excess
            if p >= 0:
                break
        if p < 0:
            return OPTIMAL, na
        lam[na] = 0.0
        slack = -worst  # n_p^T w - b_p with n_p = -(row p), b_p = -d_p: negative
        _row(qp, p, row)
        while True:
            for i in range(n):  # dvec = J^T n_p
                v = 0.0
                for k in range(n):
                    v -= J[k, i] * row[k]
                dvec[i] = v
            norm2 = 0.0
            for i in range(na, n):
                norm2 += dvec[i] * dvec[i]
            for k in range(n):  # z = J2 d2, the primal step direction
                v = 0.0
                for i in range(na, n):
                    v += J[k, i] * dvec[i]
                z[k] = v
            for i in range(na - 1, -1, -1):  # r = R^{-1} d1, the dual one
                v = dvec[i]
                for j in range(i + 1, na):
                    v -= R[i, j] * r[j]
                r[i] = v / R[i, i]
            t1, l = np.inf, -1  # the longest dual step keeping the multipliers >= 0
            for j in range(na):
                if r[j] > 0.0 and lam[j] / r[j] < t1:
                    t1, l = lam[j] / r[j], j
            t2 = max(-slack, 0.0) / norm2 if norm2 > ZERO_STEP else np.inf
            if t1 == np.inf and t2 == np.inf:
                return INFEASIBLE, na
            if t2 == np.inf:  # a step in the dual only, then drop row l
                if l < 0:
                    return ITERATION_LIMIT, na  # no row to drop: an invariant broken
                for j in range(na):
                    lam[j] -= t1 * r[j]
                lam[na] += t1
                na = _drop(work, na, l)
                continue
            t = min(t1, t2)
            for k in range(n):
                w[k] += t * z[k]
            for j in range(na):
                lam[j] -= t * r[j]
            lam[na] += t
            if t2 <= t1:  # a full step: add row p
                for j in range(n - 1, na, -1):
                    c, s, rho = _rotation(dvec[j - 1], dvec[j])
                    dvec[j - 1], dvec[j] = rho, 0.0
                    _rotate_columns(J, j - 1, j, c, s)
                for i in range(na + 1):
                    R[i, na] = dvec[i]
                active[na] = p
                na += 1
                break
            if l < 0:
                return ITERATION_LIMIT, na  # no row to drop: an invariant broken
            na = _drop(work, na, l)  # a partial step: drop l, try p again
            slack = -_excess(qp, p, w)  # < 0 but for roundoff: then t2 = 0 adds p at once
    return ITERATION_LIMIT, na


def inverse_cholesky_transpose(H: np.ndarray) -> np.ndarray:
    """J0 = L^{-T} for H = L L^T (raises numpy's LinAlgError if H is not positive definite)."""
    L = np.linalg.cholesky(np.asarray(H, dtype=float))
    return np.ascontiguousarray(np.linalg.inv(L).T)


def solve_dense(H, q, C=None, d=None, lb=None, ub=None, warm=None):
    """Python entry: (status, w, active rows, their multipliers) of the QP above."""
    q = np.ascontiguousarray(q, dtype=float)
    n = q.size
    C = np.zeros((0, n)) if C is None else np.asarray(C, dtype=float).reshape(-1, n)
    d = np.zeros(0) if d is None else np.asarray(d, dtype=float)
    lb = np.full(n, -np.inf) if lb is None else np.asarray(lb, dtype=float)
    ub = np.full(n, np.inf) if ub is None else np.asarray(ub, dtype=float)
    warm = np.zeros(0, dtype=np.int64) if warm is None else np.asarray(warm, dtype=np.int64)
    c = np.ascontiguousarray
    qp = DenseQP(inverse_cholesky_transpose(H), q, c(C), c(d), c(lb), c(ub))
    work = qp_work(n, warm.size)
    work.warm[:] = warm
    work.warm_count[0] = warm.size
    status, na = solve_dense_qp(qp, work)
    return status, work.w.copy(), work.active[:na].copy(), work.lam[:na].copy()


__all__ = ["INFEASIBLE", "ITERATION_LIMIT", "OPTIMAL", "DenseQP", "QPWork",
           "inverse_cholesky_transpose", "qp_work", "solve_dense", "solve_dense_qp"]  # fmt: skip
