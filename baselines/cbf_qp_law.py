"""The CBF-QP family's compiled law: the CLF-CBF-QP rows (and the rotated variant's turn of
the CLF row), the HOCBF's rows, and the whole step on top of them (hand-over, rows, the exact
small QP of :mod:`cdfbench.solvers.cbf_exact`, the relaxed QP when it has no solution).

``control()`` of :class:`baselines.clf_cbf_qp.CLFCBFQP` (and of its two variants) and the
batched loop (:mod:`cdfbench.sim.batch`) call the same :func:`cbf_qp_step`, so the two paths
cannot drift apart, and one compiled call from Python costs what QP-CDF's does.
The law comes as one record (:data:`CBFQPLaw`), obstacles in it packed as rows
``[centre (n), r^2, r_s^2]``.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from cdfbench.model import batched
from cdfbench.solvers.cbf_exact import (
    UNCONTROLLED,
    cold_start,
    row_violation,
    solve_relaxed_qp,
    solve_small_qp,
)
from cdfbench.solvers.packed_scene import SINGLE_INTEGRATOR

CLF_CBF, HOCBF = 1, 6  # the law kinds: CLF-CBF-QP's rows (and the rotated variant's), HOCBF's
# what cbf_qp_step did: solved as posed; solved relaxed (the QP had no solution); the LQR
# inside the hand-over radius; relaxed QP over MAX_SOFT rows, not solved here; x not finite
OPTIMAL, RELAXED, LOCAL, UNSOLVED, NONFINITE = range(5)
# the law as cbf_qp_step reads it (and the batched loop, cdfbench.model.batched): its kind,
# the CLF rate c, the delta weight p, the (first) CBF gain, the HOCBF's gamma2 (0 for the
# others), the hand-over radius eta (0: none), the relaxed QP's slack weight, the rotated
# variant's theta_max (0: the plain CLF row); the obstacle rows, the target, V's P, the LQR
# (K, u_eq), the input box, the system's code (packed_scene), the model's damping, and the
# obstacles' velocities (n_obs, n) that the time term reads (zero: the frozen reading)
CBFQPLaw = namedtuple(
    "CBFQPLaw",
    "kind c_rate p_weight gamma gamma2 eta relax_weight theta obs target P K u_eq lo hi code "
    "damping vel",
)


@njit(cache=True, error_model="numpy")
def clf_cbf_rows(x, law, H, q, G, h):
    """Fill the CLF-CBF-QP (H diagonal, q, G, h) at x, as baselines.clf_cbf_qp builds it,
    with a moving barrier's dh/dt = -grad h . w_k in each row (w_k = law.vel[k]).

    Returns:
        (smallest barrier value h_k(x), number of CBF rows with ||L_g h_k|| < UNCONTROLLED).
    """
    target, P, K, u_eq, obs, lo, hi = law.target, law.P, law.K, law.u_eq, law.obs, law.lo, law.hi
    code, damping, c_rate, gamma = law.code, law.damping, law.c_rate, law.gamma
    p_weight = law.p_weight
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
    barrier_min, uncontrolled = np.inf, 0
    for o in range(obs.shape[0]):
        grad_h = 2.0 * (x - obs[o, :n])
        hk = 0.0
        for i in range(n):
            hk += (x[i] - obs[o, i]) ** 2
        hk -= obs[o, n]
        barrier_min = min(barrier_min, hk)
        lg_h2 = 0.0
        for i in range(m):
            G[1 + o, i] = -(grad_h[i] if code == SINGLE_INTEGRATOR else grad_h[1])
            lg_h2 += G[1 + o, i] ** 2
        uncontrolled += np.sqrt(lg_h2) < UNCONTROLLED
        h[1 + o] = grad_h @ f - grad_h @ law.vel[o] + gamma * hk
    base = 1 + obs.shape[0]
    for i in range(m):  # box rows, then delta >= 0
        G[base + 2 * i, i] = 1.0
        h[base + 2 * i] = hi[i]
        G[base + 2 * i + 1, i] = -1.0
        h[base + 2 * i + 1] = -lo[i]
    G[base + 2 * m, m] = -1.0
    h[base + 2 * m] = 0.0
    return barrier_min, uncontrolled


@njit(cache=True, error_model="numpy")
def hocbf_rows(x, law, H, q, G, h):
    """Fill the HOCBF QP (H diagonal, q, G, h) at x for the double integrator, as
    :meth:`HOCBF.build_qp` poses it, with the box and delta >= 0 as rows (cbf_exact's
    layout); obs rows [centre (m), r^2]; the velocity in h' and h'' is the robot's relative
    to obstacle k's (law.vel[k], zero: frozen). Returns (smallest h_k, uncontrolled rows)."""
    target, P, K, u_eq, obs, lo, hi = law.target, law.P, law.K, law.u_eq, law.obs, law.lo, law.hi
    c_rate, p_weight, g1, g2 = law.c_rate, law.p_weight, law.gamma, law.gamma2
    n, m = x.size, lo.size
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
    lf_V = 0.0  # grad V . f, f = (v, 0)
    for i in range(m):
        lf_V += grad_V[i] * x[m + i]
        G[0, i] = grad_V[m + i]  # grad V . g, g = (0; I)
    G[0, m] = -1.0
    h[0] = -lf_V - c_rate * V
    barrier_min, uncontrolled = np.inf, 0
    for o in range(obs.shape[0]):
        hk, h_dot, norm2, speed2 = -obs[o, m], 0.0, 0.0, 0.0
        for i in range(m):
            d = x[i] - obs[o, i]
            relative = x[m + i] - law.vel[o, i]
            speed2 += relative * relative
            hk += d * d
            h_dot += 2.0 * d * relative
            G[1 + o, i] = -2.0 * d
            norm2 += 4.0 * d * d
        uncontrolled += np.sqrt(norm2) < UNCONTROLLED
        barrier_min = min(barrier_min, hk)
        h[1 + o] = 2.0 * speed2 + (g1 + g2) * h_dot + g1 * g2 * hk
    base = 1 + obs.shape[0]
    for i in range(m):
        G[base + 2 * i, i] = 1.0
        h[base + 2 * i] = hi[i]
        G[base + 2 * i + 1, i] = -1.0
        h[base + 2 * i + 1] = -lo[i]
    G[base + 2 * m, m] = -1.0
    h[base + 2 * m] = 0.0
    return barrier_min, uncontrolled


@njit(cache=True, error_model="numpy")
def rotation_angle(x, obs, theta_max):
    """theta(x) for sphere rows [centre (2), r^2, r_s^2]."""
    share = 0.0
    for o in range(obs.shape[0]):
        h = (x[0] - obs[o, 0]) ** 2 + (x[1] - obs[o, 1]) ** 2 - obs[o, 2]
        ring = obs[o, 3] - obs[o, 2]
        share = max(share, min(max(1.0 - h / ring, 0.0), 1.0))
    return theta_max * share


@njit(cache=True, error_model="numpy")
def rotate_clf_row(x, obs, theta_max, G):
    """G[0, :2] (the CLF row's grad V^T g, for g = I) rotated by theta(x)."""
    theta = rotation_angle(x, obs, theta_max)
    if theta == 0.0:
        return
    c, s = math.cos(theta), math.sin(theta)
    a, b = G[0, 0], G[0, 1]
    G[0, 0], G[0, 1] = c * a - s * b, s * a + c * b


@njit(cache=True, error_model="numpy")
def cbf_qp_step(x, law, work, u):
    """u = the CBF-QP's control at x: the LQR clipped to the box within eta of the target,
    else the exact optimum of the QP (kind CLF_CBF: CLF-CBF-QP's rows, the CLF row turned
    when theta > 0; HOCBF: the HOCBF's), or of the relaxed QP on the CBF rows when it has
    none, clipped to the box. law: a :data:`CBFQPLaw`; work: cbf_exact's arrays (H, q, G,
    h, w) and its warm start.

    Returns (what happened: OPTIMAL ... NONFINITE, the largest slack (0 unless RELAXED),
    the largest violation of the rows the returned w was solved under, the smallest barrier
    value, the uncontrolled CBF rows).
    """
    H, q, G, h, w, warm = work
    target, K, u_eq, lo, hi, obs = law.target, law.K, law.u_eq, law.lo, law.hi, law.obs
    m = lo.size
    for i in range(x.size):
        if not math.isfinite(x[i]):
            return NONFINITE, 0.0, np.nan, np.nan, 0
    dist = 0.0
    for i in range(x.size):
        dist += (x[i] - target[i]) ** 2
    if law.eta > 0.0 and math.sqrt(dist) <= law.eta:
        for i in range(m):
            v = u_eq[i]
            for k in range(x.size):
                v -= K[i, k] * (x[k] - target[k])
            u[i] = min(max(v, lo[i]), hi[i])
        return LOCAL, 0.0, np.nan, np.nan, 0
    if law.kind == HOCBF:
        barrier_min, uncontrolled = hocbf_rows(x, law, H, q, G, h)
    else:
        barrier_min, uncontrolled = clf_cbf_rows(x, law, H, q, G, h)
        if law.theta > 0.0:
            rotate_clf_row(x, obs, law.theta, G)
    n_obs = obs.shape[0]
    outcome, relaxation = OPTIMAL, 0.0
    if not solve_small_qp(H, q, G, h, w, warm):
        relaxation = solve_relaxed_qp(H, q, G, h, 1, n_obs, law.relax_weight, w)
        if relaxation < 0.0:
            return UNSOLVED, 0.0, np.nan, barrier_min, uncontrolled
        outcome = RELAXED
    for i in range(m):
        u[i] = min(max(w[i], lo[i]), hi[i])
    # the relaxed rows hold by their slacks
    violation = row_violation(G, h, w, 1, 0 if outcome == OPTIMAL else n_obs)
    return outcome, relaxation, violation, barrier_min, uncontrolled


@njit(cache=True)
def _batched_work(law, n, m):
    """cbf_exact's arrays (H, q, G, h, w) and its warm start, per trajectory."""
    rows = 1 + law.obs.shape[0] + 2 * m + 1  # CLF, CBFs, the box, delta >= 0
    return (np.empty(m + 1), np.empty(m + 1), np.empty((rows, m + 1)), np.empty(rows),
            np.empty(m + 1), cold_start())  # fmt: skip


@njit(cache=True, error_model="numpy")
def _batched_step(law, work, x, now, u):
    outcome, _, _, _, _ = cbf_qp_step(x, law, work, u)
    if outcome == UNSOLVED:  # a relaxed QP over MAX_SOFT obstacles: the one-at-a-time path's
        return batched.UNSOLVED
    return batched.RELAXED if outcome == RELAXED else batched.SOLVED


batched.register_law(CBFQPLaw, work=_batched_work, step=_batched_step)
