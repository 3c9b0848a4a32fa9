"""One whole QP-CDF step in one compiled call: rows, QP, exact solve, relaxed fallback.

Python pays one call per control step; :mod:`cdfbench.sim.batch` calls the same function
from compiled rollout loops, so nothing here allocates: the caller passes the work arrays
(:func:`work_arrays`).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from cdfbench.model import batched
from cdfbench.solvers.cdf_exact import INFEASIBLE, OPTIMAL, max_slack, solve_cdf_exact, violation
from cdfbench.solvers.cdf_rows import cdf_rows


@njit(cache=True)
def work_arrays(n, m):
    """(work, vec, active) for a system with n states and m inputs: work (3, n+1, m) holds
    U, A, R; vec holds b (n+1), the solver's scratch (3 m) and the rows' (2 n). Zeroed, not
    empty: nothing read before it is written may depend on what the memory held before."""
    work = np.zeros((3, n + 1, m))
    vec = np.zeros(n + 1 + 3 * m + 2 * n)
    active = np.zeros(n + 1, dtype=np.bool_)
    return work, vec, active


@njit(cache=True, error_model="numpy")
def lqr_control(x, target, K, u_eq, lo, hi, out):
    """out = clip(u_eq - K (x - x_T), lo, hi)."""
    for i in range(out.size):
        v = u_eq[i]
        for k in range(x.size):
            v -= K[i, k] * (x[k] - target[k])
        out[i] = min(max(v, lo[i]), hi[i])


# indices into the packed parameter vector of qp_cdf_control
EPS, ALPHA, BETA, S_MIN, DAMPING, INV_W, ETA, HAS_NOMINAL, CODE, GAMMA_C = range(10)
# HAS_NOMINAL: 0 no nominal, 1 the LQR pulls u^0, 2 it pulls every block
# (QPCDF._nominal_code); GAMMA_C: the velocity-aware obstacle functions' gain, 0 for none
LOCAL, NONFINITE = 2, 3  # status codes: the local LQR, no QP; x not finite, nothing done


@njit(cache=True, error_model="numpy")
def qp_cdf_control(x, prm, obs, target, P, K, u_eq, C, lo, hi, work, vec, active, u):
    """The whole control step: LQR inside the eta-ball, else the QP (relaxed if infeasible).

    Args:
        prm: packed scalars (indices EPS ... GAMMA_C above); obs: (K, n + 2) rows
            [centre, r^2, r_s^2]; work, vec, active: from :func:`work_arrays`, overwritten
            (work[0] = U, the blocks' solution; work[1] = A and vec[:n+1] = b, the rows).

    Returns:
        (status, relaxation, violation): OPTIMAL, INFEASIBLE (then U is the relaxed QP's
        solution and relaxation its largest slack), LOCAL or NONFINITE; u holds the
        control, clipped to the box.
    """
    n, m = x.size, u.size
    dist = 0.0
    for i in range(n):
        dist += (x[i] - target[i]) ** 2
    if not np.isfinite(dist):
        return NONFINITE, 0.0, 0.0
    if np.sqrt(dist) <= prm[ETA]:
        lqr_control(x, target, K, u_eq, lo, hi, u)
        return LOCAL, 0.0, 0.0
    U, A, R = work[0], work[1], work[2]
    b = vec[: n + 1]
    solver_scratch = vec[n + 1 : n + 1 + 3 * m]
    rows_scratch = vec[n + 1 + 3 * m : 3 * n + 1 + 3 * m]
    R[:] = 0.0
    if prm[HAS_NOMINAL] > 0.0:  # the LQR law, unclipped: the cost pulls u^0 towards it,
        blocks = n + 1 if prm[HAS_NOMINAL] > 1.5 else 1  # and every u^j with 2
        for i in range(m):
            v = u_eq[i]
            for k in range(n):
                v -= K[i, k] * (x[k] - target[k])
            for j in range(blocks):
                R[j, i] = v
    beta = prm[BETA]
    nd = obs.shape[1] - 2  # the obstacles' coordinates (the position block, or all n)
    cdf_rows(x, prm[EPS], obs[:, :nd], obs[:, nd], obs[:, nd + 1], target, P, prm[ALPHA], beta,
             int(prm[CODE]), prm[DAMPING], prm[GAMMA_C], A, b, active, rows_scratch)  # fmt: skip
    beta_p = beta - prm[S_MIN]
    status, _, _ = solve_cdf_exact(A, b, active, C, R, lo, hi, beta_p, 0.0, U, solver_scratch)
    if status == OPTIMAL:
        relaxation, viol = 0.0, violation(A, b, active, C, U, lo, hi, beta_p)
    else:
        solve_cdf_exact(A, b, active, C, R, lo, hi, beta_p, prm[INV_W], U, solver_scratch)
        status, relaxation, viol = INFEASIBLE, max_slack(A, b, active, U), 0.0
    for i in range(m):
        u[i] = min(max(U[0, i], lo[i]), hi[i])
    return status, relaxation, viol


# the batched loop's record (cdfbench.model.batched): qp_cdf_control's arguments between x
# and its work arrays
QPCDFLaw = namedtuple("QPCDFLaw", "prm obs target P K u_eq C lo hi")


@njit(cache=True)
def _batched_work(law, n, m):
    return work_arrays(n, m)


@njit(cache=True, error_model="numpy")
def _batched_step(law, work, x, now, u):
    status, _, _ = qp_cdf_control(x, law.prm, law.obs, law.target, law.P, law.K, law.u_eq,
                                  law.C, law.lo, law.hi, work[0], work[1], work[2], u)  # fmt: skip
    return batched.RELAXED if status == INFEASIBLE else batched.SOLVED


batched.register_law(QPCDFLaw, work=_batched_work, step=_batched_step)
