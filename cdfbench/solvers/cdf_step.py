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
from cdfbench.solvers.cdf_exact import (
    CDFQP,
    INFEASIBLE,
    OPTIMAL,
    max_slack,
    solve_cdf_exact,
    violation,
)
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


# QP-CDF's law as its compiled step reads it (and the batched loop, cdfbench.model.batched):
# the paper's eps, alpha, beta and s_min, the model's damping (the Duffing oscillator's), the
# relaxed QP's 1 / weight, the hand-over radius eta, the nominal (0 none, 1 the LQR pulls
# u^0, 2 it pulls every block: QPCDF._nominal_code), the system's code (packed_scene), the
# velocity-aware obstacle functions' gain (0: position-only), the obstacle rows [centre,
# r^2, r_s^2], the target, V's P, the LQR (K, u_eq), the coupling C, the input box, and the
# obstacles' velocities (n_obs, width of a centre) the time term reads (zero: frozen)
QPCDFLaw = namedtuple(
    "QPCDFLaw",
    "eps alpha beta s_min damping inv_w eta nominal code gamma_c obs target P K u_eq C lo hi vel",
)
LOCAL, NONFINITE = 2, 3  # status codes: the local LQR, no QP; x not finite, nothing done


@njit(cache=True, error_model="numpy")
def qp_cdf_control(x, law, work, u):
    """The whole control step: LQR inside the eta-ball, else the QP (relaxed if infeasible).

    Args:
        law: the :data:`QPCDFLaw`; work: ``(blocks, vec, active)`` from
            :func:`work_arrays`, overwritten (blocks[0] = U, the blocks' solution;
            blocks[1] = A and vec[:n+1] = b, the rows).

    Returns:
        (status, relaxation, violation): OPTIMAL, INFEASIBLE (then U is the relaxed QP's
        solution and relaxation its largest slack), LOCAL or NONFINITE; u holds the
        control, clipped to the box.
    """
    n, m = x.size, u.size
    target, K, u_eq = law.target, law.K, law.u_eq  # once: each read of a field counts a reference
    dist = 0.0
    for i in range(n):
        dist += (x[i] - target[i]) ** 2
    if not np.isfinite(dist):
        return NONFINITE, 0.0, 0.0
    if np.sqrt(dist) <= law.eta:
        lqr_control(x, target, K, u_eq, law.lo, law.hi, u)
        return LOCAL, 0.0, 0.0
    blocks, vec, active = work
    U, A, R = blocks[0], blocks[1], blocks[2]
    b = vec[: n + 1]
    solver_scratch = vec[n + 1 : n + 1 + 3 * m]
    rows_scratch = vec[n + 1 + 3 * m : 3 * n + 1 + 3 * m]
    R[:] = 0.0
    if law.nominal > 0.0:  # the LQR law, unclipped: the cost pulls u^0 towards it,
        pulled = n + 1 if law.nominal > 1.5 else 1  # and every u^j with 2
        for i in range(m):
            v = u_eq[i]
            for k in range(n):
                v -= K[i, k] * (x[k] - target[k])
            for j in range(pulled):
                R[j, i] = v
    cdf_rows(x, law, A, b, active, rows_scratch)
    beta_p = law.beta - law.s_min
    lo, hi = law.lo, law.hi
    qp = CDFQP(A, b, active, law.C, R, lo, hi)
    status, _, _ = solve_cdf_exact(qp, beta_p, 0.0, U, solver_scratch)
    if status == OPTIMAL:
        relaxation, viol = 0.0, violation(A, b, active, law.C, U, lo, hi, beta_p)
    else:
        solve_cdf_exact(qp, beta_p, law.inv_w, U, solver_scratch)
        status, relaxation, viol = INFEASIBLE, max_slack(A, b, active, U), 0.0
    for i in range(m):
        u[i] = min(max(U[0, i], lo[i]), hi[i])
    return status, relaxation, viol


@njit(cache=True)
def _batched_work(law, n, m):
    return work_arrays(n, m)


@njit(cache=True, error_model="numpy")
def _batched_step(law, work, x, now, u):
    status, _, _ = qp_cdf_control(x, law, work, u)
    return batched.RELAXED if status == INFEASIBLE else batched.SOLVED


batched.register_law(QPCDFLaw, work=_batched_work, step=_batched_step)
