r"""An exact solver for the QP-CDF QP that exploits its structure (compiled with numba).

The QP-CDF QP is separable but for one scalar coupling. Its blocks u^0..u^n each have a
box and at most one half-space, and only the trace row ties them:

.. math::
    \min \sum_j \|u^j - r_j\|^2 \;\text{s.t.}\; a_j^\top u^j \ge b_j,\; lo \le u^j \le hi,\;
    -\beta' \le \textstyle\sum_j c_j^\top u^j \le \beta'.

(The margin s sits at s_min in every solution: lowering it relaxes the coupling and lowers
the cost, so beta' = beta - s_min.) For a multiplier lambda of the coupling each block is
the projection of p_j = r_j - lambda c_j / 2 onto {half-space and box}: u = clip(p + mu a)
with the scalar mu found exactly on the sorted breakpoints of a piecewise-linear function.
The coupling value tau(lambda) is non-increasing and piecewise linear in lambda, and its
slope on the current piece is known from the blocks' free coordinates, so Newton's method
lands on the root as soon as it reaches the root's piece (2-3 evaluations typically), kept
inside a bracket (false position, bisection when that stalls). The relaxed QP (a slack on
each half-space, weight W) has the same structure: mu = W (b - a^T u).

Speed: the evaluation of tau is one flat loop on purpose. Helpers taking arrays, inlined
into a loop, made numba count references on every call (5-6x slower, measured).

Tested against clarabel and quadprog at high accuracy in ``tests/test_cdf_exact.py``.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

# the QP's data: A (P, m) half-space normals a_j, b (P,) their right-hand sides, active (P,)
# the rows present, C (P, m) the coupling coefficients, R (P, m) the points the cost pulls
# to, lo and hi (m,) the box
CDFQP = namedtuple("CDFQP", "A b active C R lo hi")
OPTIMAL, INFEASIBLE = 0, 1
NAME = "cdf_exact"
TOLERANCE = 1e-12  # |tau - target| at which lambda is accepted (u is then exact to ~1e-14)


@njit(cache=True, inline="always", error_model="numpy")
def _clip(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


@njit(cache=True, error_model="numpy")
def _block_lp_min(qp, sign, inv_w, j):
    """min c^T u over {a^T u >= b (hard rows only), lo <= u <= hi}, c = sign C[j], exactly.

    By LP duality it is max over nu >= 0 of nu b + sum_i min((c_i - nu a_i) lo_i,
    (c_i - nu a_i) hi_i), a concave piecewise-linear function whose maximum lies at nu = 0 or
    at a breakpoint nu = c_i / a_i.
    """
    C, A, b, active, lo, hi = qp.C, qp.A, qp.b, qp.active, qp.lo, qp.hi
    m = C.shape[1]
    best = 0.0
    for i in range(m):
        c = sign * C[j, i]
        best += min(c * lo[i], c * hi[i])
    if not active[j] or inv_w > 0.0:
        return best
    for k in range(m):
        if A[j, k] == 0.0:
            continue
        nu = sign * C[j, k] / A[j, k]
        if nu <= 0.0:
            continue
        value = nu * b[j]
        for i in range(m):
            w = sign * C[j, i] - nu * A[j, i]
            value += min(w * lo[i], w * hi[i])
        best = max(best, value)
    return best


@njit(cache=True, error_model="numpy")
def _tau_range(qp, inv_w):
    """The smallest and largest coupling value over the feasible blocks."""
    low = high = 0.0
    for j in range(qp.A.shape[0]):
        low += _block_lp_min(qp, 1.0, inv_w, j)
        high -= _block_lp_min(qp, -1.0, inv_w, j)
    return low, high


@njit(cache=True, error_model="numpy")
def _tau(lam, qp, inv_w, U, p, breaks):
    """Solve every block for multiplier lam into U.

    Block j is U[j] = clip(p + mu a) with p = R[j] - lam C[j] / 2, a = A[j], and mu >= 0 the
    root of a^T u + mu inv_w - b (mu = 0 if that is >= 0 at mu = 0). p and breaks (2 m) are
    scratch.

    Returns:
        (tau, dtau/dlam on the piece lam lies in, every half-space can be met in the box).
    """
    A, b, active, C, R, lo, hi = qp
    P, m = A.shape
    tau_all = 0.0
    slope_all = 0.0
    feasible_all = True
    for j in range(P):
        for i in range(m):
            p[i] = R[j, i] - 0.5 * lam * C[j, i]
        if active[j]:
            f0 = -b[j]
            for i in range(m):
                f0 += A[j, i] * _clip(p[i], lo[i], hi[i])
            has_row = f0 < 0.0
        else:
            has_row = False
        mu = 0.0
        if has_row:
            bj = b[j]
            nb = 0
            for i in range(m):
                a = A[j, i]
                if a != 0.0:
                    for side in range(2):
                        t = ((lo[i] if side == 0 else hi[i]) - p[i]) / a
                        if t > 0.0:
                            k = nb
                            while k > 0 and breaks[k - 1] > t:
                                breaks[k] = breaks[k - 1]
                                k -= 1
                            breaks[k] = t
                            nb += 1
            prev, f_prev = 0.0, f0
            found = False
            for k in range(nb):
                t = breaks[k]
                f_t = t * inv_w - bj
                for i in range(m):
                    f_t += A[j, i] * _clip(p[i] + t * A[j, i], lo[i], hi[i])
                if f_t >= 0.0:
                    mu = prev + (t - prev) * (-f_prev) / (f_t - f_prev)
                    found = True
                    break
                prev, f_prev = t, f_t
            if not found:
                if inv_w > 0.0:
                    mu = prev - f_prev / inv_w
                else:
                    mu = prev
                    feasible_all = False
        s_cc = s_ac = s_aa = 0.0
        for i in range(m):
            v = p[i] + mu * A[j, i]
            c = C[j, i]
            if v <= lo[i]:
                v = lo[i]
            elif v >= hi[i]:
                v = hi[i]
            else:
                s_cc += c * c
                s_ac += c * A[j, i]
                s_aa += A[j, i] * A[j, i]
            U[j, i] = v
            tau_all += c * v
        if has_row and mu > 0.0:
            s_aa += inv_w
            gap = s_cc * s_aa - s_ac * s_ac
            slope_all -= 0.5 * gap / s_aa if gap > 1e-9 * s_cc * s_aa else 0.0
        else:
            slope_all -= 0.5 * s_cc
    return tau_all, slope_all, feasible_all


@njit(cache=True, error_model="numpy")
def solve_cdf_exact(qp, beta_p, inv_w, U, scratch):
    """Solve the (relaxed, if inv_w > 0) QP-CDF QP into U (blocks x m).

    Args:
        qp: the :data:`CDFQP` (A, b, active, C, R, lo, hi); beta_p: coupling bound
            beta - s_min; inv_w: 1 / slack weight (0 for the hard QP); scratch: at least
            3 m floats.

    Returns:
        status (OPTIMAL or INFEASIBLE), lam, number of tau evaluations.
    """
    C = qp.C
    m = C.shape[1]
    p = scratch[:m]
    breaks = scratch[m : 3 * m]
    tau0, d, feasible = _tau(0.0, qp, inv_w, U, p, breaks)
    if not feasible:  # a half-space misses the box: no lam helps
        return INFEASIBLE, 0.0, 1
    if abs(tau0) <= beta_p:
        return OPTIMAL, 0.0, 1
    sign = 1.0 if tau0 > beta_p else -1.0
    target = sign * beta_p
    tol = TOLERANCE * (1.0 + beta_p)
    norm2 = 0.0
    for j in range(C.shape[0]):
        for i in range(C.shape[1]):
            norm2 += C[j, i] * C[j, i]
    # search over t = sign * lam >= 0, h(t) = sign * (tau - target) decreasing, h(0) > 0
    h = sign * (tau0 - target)
    step = 2.0 * h / norm2  # the step if no box were active: a lower bound on the root
    t_lo, h_lo = 0.0, h
    t_hi, h_hi = np.inf, 0.0
    t = 0.0
    evals = 1
    width = np.inf
    bisect_next = False
    while True:
        cand = t - h / d if d < 0.0 else np.nan  # Newton from the last point
        if t_hi == np.inf:  # not bracketed: Newton if it moves right, else grow
            if not (cand > t_lo):
                cand = max(4.0 * t_lo, t_lo + step)
        elif bisect_next or not (t_lo < cand < t_hi):
            if bisect_next:
                cand = 0.5 * (t_lo + t_hi)
            else:
                cand = t_lo + (t_hi - t_lo) * h_lo / (h_lo - h_hi)
        tau, d, feasible = _tau(sign * cand, qp, inv_w, U, p, breaks)
        evals += 1
        h = sign * (tau - target)
        t = cand
        if abs(h) <= tol:
            return OPTIMAL, sign * t, evals
        if h > 0.0:
            t_lo, h_lo = t, h
        else:
            t_hi, h_hi = t, h
        if t_hi == np.inf:
            if evals == 8:  # not bracketed yet: can the blocks meet the coupling at all?
                low, high = _tau_range(qp, inv_w)
                if (sign > 0 and low > target) or (sign < 0 and high < target):
                    return INFEASIBLE, sign * t, evals
            if evals > 300:  # the target is the bound itself, reached only as lam -> infinity
                return OPTIMAL, sign * t, evals
        else:
            new_width = t_hi - t_lo
            bisect_next = new_width > 0.5 * width
            width = new_width
            if new_width <= 1e-13 * t_hi or evals > 300:
                break  # at the rounding floor of tau (p and mu a cancel when lam is large)
    _tau(sign * t_hi, qp, inv_w, U, p, breaks)
    return OPTIMAL, sign * t_hi, evals


@njit(cache=True, error_model="numpy")
def max_slack(A, b, active, U):
    """Largest violation max_j (b_j - a_j^T u^j)_+ of the half-spaces at U."""
    worst = 0.0
    for j in range(A.shape[0]):
        if active[j]:
            v = b[j]
            for i in range(A.shape[1]):
                v -= A[j, i] * U[j, i]
            worst = max(worst, v)
    return worst


def solve(A, b, active, C, R, lo, hi, beta_p, relax_weight=None):
    """Python entry: returns (status, U) for the hard QP, or the relaxed one with a weight."""
    U = np.empty_like(A)
    inv_w = 0.0 if relax_weight is None else 1.0 / relax_weight
    scratch = np.empty(3 * A.shape[1])
    status, _, _ = solve_cdf_exact(CDFQP(A, b, active, C, R, lo, hi), beta_p, inv_w, U, scratch)
    return status, U


def as_qp_problem(A, b, active, C, R, lo, hi, beta_p, relax_weight=None):
    """The same QP as a ``qpsolvers.Problem`` over w = [u^0, ..., u^n (, sigma)], for checks."""
    import qpsolvers

    P_blocks, m = A.shape
    n_w = P_blocks * m
    rows = [j for j in range(P_blocks) if active[j]]
    k = len(rows) if relax_weight is not None else 0
    G = np.zeros((len(rows) + 2, n_w + k))
    h = np.zeros(len(rows) + 2)
    for r, j in enumerate(rows):
        G[r, j * m : (j + 1) * m] = -A[j]
        h[r] = -b[j]
        if k:
            G[r, n_w + r] = -1.0
    G[-2, :n_w], G[-1, :n_w] = C.ravel(), -C.ravel()
    h[-2:] = beta_p
    P = 2.0 * np.eye(n_w + k)
    if k:
        P[n_w:, n_w:] *= relax_weight
    q = np.concatenate([-2.0 * R.ravel(), np.zeros(k)])
    lb = np.concatenate([np.tile(lo, P_blocks), np.zeros(k)])
    ub = np.concatenate([np.tile(hi, P_blocks), np.full(k, np.inf)])
    return qpsolvers.Problem(P, q, G, h, lb=lb, ub=ub)


@njit(cache=True, error_model="numpy")
def violation(A, b, active, C, U, lo, hi, beta_p):
    """Largest violation of the hard QP's constraints at U (0 if U is feasible)."""
    worst = max_slack(A, b, active, U)
    tau = 0.0
    for j in range(A.shape[0]):
        for i in range(A.shape[1]):
            tau += C[j, i] * U[j, i]
            worst = max(worst, lo[i] - U[j, i], U[j, i] - hi[i])
    return max(worst, abs(tau) - beta_p)
