"""The grad rho baseline's compiled law: the gradient of QP-CDF's density among circles and
the whole step on top of it (the LQR within the hand-over radius, u = k grad rho elsewhere,
rescaled to the bound with its direction kept).

``control()`` of :class:`baselines.density_gradient.DensityGradient` and the batched loop
(:mod:`cdfbench.sim.batch`) call the same :func:`grad_rho_step`, so the two paths cannot
drift apart. The law is one named record (:data:`GradRhoLaw`), its obstacles packed as rows
``[centre (n), r^2, r_s^2]``.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from cdfbench.model import batched

CLOSED_FORM, LOCAL, NONFINITE = range(3)  # what grad_rho_step did
MODES = ("closed_form", "local")  # the StepInfo mode of each

# the law as grad_rho_step and the batched loop (cdfbench.model.batched) read it: the gain
# k, the density's alpha, the hand-over radius, the bound, the obstacle rows, the target, the
# Lyapunov matrix P, the LQR (K, u_eq), and the obstacles' velocities the time term's
# feed-forward reads (zero: the frozen reading, the authors' u = k grad rho(x, t))
GradRhoLaw = namedtuple("GradRhoLaw", "k alpha radius bound obs target P K u_eq vel")


def grad_rho_law(k, alpha, radius, bound, obs, target, P, K, u_eq, vel=None) -> GradRhoLaw:
    """The record, every number a float and every array contiguous (one compiled type)."""

    def array(a):
        return np.ascontiguousarray(a, dtype=float)

    vel = np.zeros((obs.shape[0], target.size)) if vel is None else vel
    return GradRhoLaw(float(k), float(alpha), float(radius), float(bound), array(obs),
                      array(target), array(P), array(K), array(u_eq), array(vel))  # fmt: skip


@njit(cache=True, error_model="numpy")
def add_feed_forward(x, obs, vel, out):
    """out += sum_k (1 - Psi_k(x)) w_k: near obstacle k's boundary (Psi_k -> 0) the robot
    moves with it, so that relative to it the motion is the static (rescaled) gradient
    flow (decision H23); outside its sensing ring (Psi_k = 1) nothing is added. Returns
    whether anything was."""
    n = x.size
    added = False
    for k in range(obs.shape[0]):
        moving = False
        for i in range(n):
            moving = moving or vel[k, i] != 0.0
        if not moving:
            continue
        added = True
        s = 0.0
        for i in range(n):
            s += (x[i] - obs[k, i]) ** 2
        c, bb = s - obs[k, n], s - obs[k, n + 1]
        if bb >= 0.0:
            continue
        share = 1.0  # inside the obstacle: grad rho is 0 there, the run has collided
        if c > 0.0:
            phi = (c - bb) / c + (c - bb) / bb
            share = 1.0 / (1.0 + math.exp(-phi)) if phi > -700.0 else 0.0
        for i in range(n):
            out[i] += share * vel[k, i]
    return added


@njit(cache=True, error_model="numpy")
def grad_rho_sphere(x, centres, r2, rs2, target, P, alpha, out):
    """out = grad rho at x (as :meth:`cdfbench.model.density.Density.grad_rho`) for spheres on the
    whole state: rho grad log rho, 0 inside an obstacle.

    The loop repeats :func:`cdfbench.solvers.cdf_rows.cdf_rows`'s on purpose: a shared helper
    taking arrays, called per point, is the pattern that made the solver 5x slower
    (docs/decisions.md F9), and cdf_rows's arithmetic stays as the committed results were
    computed with."""
    n = x.size
    V = 0.0
    for i in range(n):
        Pe = 0.0
        for k in range(n):
            Pe += P[i, k] * (x[k] - target[k])
        out[i] = Pe
        V += (x[i] - target[i]) * Pe
    log_rho = -alpha * math.log(V)
    for i in range(n):
        out[i] = -alpha * (2.0 * out[i]) / V
    for k in range(centres.shape[0]):
        s = 0.0
        for i in range(n):
            s += (x[i] - centres[k, i]) ** 2
        c = s - r2[k]
        bb = s - rs2[k]
        if c <= 0.0:
            for i in range(n):
                out[i] = 0.0
            return
        if bb < 0.0:
            width = c - bb
            phi = width / c + width / bb
            log_rho -= max(phi, 0.0) + math.log1p(math.exp(-abs(phi)))  # log(1 + e^phi)
            one_minus_psi = 1.0 / (1.0 + math.exp(-phi)) if phi > -700.0 else 0.0
            if one_minus_psi > 0.0:
                dlog_dm = one_minus_psi * width * width * (1.0 / (c * c) + 1.0 / (bb * bb))
                for i in range(n):
                    out[i] += dlog_dm * 2.0 * (x[i] - centres[k, i]) / width
    rho = math.exp(log_rho)
    for i in range(n):
        out[i] = rho * out[i] if rho > 0.0 else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def grad_rho_step(x, law, out):
    """out = grad rho's control at x: u_eq - K (x - x_T) within the hand-over radius, else
    k grad rho(x); then rescaled so that max_i |u_i| <= the bound, its direction kept.
    Returns CLOSED_FORM, LOCAL, or NONFINITE (x not finite: nothing done)."""
    n, obs, target, K, u_eq = x.size, law.obs, law.target, law.K, law.u_eq
    for i in range(n):
        if not math.isfinite(x[i]):
            return NONFINITE
    dist = 0.0
    for i in range(n):
        dist += (x[i] - target[i]) ** 2
    mode = CLOSED_FORM
    if math.sqrt(dist) <= law.radius:
        mode = LOCAL
        for i in range(out.size):
            v = u_eq[i]
            for k in range(n):
                v -= K[i, k] * (x[k] - target[k])
            out[i] = v
    else:
        grad_rho_sphere(x, obs[:, :n], obs[:, n], obs[:, n + 1], target, law.P, law.alpha, out)
        for i in range(out.size):
            out[i] *= law.k
    rescale(out, law.bound)
    if mode == CLOSED_FORM and add_feed_forward(x, obs, law.vel, out):
        rescale(out, law.bound)  # the feed-forward on the rescaled flow, within the bound
    return mode


@njit(cache=True, inline="always")
def rescale(out, bound):
    """out scaled so that max_i |out_i| <= bound, its direction kept."""
    largest = 0.0
    for i in range(out.size):
        largest = max(largest, abs(out[i]))
    if largest > bound:
        for i in range(out.size):
            out[i] *= bound / largest


@njit(cache=True)
def _batched_work(law, n, m):
    return np.zeros(0)  # a closed form keeps nothing between steps


@njit(cache=True, error_model="numpy")
def _batched_step(law, work, x, now, u):
    grad_rho_step(x, law, u)
    return batched.SOLVED


batched.register_law(GradRhoLaw, work=_batched_work, step=_batched_step)
