"""The car-native CBF-QP's compiled law: its rows (the second-order barrier on the car's own
inputs a and omega, the speed limits, the box) solved by ``cbf_exact``'s small-QP solver,
and the relaxed QP when they have no solution.

``control()`` of :class:`baselines.cbf_qp_native.CBFQPNative` with ``solver="cbf_exact"``
and the batched loop (:mod:`cdfbench.sim.batch`) call the same :func:`native_step`.
The law comes as one record (:data:`NativeLaw`), obstacles in it packed as rows
``[centre (2), r^2, r_s^2]``.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from cdfbench.model import batched
from cdfbench.solvers.cbf_exact import cold_start, row_violation, solve_relaxed_qp, solve_small_qp
from cdfbench.solvers.cdf_step import lqr_control

OPTIMAL, RELAXED, LOCAL, UNSOLVED = range(4)  # what native_step did (cbf_qp_law's codes)
UNCONTROLLED = 1e-9  # as CBFQPNative.build_qp: ||coefficient|| below this, the row cannot act
# the law as native_step reads it (and the batched loop, cdfbench.model.batched): gamma0,
# gamma1, the cost weights of a and omega, the bounds a_max and omega_max, the speed limit
# v_max, the speed's integration step, the hand-over radius, the relaxed QP's slack weight,
# the speed gain k_v of the nominal a_ref = k_v (v_ref - v), the obstacle rows and the
# target; for the batched loop its nominal, the planar LQR (K, u_eq) clipped to the
# scenario's box (lo, hi) and driven through the car's heading law, whose (v, omega) the
# filter then acts on, the speed a state of the trajectory
NativeLaw = namedtuple(
    "NativeLaw",
    "gamma0 gamma1 weight_a weight_omega a_max omega_max v_max dt eta relax_weight k_v obs "
    "target K u_eq lo hi",
)


@njit(cache=True, error_model="numpy")
def native_rows(x, v, reference, law, H, q, G, h):
    """Fill the QP of :meth:`CBFQPNative.build_qp` at the car state x and speed v (cost
    1/2 w^T diag(H) w + q^T w, rows G w <= h: one per obstacle, the two speed limits, the
    box). Returns (smallest barrier value, uncontrolled rows)."""
    wa, wo, obs = law.weight_a, law.weight_omega, law.obs
    H[0], H[1] = wa, wo
    q[0], q[1] = -wa * reference[0], -wo * reference[1]
    cos_t, sin_t = math.cos(x[2]), math.sin(x[2])
    g0, g1 = law.gamma0, law.gamma1
    barrier_min, uncontrolled = np.inf, 0
    n_obs = obs.shape[0]
    for o in range(n_obs):
        rx, ry = x[0] - obs[o, 0], x[1] - obs[o, 1]
        d = rx * rx + ry * ry - obs[o, 2]
        along = rx * cos_t + ry * sin_t
        across = -rx * sin_t + ry * cos_t
        d_dot = 2.0 * v * along
        c0, c1 = 2.0 * along, 2.0 * v * across
        uncontrolled += math.sqrt(c0 * c0 + c1 * c1) < UNCONTROLLED
        G[o, 0], G[o, 1] = -c0, -c1
        h[o] = 2.0 * v * v + (g0 + g1) * d_dot + g0 * g1 * d
        barrier_min = min(barrier_min, d)
    base = n_obs  # 0 <= v + a dt <= v_max, then the box on (a, omega)
    G[base, 0], G[base, 1], h[base] = -1.0, 0.0, v / law.dt
    G[base + 1, 0], G[base + 1, 1], h[base + 1] = 1.0, 0.0, (law.v_max - v) / law.dt
    for i, bound in ((0, law.a_max), (1, law.omega_max)):
        row = base + 2 + 2 * i
        G[row, 0], G[row, 1], h[row] = 0.0, 0.0, bound
        G[row + 1, 0], G[row + 1, 1], h[row + 1] = 0.0, 0.0, bound
        G[row, i], G[row + 1, i] = 1.0, -1.0
    return barrier_min, uncontrolled


@njit(cache=True, error_model="numpy")
def native_step(x, v, reference, law, work, u):
    """u = (a, omega): the nominal ``reference`` clipped to the box within eta of the target,
    else the exact optimum of the QP, or of the relaxed QP on the obstacle rows when it has
    none, clipped to the box.

    Returns (what happened: OPTIMAL, RELAXED, LOCAL or UNSOLVED (over MAX_SOFT obstacles,
    not solved here), the largest slack, the largest violation of the rows solved under,
    the smallest barrier value, the uncontrolled rows). law: a :data:`NativeLaw`; work:
    cbf_exact's arrays (H, q, G, h, w) and its warm start.
    """
    H, q, G, h, w, warm = work
    bounds = (law.a_max, law.omega_max)
    dx, dy = x[0] - law.target[0], x[1] - law.target[1]
    if math.sqrt(dx * dx + dy * dy) <= law.eta:  # the hand-over: the nominal itself
        for i in range(2):
            u[i] = min(max(reference[i], -bounds[i]), bounds[i])
        return LOCAL, 0.0, np.nan, np.inf, 0
    barrier_min, uncontrolled = native_rows(x, v, reference, law, H, q, G, h)
    n_obs = law.obs.shape[0]
    outcome, relaxation = OPTIMAL, 0.0
    if not solve_small_qp(H, q, G, h, w, warm):
        relaxation = solve_relaxed_qp(H, q, G, h, 0, n_obs, law.relax_weight, w)
        if relaxation < 0.0:
            return UNSOLVED, 0.0, np.nan, barrier_min, uncontrolled
        outcome = RELAXED
    for i in range(2):
        u[i] = min(max(w[i], -bounds[i]), bounds[i])
    violation = row_violation(G, h, w, 0, 0 if outcome == OPTIMAL else n_obs)
    return outcome, relaxation, violation, barrier_min, uncontrolled


@njit(cache=True)
def _batched_work(law, n, m):
    """The speed state, the nominal (a, omega), the filtered (a, omega), H, q, G, h, w of its
    2-variable QP and the warm start."""
    rows = law.obs.shape[0] + 6
    qp = (np.empty(2), np.empty(2), np.empty((rows, 2)), np.empty(rows), np.empty(2), cold_start())
    return np.zeros(1), np.empty(2), np.empty(2), qp


@njit(cache=True, error_model="numpy")
def _batched_step(law, work, x, now, u):
    lqr_control(x, law.target, law.K, law.u_eq, law.lo, law.hi, u)
    return batched.SOLVED


@njit(cache=True, error_model="numpy")
def _batched_vehicle(law, work, seen, command):
    """As CBFQPNative.control: (a, omega) filtered, v integrated."""
    speed, reference, filtered, qp = work
    reference[0] = law.k_v * (command[0] - speed[0])
    reference[1] = command[1]
    found = native_step(seen, speed[0], reference, law, qp, filtered)
    if found[0] == UNSOLVED:  # over MAX_SOFT obstacles: the one-at-a-time path's
        return batched.UNSOLVED
    speed[0] = min(max(speed[0] + filtered[0] * law.dt, 0.0), law.v_max)
    command[0], command[1] = speed[0], filtered[1]
    return batched.RELAXED if found[0] == RELAXED else batched.SOLVED


batched.register_law(NativeLaw, work=_batched_work, step=_batched_step,
                     vehicle=_batched_vehicle)  # fmt: skip
