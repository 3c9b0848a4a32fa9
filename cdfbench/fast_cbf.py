"""CLF-CBF-QP in compiled code for batched rollouts (basin maps): an exact dense QP solver
for its few variables by enumerating active sets, and the CLF and CBF rows for spheres.

The QP has n_v = m + 1 variables (u, delta) and 1 + K + 2 m + 1 rows (CLF, CBFs, the box,
delta >= 0). A strictly convex QP's optimum is the unique point that satisfies the KKT
conditions for some set of at most n_v active rows, so trying the sets in order of size
finds it exactly. No set satisfying them means the QP is infeasible; the batched rollout
then leaves that start to the one-at-a-time path (with its relaxed fallback).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cdfbench.fast_rows import SINGLE_INTEGRATOR

TOL = 1e-10


@njit(cache=True, error_model="numpy")
def _try_set(H, q, G, h, rows, k, w, lam):
    """Solve the KKT system with rows[:k] active; return True if it is the optimum."""
    n = q.size
    size = n + k
    M = np.zeros((size, size))
    r = np.zeros(size)
    for i in range(n):
        M[i, i] = H[i]
        r[i] = -q[i]
    for a in range(k):
        for i in range(n):
            M[i, n + a] = G[rows[a], i]
            M[n + a, i] = G[rows[a], i]
        r[n + a] = h[rows[a]]
    # Gaussian elimination with partial pivoting (size <= 6)
    for c in range(size):
        piv = c
        for i in range(c + 1, size):
            if abs(M[i, c]) > abs(M[piv, c]):
                piv = i
        if abs(M[piv, c]) < 1e-13:
            return False  # dependent rows: not a vertex set
        if piv != c:
            for j in range(size):
                M[c, j], M[piv, j] = M[piv, j], M[c, j]
            r[c], r[piv] = r[piv], r[c]
        for i in range(c + 1, size):
            f = M[i, c] / M[c, c]
            if f != 0.0:
                for j in range(c, size):
                    M[i, j] -= f * M[c, j]
                r[i] -= f * r[c]
    sol = np.zeros(size)
    for i in range(size - 1, -1, -1):
        v = r[i]
        for j in range(i + 1, size):
            v -= M[i, j] * sol[j]
        sol[i] = v / M[i, i]
    for a in range(k):
        if sol[n + a] < -TOL:
            return False  # a multiplier of the wrong sign
    for row in range(G.shape[0]):
        v = -h[row]
        for i in range(n):
            v += G[row, i] * sol[i]
        if v > TOL * (1.0 + abs(h[row])):
            return False  # an inactive row violated
    for i in range(n):
        w[i] = sol[i]
    for a in range(k):
        lam[a] = sol[n + a]
    return True


@njit(cache=True, error_model="numpy")
def solve_small_qp(H, q, G, h, w):
    """min 1/2 w^T diag(H) w + q^T w s.t. G w <= h, exactly, for at most 3 variables.

    Returns True (w holds the optimum) or False (infeasible).
    """
    n = q.size
    n_rows = G.shape[0]
    rows = np.zeros(3, dtype=np.int64)
    lam = np.zeros(3)
    if _try_set(H, q, G, h, rows, 0, w, lam):
        return True
    for a in range(n_rows):
        rows[0] = a
        if _try_set(H, q, G, h, rows, 1, w, lam):
            return True
    if n >= 2:
        for a in range(n_rows):
            for b in range(a + 1, n_rows):
                rows[0], rows[1] = a, b
                if _try_set(H, q, G, h, rows, 2, w, lam):
                    return True
    if n >= 3:
        for a in range(n_rows):
            for b in range(a + 1, n_rows):
                for c in range(b + 1, n_rows):
                    rows[0], rows[1], rows[2] = a, b, c
                    if _try_set(H, q, G, h, rows, 3, w, lam):
                        return True
    return False


@njit(cache=True, error_model="numpy")
def clf_cbf_rows(x, target, P, K, u_eq, obs, c_rate, p_weight, gamma, code, damping, lo, hi,
                 H, q, G, h):  # fmt: skip
    """Fill the CLF-CBF-QP (H diagonal, q, G, h) at x, as baselines.clf_cbf_qp builds it."""
    n, m = x.size, lo.size
    if code == SINGLE_INTEGRATOR:
        f = np.zeros(n)
    else:  # Duffing, x1^3 as in Duffing.f
        f = np.array([x[1], x[0] - x[0] * x[0] * x[0] - damping * x[1]])
    e = x - target
    grad_V = 2.0 * (P @ e)
    V = e @ (P @ e)
    for i in range(m):
        H[i] = 1.0
        v = u_eq[i]
        for k in range(n):
            v -= K[i, k] * e[k]
        q[i] = -v
    H[m] = p_weight
    q[m] = 0.0
    G[:, :] = 0.0
    # CLF: LgV u - delta <= -LfV - c V   (g = I, or e2 for Duffing)
    for i in range(m):
        G[0, i] = grad_V[i] if code == SINGLE_INTEGRATOR else grad_V[1]
    G[0, m] = -1.0
    h[0] = -(grad_V @ f) - c_rate * V
    for o in range(obs.shape[0]):
        grad_h = 2.0 * (x - obs[o, :n])
        hk = 0.0
        for i in range(n):
            hk += (x[i] - obs[o, i]) ** 2
        hk -= obs[o, n]
        for i in range(m):
            G[1 + o, i] = -(grad_h[i] if code == SINGLE_INTEGRATOR else grad_h[1])
        h[1 + o] = grad_h @ f + gamma * hk
    base = 1 + obs.shape[0]
    for i in range(m):  # box rows, then delta >= 0
        G[base + 2 * i, i] = 1.0
        h[base + 2 * i] = hi[i]
        G[base + 2 * i + 1, i] = -1.0
        h[base + 2 * i + 1] = -lo[i]
    G[base + 2 * m, m] = -1.0
    h[base + 2 * m] = 0.0


__all__ = ["clf_cbf_rows", "solve_small_qp"]
