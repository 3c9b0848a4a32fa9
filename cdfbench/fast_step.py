"""One whole QP-CDF step in one compiled call: rows, QP, exact solve, relaxed fallback.

Python pays one call per control step; :mod:`cdfbench.batch` calls the same function
from compiled rollout loops.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cdfbench.exact_qp import INFEASIBLE, OPTIMAL, max_slack, solve_cdf_exact, violation
from cdfbench.fast_rows import cdf_rows


@njit(cache=True, error_model="numpy")
def qp_cdf_step(
    x,
    u_nom,
    has_nominal,
    eps,
    centres,
    r2,
    rs2,
    target,
    P,
    alpha,
    beta,
    s_min,
    code,
    damping,
    C,
    lo,
    hi,
    inv_w,
    U,
    A,
    b,
    active,
    R,
):
    """Solve the QP-CDF QP at x into U (U[0] is the control); relaxed if infeasible.

    Args: the work arrays U, A (n+1, m), b, active (n+1,), R (n+1, m) are overwritten.

    Returns:
        (status, relaxation, violation): OPTIMAL or INFEASIBLE (then U is the relaxed
        QP's solution and relaxation its largest slack).
    """
    cdf_rows(x, eps, centres, r2, rs2, target, P, alpha, beta, code, damping, A, b, active)
    R[:] = 0.0
    if has_nominal:
        R[0, :] = u_nom
    beta_p = beta - s_min
    status, _, _ = solve_cdf_exact(A, b, active, C, R, lo, hi, beta_p, 0.0, U)
    if status == OPTIMAL:
        return OPTIMAL, 0.0, violation(A, b, active, C, U, lo, hi, beta_p)
    solve_cdf_exact(A, b, active, C, R, lo, hi, beta_p, inv_w, U)
    relaxation = max_slack(A, b, active, U)
    return INFEASIBLE, relaxation, 0.0


@njit(cache=True, error_model="numpy")
def lqr_control(x, target, K, u_eq, lo, hi, out):
    for i in range(out.size):
        v = u_eq[i]
        for k in range(x.size):
            v -= K[i, k] * (x[k] - target[k])
        out[i] = min(max(v, lo[i]), hi[i])


# indices into the packed parameter vector of qp_cdf_control
EPS, ALPHA, BETA, S_MIN, DAMPING, INV_W, ETA, HAS_NOMINAL, CODE = range(9)
LOCAL = 2  # status code: the local LQR, no QP


@njit(cache=True, error_model="numpy")
def qp_cdf_control(x, prm, obs, target, P, K, u_eq, C, lo, hi, work, b, active, u):
    """The whole control step: LQR inside the eta-ball, else the QP (relaxed if infeasible).

    Args:
        prm: packed scalars (indices EPS ... CODE above); obs: (K, n + 2) rows
            [centre, r^2, r_s^2]; work: (3, n+1, m) scratch for U, A, R.

    Returns:
        (status, relaxation, violation): OPTIMAL, INFEASIBLE or LOCAL; u holds the control,
        clipped to the box.
    """
    n = x.size
    dist = 0.0
    for i in range(n):
        dist += (x[i] - target[i]) ** 2
    if np.sqrt(dist) <= prm[ETA]:
        lqr_control(x, target, K, u_eq, lo, hi, u)
        return LOCAL, 0.0, 0.0
    has_nominal = prm[HAS_NOMINAL] > 0.0
    if has_nominal:
        lqr_control(x, target, K, u_eq, lo - np.inf, hi + np.inf, u)
    centres = obs[:, :n]
    status, relaxation, viol = qp_cdf_step(
        x,
        u.copy(),
        has_nominal,
        prm[EPS],
        centres,
        obs[:, n],
        obs[:, n + 1],
        target,
        P,
        prm[ALPHA],
        prm[BETA],
        prm[S_MIN],
        int(prm[CODE]),
        prm[DAMPING],
        C,
        lo,
        hi,
        prm[INV_W],
        work[0],
        work[1],
        b,
        active,
        work[2],
    )
    for i in range(u.size):
        u[i] = min(max(work[0, 0, i], lo[i]), hi[i])
    return status, relaxation, viol
