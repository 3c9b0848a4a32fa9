"""CLF-CBF-QP's exact solver (``cbf_exact``, its main solver in the grid and in batched
rollouts): a dense QP solver for its few variables by enumerating active sets (the CLF and
CBF rows it solves are built in :mod:`baselines.cbf_qp_law`).

The QP has n_v = m + 1 variables (u, delta) and 1 + K + 2 m + 1 rows (CLF, CBFs, the box,
delta >= 0). A strictly convex QP's optimum is the unique point that satisfies the KKT
conditions for some set of at most n_v active rows, so trying the sets in order of size
finds it exactly. No set satisfying them means the QP is infeasible.

The relaxed QP (a slack sigma_k >= 0 on each CBF row, cost W sigma_k^2, as
:func:`cdfbench.solvers.qp.relax_rows` builds it) is solved in (u, delta) alone: the slacks are
sigma_k = max(0, g_k w - h_k), so for each set S of rows with a positive slack the cost is
the quadratic 1/2 w^T (H + 2 W sum_S g g^T) w + (q - 2 W sum_S h_k g_k)^T w under the hard
rows, and the S whose optimum gives exactly S's rows a positive slack is the answer.
"""

from __future__ import annotations

import numpy as np
from numba import njit

TOL = 1e-10
UNCONTROLLED = 1e-9  # ||L_g h|| below this: the CBF row cannot act


@njit(cache=True, error_model="numpy")
def _try_set(qp, rows, k, w, lam, scratch):
    """Solve the KKT system of qp = (H, q, G, h) (H a full matrix) with rows[:k] active;
    True if optimal. scratch = (M (6, 6), r, sol (6,)) (allocating them here cost most of
    the solve). Callers pass ``k`` as an int64, never a literal: numba compiled this
    function once per literal count, four more compiles (about 6 s cold)."""
    H, q, G, h = qp
    M, r, sol = scratch
    n = q.size
    size = n + k
    for i in range(size):
        r[i] = 0.0
        sol[i] = 0.0
        for j in range(size):
            M[i, j] = 0.0
    for i in range(n):
        for j in range(n):
            M[i, j] = H[i, j]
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
def _solve_dense(H, q, G, h, w, warm):
    """min 1/2 w^T H w + q^T w s.t. G w <= h for at most 3 variables; False if infeasible.

    warm: int64 (4,): warm[0] active rows warm[1:1+warm[0]] of the last optimum (warm[0] < 0:
    none), tried first, and overwritten with this optimum's. The optimum is unique, so the
    warm start changes only how soon it is found."""
    n = q.size
    n_rows = G.shape[0]
    rows = np.zeros(3, dtype=np.int64)
    lam = np.zeros(3)
    qp, scratch = (H, q, G, h), (np.empty((6, 6)), np.empty(6), np.empty(6))
    k = warm[0]
    usable = 0 <= k <= n
    for a in range(max(k, 0)):
        usable = usable and 0 <= warm[1 + a] < n_rows
    if usable:
        for a in range(k):
            rows[a] = warm[1 + a]
        if _try_set(qp, rows, k, w, lam, scratch):
            return True
    found = -1
    if _try_set(qp, rows, np.int64(0), w, lam, scratch):
        found = 0
    if found < 0:
        for a in range(n_rows):
            rows[0] = a
            if _try_set(qp, rows, np.int64(1), w, lam, scratch):
                found = 1
                break
    if found < 0 and n >= 2:
        for a in range(n_rows):
            for b in range(a + 1, n_rows):
                rows[0], rows[1] = a, b
                if _try_set(qp, rows, np.int64(2), w, lam, scratch):
                    found = 2
                    break
            if found >= 0:
                break
    if found < 0 and n >= 3:
        for a in range(n_rows):
            for b in range(a + 1, n_rows):
                for c in range(b + 1, n_rows):
                    rows[0], rows[1], rows[2] = a, b, c
                    if _try_set(qp, rows, np.int64(3), w, lam, scratch):
                        found = 3
                        break
                if found >= 0:
                    break
            if found >= 0:
                break
    if found < 0:
        return False
    warm[0] = found
    for a in range(found):
        warm[1 + a] = rows[a]
    return True


@njit(cache=True, error_model="numpy")
def solve_small_qp(H, q, G, h, w, warm):
    """min 1/2 w^T diag(H) w + q^T w s.t. G w <= h, exactly, for at most 3 variables;
    ``warm`` as in :func:`_solve_dense` (``cold_start()`` for none).

    Returns True (w holds the optimum) or False (infeasible).
    """
    return _solve_dense(np.diag(H), q, G, h, w, warm)


@njit(cache=True)
def cold_start():
    """A warm-start record that holds no active set (from Python or compiled code)."""
    return np.array([-1, 0, 0, 0], dtype=np.int64)


MAX_SOFT = 12  # relaxed QPs with more CBF rows (2^K slack patterns) are not solved here


@njit(cache=True, error_model="numpy")
def solve_relaxed_qp(H, q, G, h, first_soft, n_soft, weight, w):
    """The relaxed QP: rows first_soft .. first_soft + n_soft - 1 of G w <= h get a slack
    of cost weight * sigma^2, the other rows stay hard. Exact, by trying the sets of rows
    with a positive slack in order of size (see the module docstring).

    Returns:
        the largest slack (w holds the optimum), or -1.0 if not solved (n_soft > MAX_SOFT,
        or the hard rows alone are infeasible).
    """
    if n_soft > MAX_SOFT:
        return -1.0
    n = q.size
    n_hard = G.shape[0] - n_soft
    G_hard, h_hard = np.empty((n_hard, n)), np.empty(n_hard)
    r = 0
    for row in range(G.shape[0]):
        if not first_soft <= row < first_soft + n_soft:
            G_hard[r], h_hard[r] = G[row], h[row]
            r += 1
    Hs, qs = np.empty((n, n)), np.empty(n)
    none = cold_start()  # no warm start: a different QP for every slack set
    for size in range(n_soft + 1):
        for mask in range(1 << n_soft):
            count = 0
            for k in range(n_soft):
                count += (mask >> k) & 1
            if count != size:
                continue
            Hs[:, :] = 0.0
            for i in range(n):
                Hs[i, i] = H[i]
                qs[i] = q[i]
            for k in range(n_soft):
                if (mask >> k) & 1:
                    row = first_soft + k
                    for i in range(n):
                        qs[i] -= 2.0 * weight * h[row] * G[row, i]
                        for j in range(n):
                            Hs[i, j] += 2.0 * weight * G[row, i] * G[row, j]
            none[0] = -1
            if not _solve_dense(Hs, qs, G_hard, h_hard, w, none):
                continue
            largest, consistent = 0.0, True
            for k in range(n_soft):
                row = first_soft + k
                v = -h[row]
                for i in range(n):
                    v += G[row, i] * w[i]
                tol = TOL * (1.0 + abs(h[row]))
                if ((mask >> k) & 1 and v < -tol) or (not (mask >> k) & 1 and v > tol):
                    consistent = False
                    break
                largest = max(largest, v)
            if consistent:
                return largest
    return -1.0


@njit(cache=True, error_model="numpy")
def row_violation(G, h, w, skip_from, skip_count):
    """max(0, max_r (G_r w - h_r)) over the rows outside skip_from .. + skip_count."""
    worst = 0.0
    for row in range(G.shape[0]):
        if skip_from <= row < skip_from + skip_count:
            continue
        v = -h[row]
        for i in range(w.size):
            v += G[row, i] * w[i]
        worst = max(worst, v)
    return worst


__all__ = ["cold_start", "row_violation", "solve_relaxed_qp", "solve_small_qp"]
