"""The QP-CDF density rows at the n + 1 points in one compiled call (circles / n-spheres).

Covers the built-in single integrator (and so the Dubins plane) and the Duffing
oscillator with sphere obstacles acting on the whole state, and the double integrator with
spheres on its position block (the centres' width says which); other systems and shapes use
the general rows of :mod:`cdfbench.model.density`. ``tests/test_cdf_step.py`` checks the two
agree. (The grad rho baseline's gradient of rho is in :mod:`baselines.density_gradient_law`.)
"""

from __future__ import annotations

import math

from numba import njit

from cdfbench.solvers.packed_scene import DOUBLE_INTEGRATOR, SINGLE_INTEGRATOR


@njit(cache=True, inline="always")
def _inactive(j, A, b, active):
    active[j] = False
    b[j] = 0.0
    for i in range(A.shape[1]):
        A[j, i] = 0.0


@njit(cache=True, error_model="numpy")
def cdf_rows(x, law, A, b, active, scratch):
    """Fill A (n+1, m), b (n+1,), active (n+1,): rows a_j^T u^j >= b_j = beta - d(z_j), for
    QP-CDF's law record (:data:`cdfbench.solvers.cdf_step.QPCDFLaw`: eps, alpha, beta, the
    system's code and damping, gamma_c, the obstacle rows [centre, r^2, r_s^2], target, P).

    gamma_c > 0 (the double integrator only): the velocity-aware obstacle functions
    c = h + h'/gamma_c of :class:`cdfbench.model.velocity_aware.VelocityAwareSphere`;
    0: the position-only c = h.

    law.vel: the obstacles' velocities w_k. The row of the moving density is
    d/dt log rho + d + a^T u >= beta, with d/dt log rho = -sum_k grad log Psi_k . w_k (a
    translating bump); zero velocities give the static row (decision H23).

    An inactive row (rho(z_j) = 0, or V = 0) is written as 0 >= 0: the solver multiplies
    a_j by mu = 0 there, and a stale or uninitialised a_j (NaN) would poison u^j.
    scratch: at least 2 n floats (no allocation here: the batched loops call this per step).
    """
    n = x.size
    eps, target, P, alpha, beta = law.eps, law.target, law.P, law.alpha, law.beta
    code, damping, gamma_c, obs = law.code, law.damping, law.gamma_c, law.obs
    nd = obs.shape[1] - 2  # the obstacles' coordinates: the first nd of the state
    z = scratch[:n]
    grad = scratch[n : 2 * n]
    for j in range(n + 1):
        for i in range(n):
            z[i] = x[i]
        if j > 0:
            z[j - 1] += eps
        V = 0.0
        for i in range(n):
            Pe = 0.0
            for k in range(n):
                Pe += P[i, k] * (z[k] - target[k])
            grad[i] = Pe
            V += (z[i] - target[i]) * Pe
        if V <= 0.0:
            _inactive(j, A, b, active)
            continue
        for i in range(n):
            grad[i] *= -2.0 * alpha / V
        inside = False
        aware = gamma_c > 0.0  # the velocities z[nd:] enter c (the double integrator's)
        dt_log = 0.0  # d/dt log rho: the time term of moving obstacles
        for k in range(obs.shape[0]):
            s = 0.0
            approach = 0.0
            for i in range(nd):
                s += (z[i] - obs[k, i]) ** 2
                if aware:
                    approach += (z[i] - obs[k, i]) * z[nd + i]
            c = s - obs[k, nd]
            bb = s - obs[k, nd + 1]
            if aware:
                c += 2.0 * approach / gamma_c
                bb = c - (obs[k, nd + 1] - obs[k, nd])
            if c <= 0.0:
                inside = True
                break
            if bb < 0.0:
                width = c - bb
                phi = width / c + width / bb
                one_minus_psi = 1.0 / (1.0 + math.exp(-phi)) if phi > -700.0 else 0.0
                if one_minus_psi > 0.0:
                    dlog_dm = one_minus_psi * width * width * (1.0 / (c * c) + 1.0 / (bb * bb))
                    for i in range(nd):  # grad m = (c grad b - b grad c) / width^2 = 2 dz / width
                        dz = z[i] - obs[k, i]
                        if aware:  # grad c = (2 dz + 2 v / gamma_c, 2 dz / gamma_c)
                            grad[i] += dlog_dm * (2.0 * dz + 2.0 * z[nd + i] / gamma_c) / width
                            grad[nd + i] += dlog_dm * 2.0 * dz / gamma_c / width
                        else:
                            grad[i] += dlog_dm * 2.0 * dz / width
                            if law.vel[k, i] != 0.0:  # (a still one adds nothing, not 0 * inf)
                                dt_log -= dlog_dm * 2.0 * dz / width * law.vel[k, i]
        if inside:
            _inactive(j, A, b, active)
            continue
        active[j] = True
        if code == SINGLE_INTEGRATOR:
            for i in range(n):
                A[j, i] = grad[i]
            b[j] = beta - dt_log
        elif code == DOUBLE_INTEGRATOR:  # f = (v, 0), g = (0; I), div f = 0
            m = n // 2
            drift = 0.0
            for i in range(m):
                A[j, i] = grad[m + i]
                drift += grad[i] * z[m + i]
            b[j] = beta - drift - dt_log
        else:  # DUFFING: f = (x2, x1 - x1^3 - d x2), g = e2, div f = -d
            f0 = z[1]
            f1 = z[0] - z[0] * z[0] * z[0] - damping * z[1]
            A[j, 0] = grad[1]
            b[j] = beta - (-damping + f0 * grad[0] + f1 * grad[1]) - dt_log
