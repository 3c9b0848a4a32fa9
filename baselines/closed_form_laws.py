"""The compiled closed-form laws: the nominal LQR, the artificial potential field, the
navigation function and the visibility planner, one kernel each and one dispatcher.

The controllers' ``control`` and the batched loop (:mod:`cdfbench.sim.batch`) call the same
kernels, so the two paths cannot drift apart. Each law is one named record
(:data:`ClosedFormLaw`) whose obstacles come packed as rows ``[centre (n), r^2, r_s^2]``
(sphere obstacles; r_s the sensing radius).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from cdfbench.model import batched
from cdfbench.model.shortest_paths import TOUCH  # the visibility graph's slack, shared

# law kinds (0-2 are QP-CDF, CLF-CBF-QP, grad rho; 6 is the HOCBF's in cdfbench.sim.batch)
NOMINAL, APF, NAVIGATION, PLANNER = 3, 4, 5, 7
CLOSED_FORM, LOCAL, NONFINITE = range(3)  # what closed_form_control did
MODES = ("closed_form", "local")  # the StepInfo mode of each
CLOSEST = 1e-9  # the repulsion's distance floor (the collision check stops a run sooner)


@njit(cache=True, error_model="numpy")
def sees(x, px, py, obs, margin):
    """Whether the segment from x to (px, py) keeps outside every circle grown by
    ``margin``, or, for a circle x is already closer to, no closer than x is (as the
    visibility graph's edges of :mod:`cdfbench.model.shortest_paths`)."""
    dx, dy = px - x[0], py - x[1]
    length2 = dx * dx + dy * dy
    for o in range(obs.shape[0]):
        rx, ry = obs[o, 0] - x[0], obs[o, 1] - x[1]
        t = (rx * dx + ry * dy) / length2 if length2 > 0.0 else 0.0
        t = min(max(t, 0.0), 1.0)
        gap = math.hypot(x[0] + t * dx - obs[o, 0], x[1] + t * dy - obs[o, 1])
        limit = min(math.sqrt(obs[o, 2]) + margin, math.hypot(rx, ry))
        if gap < limit * (1.0 - TOUCH):
            return False
    return True


@njit(cache=True, error_model="numpy")
def planner_direction(x, law, out):
    """out = the unit vector towards the visible node (a corner of the polygons around the
    grown circles, or the target) with the least segment-plus-distance-to-go: the shortest
    path as feedback. 0 where no node is visible (the run then stalls).

    The nodes are tried in order of that sum (the lower index first among equals), so the
    first visible one is the answer and few visibility checks run: half the time of trying
    them in index order and keeping the best (the same choice: tests/test_new_baselines.py)."""
    nodes, obs = law.nodes, law.obs
    count = nodes.shape[0]
    totals = np.empty(count)
    for j in range(count):
        to_go = law.to_go[j]
        dx, dy = nodes[j, 0] - x[0], nodes[j, 1] - x[1]
        dist = math.sqrt(dx * dx + dy * dy)  # within an ulp of hypot, at a quarter of its cost
        totals[j] = dist + to_go if math.isfinite(to_go) and dist >= CLOSEST else math.inf
    while True:
        best, chosen = math.inf, -1
        for j in range(count):
            if totals[j] < best:
                best, chosen = totals[j], j
        if chosen < 0:
            out[0], out[1] = 0.0, 0.0
            return
        px, py = nodes[chosen, 0], nodes[chosen, 1]
        if sees(x, px, py, obs, law.margin):
            dist = math.hypot(px - x[0], py - x[1])
            out[0], out[1] = (px - x[0]) / dist, (py - x[1]) / dist
            return
        totals[chosen] = math.inf


@njit(cache=True, error_model="numpy")
def apf_field(x, law, out):
    """out = -grad(U_att + U_rep) (Khatib 1986): U_att = k/2 d^2 (conic beyond the conic
    radius d*: k d* d - k d*^2 / 2), U_rep = k_rep/2 (1/rho - 1/rho0)^2 within rho0 of each
    obstacle's surface, rho = ||x - c|| - r."""
    n, obs, target = x.size, law.obs, law.target
    d = 0.0
    for i in range(n):
        d += (x[i] - target[i]) ** 2
    d = math.sqrt(d)
    scale = law.k_att
    if law.conic > 0.0 and d > law.conic:
        scale *= law.conic / d
    for i in range(n):
        out[i] = -scale * (x[i] - target[i])
    for o in range(obs.shape[0]):
        dist = 0.0
        for i in range(n):
            dist += (x[i] - obs[o, i]) ** 2
        dist = math.sqrt(dist)
        radius = math.sqrt(obs[o, n])
        rho0 = law.influence if law.influence > 0.0 else math.sqrt(obs[o, n + 1]) - radius
        rho = dist - radius
        if rho >= rho0 or dist == 0.0:
            continue
        rho = max(rho, CLOSEST)
        push = law.k_rep * (1.0 / rho - 1.0 / rho0) / (rho * rho)
        for i in range(n):
            out[i] += push * (x[i] - obs[o, i]) / dist


@njit(cache=True, error_model="numpy")
def navigation_gradient(x, law, out):
    """out = grad phi at x, phi = gamma / (gamma^kappa + beta)^(1/kappa) (Rimon and
    Koditschek 1992) in workspace units y = (x - q0) / R0: gamma = ||y - y_T||^2,
    beta = (1 - ||y||^2) prod_k (||y - c_k||^2 - r_k^2); NaN where beta <= 0 would make
    the base negative."""
    n, obs, target, q0 = x.size, law.obs, law.target, law.q0
    radius0, kappa = law.r0, law.kappa
    y = np.empty(n)
    yt = np.empty(n)
    for i in range(n):
        y[i] = (x[i] - q0[i]) / radius0
        yt[i] = (target[i] - q0[i]) / radius0
    gamma = 0.0
    for i in range(n):
        gamma += (y[i] - yt[i]) ** 2
    # beta and its gradient by the product rule, one factor at a time
    b0 = 1.0
    for i in range(n):
        b0 -= y[i] * y[i]
    beta = b0
    grad_beta = np.empty(n)
    for i in range(n):
        grad_beta[i] = -2.0 * y[i]
    for o in range(obs.shape[0]):
        bk = -obs[o, n] / (radius0 * radius0)
        for i in range(n):
            bk += (y[i] - (obs[o, i] - q0[i]) / radius0) ** 2
        for i in range(n):
            ci = (obs[o, i] - q0[i]) / radius0
            grad_beta[i] = grad_beta[i] * bk + beta * 2.0 * (y[i] - ci)
        beta *= bk
    s = gamma**kappa + beta
    if not (s > 0.0):
        for i in range(n):
            out[i] = np.nan
        return
    front = s ** (-1.0 / kappa - 1.0)
    for i in range(n):
        out[i] = front * (beta * 2.0 * (y[i] - yt[i]) - gamma / kappa * grad_beta[i]) / radius0


@njit(cache=True, error_model="numpy")
def navigation_value(x, law):
    """phi at x (for tests and the spurious-minimum search)."""
    n, obs, target, q0 = x.size, law.obs, law.target, law.q0
    radius0, kappa = law.r0, law.kappa
    gamma, beta = 0.0, 1.0
    for i in range(n):
        y = (x[i] - q0[i]) / radius0
        gamma += (y - (target[i] - q0[i]) / radius0) ** 2
        beta -= y * y
    for o in range(obs.shape[0]):
        bk = -obs[o, n] / (radius0 * radius0)
        for i in range(n):
            bk += ((x[i] - obs[o, i]) / radius0) ** 2
        beta *= bk
    return gamma / (gamma**kappa + beta) ** (1.0 / kappa)


# a closed-form law as closed_form_control reads it (and the batched loop,
# cdfbench.model.batched): its kind, hand-over radius and bound; the potential field's
# attractive gain, conic radius (<= 0: quadratic), repulsive gain and influence distance
# (<= 0: each obstacle's sensing-ring width); the navigation function's kappa, gain,
# workspace radius and centre; the planner's margin, nodes (k, 2) and each node's distance
# to go; the obstacle rows [centre, r^2, r_s^2], the target, the LQR (K, u_eq), the input box.
# One record type for every kind, so numba compiles one loop for all of them.
ClosedFormLaw = namedtuple(
    "ClosedFormLaw",
    "kind radius bound k_att conic k_rep influence kappa gain r0 q0 margin nodes to_go "
    "obs target K u_eq lo hi",
)
PARAMETERS = ("k_att", "conic", "k_rep", "influence", "kappa", "gain", "r0", "margin")


def closed_form_law(kind: int, obs, target, *, K=None, u_eq=None, lo=None, hi=None,
                    radius: float = 0.0, bound: float = 0.0, q0=None, nodes=None,
                    to_go=None, **parameters) -> ClosedFormLaw:  # fmt: skip
    """The record of a law of ``kind``: the parameters it does not read are 0 (or empty)."""
    unknown = set(parameters) - set(PARAMETERS)
    if unknown:
        raise TypeError(f"closed-form laws have no parameter {sorted(unknown)}")
    target = np.ascontiguousarray(target, dtype=float)
    n = target.size

    def array(value, shape):
        return np.zeros(shape) if value is None else np.ascontiguousarray(value, dtype=float)

    return ClosedFormLaw(
        int(kind), float(radius), float(bound),
        *(float(parameters.get(name, 0.0)) for name in PARAMETERS[:7]),
        array(q0, n), float(parameters.get("margin", 0.0)),
        array(nodes, (0, 2)).reshape(-1, 2), array(to_go, 0),
        np.ascontiguousarray(obs, dtype=float), target,
        array(K, (0, n)), array(u_eq, 0), array(lo, 0), array(hi, 0),
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def closed_form_control(x, law, out):
    """The control of a closed-form law at x: the LQR within the hand-over radius, the
    law elsewhere; then rescaled so that max_i |u_i| <= the bound, direction kept (as
    grad rho), except the nominal, which is the LQR clipped to the box [lo, hi].

    Returns CLOSED_FORM, LOCAL (the LQR within the radius; never for the nominal), or
    NONFINITE (x not finite: nothing done). law: a :data:`ClosedFormLaw`."""
    target, K, u_eq, lo, hi = law.target, law.K, law.u_eq, law.lo, law.hi
    kind = law.kind
    n = x.size
    for i in range(n):
        if not math.isfinite(x[i]):
            return NONFINITE
    d = 0.0
    for i in range(n):
        d += (x[i] - target[i]) ** 2
    if kind == NOMINAL:
        for i in range(out.size):
            v = u_eq[i]
            for k in range(n):
                v -= K[i, k] * (x[k] - target[k])
            out[i] = min(max(v, lo[i]), hi[i])
        return CLOSED_FORM
    mode = CLOSED_FORM
    if math.sqrt(d) <= law.radius:
        mode = LOCAL
        for i in range(out.size):
            v = u_eq[i]
            for k in range(n):
                v -= K[i, k] * (x[k] - target[k])
            out[i] = v
    elif kind == APF:
        apf_field(x, law, out)
    elif kind == PLANNER:  # at the bound along the shortest path
        planner_direction(x, law, out)
        largest = max(abs(out[0]), abs(out[1]))
        if largest > 0.0:
            out[0], out[1] = out[0] * law.bound / largest, out[1] * law.bound / largest
    else:
        navigation_gradient(x, law, out)
        for i in range(n):
            out[i] *= -law.gain
    largest = 0.0
    for i in range(out.size):
        if not math.isfinite(out[i]):  # outside the navigation function's workspace
            for j in range(out.size):
                out[j] = 0.0
            return mode
        largest = max(largest, abs(out[i]))
    if largest > law.bound:
        for i in range(out.size):
            out[i] *= law.bound / largest
    return mode


@njit(cache=True)
def _batched_work(law, n, m):
    return np.zeros(0)  # a closed form keeps nothing between steps


@njit(cache=True, error_model="numpy")
def _batched_step(law, work, x, now, u):
    closed_form_control(x, law, u)
    return batched.SOLVED


batched.register_law(ClosedFormLaw, work=_batched_work, step=_batched_step)
