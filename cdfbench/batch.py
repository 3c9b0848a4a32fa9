"""Batched QP-CDF rollouts: B trajectories at once, each a compiled loop, run in parallel.

Each trajectory is an independent compiled loop over its steps (density rows, exact QP,
Euler step, the outcome checks of :func:`cdfbench.simulate.rollout`); numba's ``prange``
spreads the B loops over the cores. Covers what the compiled step covers: the single
integrator (any n) and the Duffing oscillator with sphere obstacles, QP-CDF with the
relaxed fallback. The outcomes equal the one-at-a-time path with ``solver="cdf_exact"``
(``tests/test_batch.py``).
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from cdfbench.exact_qp import INFEASIBLE
from cdfbench.exceptions import CdfbenchError
from cdfbench.fast_rows import DUFFING, SINGLE_INTEGRATOR, sphere_arrays, system_code
from cdfbench.fast_step import lqr_control, qp_cdf_step
from cdfbench.simulate import DIVERGED

STATUS = ("reached", "collision", "stalled", "timeout", "diverged")


@njit(cache=True, error_model="numpy")
def _one(
    x0,
    n_steps,
    dt,
    goal_tol,
    stall_speed,
    stall_steps,
    target,
    eta,
    K,
    u_eq,
    has_nominal,
    eps,
    centres,
    r2,
    rs2,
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
    out_x,
):
    n, m = x0.size, lo.size
    U = np.empty((n + 1, m))
    A = np.empty((n + 1, m))
    b = np.empty(n + 1)
    active = np.empty(n + 1, dtype=np.bool_)
    R = np.empty((n + 1, m))
    u = np.empty(m)
    u_nom = np.empty(m)
    x = x0.copy()
    prev = x0.copy()
    stopped = 0
    infeasible = 0
    min_clear = np.inf
    status = 3
    k = 0
    for k in range(n_steps + 1):
        finite = True
        for i in range(n):
            if not (abs(x[i]) <= DIVERGED):
                finite = False
        if not finite:
            status = 4
            break
        inside = False
        for o in range(centres.shape[0]):
            s = 0.0
            for i in range(n):
                s += (x[i] - centres[o, i]) ** 2
            min_clear = min(min_clear, math.sqrt(s) - math.sqrt(r2[o]))
            if s - r2[o] <= 0.0:
                inside = True
        if inside:
            status = 1
            break
        dist = 0.0
        for i in range(n):
            dist += (x[i] - target[i]) ** 2
        dist = math.sqrt(dist)
        if dist <= goal_tol:
            status = 0
            break
        if k > 0:
            speed = 0.0
            for i in range(n):
                speed += (x[i] - prev[i]) ** 2
            if math.sqrt(speed) / dt < stall_speed:
                stopped += 1
            else:
                stopped = 0
            if stopped >= stall_steps:
                status = 2
                break
        if k == n_steps:
            break
        if dist <= eta:
            lqr_control(x, target, K, u_eq, lo, hi, u)
        else:
            if has_nominal:
                lqr_control(x, target, K, u_eq, lo - np.inf, hi + np.inf, u_nom)
            st, relax, viol = qp_cdf_step(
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
            )
            if st == INFEASIBLE:
                infeasible += 1
            for i in range(m):
                u[i] = min(max(U[0, i], lo[i]), hi[i])
        for i in range(n):
            prev[i] = x[i]
        if code == SINGLE_INTEGRATOR:
            for i in range(n):
                x[i] = x[i] + dt * u[i]
        else:  # DUFFING
            f0 = prev[1]
            f1 = prev[0] - prev[0] * prev[0] * prev[0] - damping * prev[1] + u[0]
            x[0] = prev[0] + dt * f0
            x[1] = prev[1] + dt * f1
    out_x[:] = x
    return status, k, infeasible, min_clear


@njit(cache=True, parallel=True, error_model="numpy")
def _batch(
    X0,
    n_steps,
    dt,
    goal_tol,
    stall_speed,
    stall_steps,
    target,
    eta,
    K,
    u_eq,
    has_nominal,
    eps,
    centres,
    r2,
    rs2,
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
    status,
    steps,
    infeasible,
    min_clear,
    final,
):
    for j in prange(X0.shape[0]):
        st, k, inf, mc = _one(
            X0[j],
            n_steps,
            dt,
            goal_tol,
            stall_speed,
            stall_steps,
            target,
            eta,
            K,
            u_eq,
            has_nominal,
            eps,
            centres,
            r2,
            rs2,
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
            final[j],
        )
        status[j], steps[j], infeasible[j], min_clear[j] = st, k, inf, mc


def supports(scenario) -> bool:
    """True if the batched path covers this scenario (system and obstacle shapes)."""
    system = scenario.system
    return (
        system_code(system) is not None
        and sphere_arrays(scenario.obstacles, system.n_x) is not None
    )


def rollout_batch(scenario, x0s, controller) -> dict:
    """Roll out every state of ``x0s`` (B, n) with a reset QP-CDF ``controller``.

    Returns:
        dict of arrays: status (str), n_steps, qp_infeasible_steps, min_clearance,
        final_state, time_to_goal (NaN unless reached), and wall_time_s for the batch.
    """
    if not supports(scenario):
        raise CdfbenchError(
            f"the batched path covers single integrators and the Duffing oscillator with "
            f"circle/sphere obstacles; {scenario.system.name} with "
            f"{[type(o).__name__ for o in scenario.obstacles]} is not covered"
        )
    if controller.fallback != "relaxed":
        raise CdfbenchError("the batched path applies the 'relaxed' fallback only")
    X0 = np.ascontiguousarray(np.asarray(x0s, dtype=float).reshape(-1, scenario.system.n_x))
    B = X0.shape[0]
    controller.reset(scenario)
    centres, r2, rs2, code, damping = controller._fast
    lqr = controller.lqr
    status = np.empty(B, dtype=np.int64)
    steps = np.empty(B, dtype=np.int64)
    infeasible = np.empty(B, dtype=np.int64)
    min_clear = np.empty(B)
    final = np.empty_like(X0)
    start = time.perf_counter()
    _batch(
        X0,
        scenario.n_steps,
        scenario.dt,
        scenario.goal_tolerance,
        scenario.stall_speed,
        int(round(scenario.stall_time / scenario.dt)),
        controller.target,
        controller.eta,
        np.ascontiguousarray(lqr.K),
        np.ascontiguousarray(lqr.u_eq),
        controller.nominal == "lqr",
        controller.eps,
        centres,
        r2,
        rs2,
        controller.density.P,
        controller.alpha,
        controller.beta,
        controller.s_min,
        code,
        damping,
        controller._C,
        controller.u_min,
        controller.u_max,
        1.0 / controller.relax_weight,
        status,
        steps,
        infeasible,
        min_clear,
        final,
    )
    wall = time.perf_counter() - start
    names = np.array(STATUS)[status]
    return {
        "status": names,
        "n_steps": steps,
        "qp_infeasible_steps": infeasible,
        "min_clearance": min_clear,
        "final_state": final,
        "time_to_goal": np.where(names == "reached", steps * scenario.dt, np.nan),
        "wall_time_s": wall,
    }


__all__ = ["DUFFING", "SINGLE_INTEGRATOR", "STATUS", "rollout_batch", "supports"]
