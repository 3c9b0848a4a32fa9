"""Batched rollouts of every study controller (QP-CDF, the CBF-QPs, MPC-CBF, grad rho, the
closed-form laws and the car-native CBF-QP): B trajectories at once, each a compiled loop,
run in parallel.

Each trajectory is an independent compiled loop over its steps (the controller's compiled
law, the one its ``compiled_law()`` names where it has one, as its ``control()`` runs it; the
Euler step; the outcome checks of :func:`cdfbench.sim.rollout.rollout`); numba's ``prange``
spreads the B loops over the cores. Covers the single integrator (any n), the Duffing
oscillator, the double integrator (spheres on its position), the Dubins car and the kinematic
bicycle (through their heading laws) with sphere obstacles, the QP
controllers with the relaxed fallback. The outcomes equal the one-at-a-time path
(``cdf_exact``, ``cbf_exact``; ``tests/test_batch.py``).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock, each process compiles
    fcntl = None

from baselines import cbf_qp_law, density_gradient_law
from baselines import cbf_qp_native_law as native_law
from baselines.cbf_qp_law import cbf_qp_step
from baselines.cbf_qp_native import EXACT as NATIVE_EXACT
from baselines.cbf_qp_native import CBFQPNative
from baselines.cbf_qp_native_law import NATIVE, native_step
from baselines.clf_cbf_qp import CLFCBFQP
from baselines.closed_form import ClosedFormController
from baselines.closed_form_laws import APF, NAVIGATION, NOMINAL, PLANNER, closed_form_control
from baselines.density_gradient import DensityGradient
from baselines.density_gradient_law import GRAD_RHO, grad_rho_step
from baselines.mpc_cbf import EXACT as MPC_EXACT
from baselines.mpc_cbf import MPCCBF
from baselines.mpc_cbf_law import INFEASIBLE as MPC_INFEASIBLE
from baselines.mpc_cbf_law import SOLVED as MPC_SOLVED
from baselines.mpc_cbf_law import make_model, make_work, mpc_cbf_solve
from baselines.nominal import Nominal
from cdfbench.controllers.qp_cdf import QPCDF
from cdfbench.exceptions import CdfbenchError
from cdfbench.model.systems import KinematicBicycle
from cdfbench.sim.rollout import DIVERGED
from cdfbench.solvers.cbf_exact import cold_start
from cdfbench.solvers.cdf_exact import INFEASIBLE
from cdfbench.solvers.cdf_step import (
    CODE,
    DAMPING,
    GAMMA_C,
    lqr_control,
    qp_cdf_control,
    work_arrays,
)
from cdfbench.solvers.packed_scene import (
    DOUBLE_INTEGRATOR,
    DUFFING,
    SINGLE_INTEGRATOR,
    obstacle_width,
    sphere_arrays,
    system_code,
)

STATUS = ("reached", "collision", "stalled", "timeout", "diverged", "infeasible")
# the laws the batched path runs, by the kind their packed vector ``law`` starts with (KIND):
# QP-CDF (its vector a placeholder: its parameters are in prm), the CBF-QPs of
# baselines.cbf_qp_law, grad rho (baselines.density_gradient_law), the closed-form laws of
# baselines.closed_form_laws and MPC-CBF
KIND = 0
QP_CDF, CLF_CBF_QP, HOCBF_KIND = 0, cbf_qp_law.CLF_CBF, cbf_qp_law.HOCBF
CLOSED_FORM = (NOMINAL, APF, NAVIGATION, PLANNER)
MPC_KIND = 8  # MPC-CBF (mpc_exact): its law vector holds the hand-over radius and period
MPC_ETA, MPC_PERIOD = 1, 2

# indices into the packed simulation settings of _one (from CAR on: the car's heading law)
N_STEPS, DT, GOAL_TOL, STALL_SPEED, STALL_STEPS = range(5)
CAR, HEAD_K, OMEGA_MAX, V_MAX, MIN_SPEED, ALIGNED, GUARD, TAIL = range(5, 13)
# the perturbation's (cdfbench.model.perturbation): steps per control update and of delay,
# the plant's input gain and damping, the control step (dt times the period)
PERIOD, DELAY, GAIN, PLANT_DAMPING, CONTROL_STEP = range(13, 18)
# the bicycle's (cdfbench.controllers.bicycle.BicycleLaw, on top of the heading law's)
BIKE, WHEELBASE, MAX_STEER, STEER_GAIN, MAX_STEER_RATE, CREEP = range(18, 24)
TAIL_TIME = 5.0  # s: the window of the tail statistics (sim.metrics.tail_stats)


@njit(cache=True, error_model="numpy")
def _wrap(a):
    """As cdfbench.controllers.heading.wrap_angle: into (-pi, pi]."""
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.pi if w == -np.pi else w


@njit(cache=True, error_model="numpy")
def _guard(seen, v, obs, nd, gain):
    """As HeadingLaw._guard: the largest speed <= v with c' >= -gain c for each sphere."""
    for o in range(obs.shape[0]):
        c_o = (seen[0] - obs[o, 0]) ** 2 + (seen[1] - obs[o, 1]) ** 2 - obs[o, nd]
        rate = 2.0 * ((seen[0] - obs[o, 0]) * math.cos(seen[2])
                      + (seen[1] - obs[o, 1]) * math.sin(seen[2]))  # fmt: skip
        if rate < 0.0:
            v = min(v, gain * max(c_o, 0.0) / -rate)
    return v


@njit(cache=True, error_model="numpy")
def _one(x0, sim, prm, law, obs, target, P, K, u_eq, C, lo, hi, mpc, noise, disturbance, out_x,
         out_tail):  # fmt: skip
    """One trajectory to its outcome; the control is :func:`qp_cdf_control`'s, or by
    law[KIND] the CBF-QPs' (:func:`baselines.cbf_qp_law.cbf_qp_step`, its infeasible QPs
    relaxed exactly; status 5: a relaxed QP over MAX_SOFT obstacles, which the one-at-a-time
    path must handle), grad rho's, a closed form's, MPC-CBF's (the model record ``mpc``;
    status 5 when a solve stops short) or the car-native CBF-QP's (its speed a state of the
    loop; status 5 as the CBF-QPs'). The perturbations as in :func:`cdfbench.sim.rollout.
    rollout`: ``noise`` and ``disturbance`` have a row per step, or none (off)."""
    car = sim[CAR] > 0.0  # a heading law drives the plant: the car's, or the bicycle's
    bike = sim[BIKE] > 0.0
    n = 2 if car else x0.size  # the coordinates of the controller and the goal
    nd = obs.shape[1] - 2  # the position's: the obstacles', the path's (n but for the DI)
    m = lo.size
    work, vec, active = work_arrays(n, m)
    kind = int(law[KIND])
    n_cbf = 1 + obs.shape[0] + 2 * m + 1
    cbf_H, cbf_q, cbf_w = np.empty(m + 1), np.empty(m + 1), np.empty(m + 1)
    warm = cold_start()  # the last CLF-CBF optimum's active set, as in cbf_exact
    cbf_G, cbf_h = np.empty((n_cbf, m + 1)), np.empty(n_cbf)
    u = np.empty(m)
    plane = np.empty(n)
    seen, rates = np.empty(x0.size), np.empty(x0.size)
    native_v = 0.0  # the car-native CBF-QP's speed state, and its QP's arrays
    native_ref, native_u = np.empty(2), np.empty(2)
    n_native = obs.shape[0] + 6  # H, q, G, h, w of its 2-variable QP
    native_qp = (np.empty(2), np.empty(2), np.empty((n_native, 2)), np.empty(n_native),
                 np.empty(2))  # fmt: skip
    mpc_work = make_work(mpc)  # MPC-CBF's plan and scratch (tiny for the other laws)
    next_solve, held, has_held = -np.inf, np.zeros(m), False  # its input, held a period
    period, delay, gain = int(sim[PERIOD]), int(sim[DELAY]), sim[GAIN]
    n_applied = 2 if car else m  # the plant's inputs: (v, omega) for the car
    history = np.zeros((delay + 1, n_applied))  # the last controls, for the delay
    applied, command = np.zeros(n_applied), np.zeros(n_applied)
    has_noise, has_disturbance = noise.shape[0] > 0, disturbance.shape[0] > 0
    x = x0.copy()
    prev = x0.copy()
    reference, has_reference = 0.0, False
    n_steps, dt = int(sim[N_STEPS]), sim[DT]
    code, damping = int(prm[CODE]), prm[DAMPING]
    stopped = infeasible = 0
    min_clear = np.inf
    length = effort = 0.0  # path length of the plane coordinates; sum of |applied u|^2 dt
    tail = int(sim[TAIL])  # the last `tail` steps: their path, net move and infeasible QPs
    ring = np.empty((tail + 1, nd))
    segments, flags = np.zeros(tail), np.zeros(tail)
    status = 3
    k = 0
    for k in range(n_steps + 1):
        finite = True
        for i in range(x.size):
            if not (abs(x[i]) <= DIVERGED):
                finite = False
        if not finite:
            status = 4
            break
        if k > 0:
            step_length = 0.0
            for i in range(nd):
                step_length += (x[i] - prev[i]) ** 2
            length += math.sqrt(step_length)
            segments[k % tail] = math.sqrt(step_length)
        for i in range(nd):
            ring[k % (tail + 1), i] = x[i]
        inside = False  # the segment prev -> x (x itself at k = 0) meets a (grown) sphere
        for o in range(obs.shape[0]):
            dd = along = 0.0
            for i in range(nd):
                dd += (x[i] - prev[i]) ** 2
                along += (obs[o, i] - prev[i]) * (x[i] - prev[i])
            t = min(max(along / dd, 0.0), 1.0) if dd > 0.0 else 0.0
            s = 0.0
            for i in range(nd):
                s += (prev[i] + t * (x[i] - prev[i]) - obs[o, i]) ** 2
            min_clear = min(min_clear, math.sqrt(s) - math.sqrt(obs[o, nd]))
            if s - obs[o, nd] <= 0.0:
                inside = True
        if inside:
            status = 1
            break
        dist = 0.0
        for i in range(n):
            dist += (x[i] - target[i]) ** 2
        if math.sqrt(dist) <= sim[GOAL_TOL]:
            status = 0
            break
        if k > 0:
            speed = 0.0
            for i in range(nd):
                speed += (x[i] - prev[i]) ** 2
            stopped = stopped + 1 if math.sqrt(speed) / dt < sim[STALL_SPEED] else 0
            if stopped >= sim[STALL_STEPS]:
                status = 2
                break
        if k == n_steps:
            break
        flags[k % tail] = 0.0
        if k % period == 0:  # a control update (else the plant holds its input)
            for i in range(x.size):
                seen[i] = x[i] + noise[k, i] if has_noise else x[i]
            dist = 0.0
            for i in range(n):
                plane[i] = seen[i]
                dist += (seen[i] - target[i]) ** 2
            if kind == QP_CDF:
                step = qp_cdf_control(plane, prm, obs, target, P, K, u_eq, C, lo, hi, work, vec,
                                      active, u)  # fmt: skip
                if step[0] == INFEASIBLE:
                    infeasible += 1
                    flags[k % tail] = 1.0
            elif kind == CLF_CBF_QP or kind == HOCBF_KIND:  # as CLFCBFQP.control, cbf_exact
                outcome, _, _, _, _ = cbf_qp_step(plane, law, obs, target, P, K, u_eq, lo, hi,
                                                  code, damping, cbf_H, cbf_q, cbf_G, cbf_h,
                                                  cbf_w, warm, u)  # fmt: skip
                if outcome == cbf_qp_law.UNSOLVED:  # over MAX_SOFT obstacles
                    status = 5
                    break
                if outcome == cbf_qp_law.RELAXED:
                    infeasible += 1
                    flags[k % tail] = 1.0
            elif kind == MPC_KIND:  # as baselines.mpc_cbf.MPCCBF.control with mpc_exact
                now = k * dt
                if law[MPC_ETA] > 0.0 and math.sqrt(dist) <= law[MPC_ETA]:
                    lqr_control(plane, target, K, u_eq, lo, hi, u)
                elif has_held and now < next_solve - 1e-9:
                    for i in range(m):
                        u[i] = held[i]
                else:
                    outcome, _, _ = mpc_cbf_solve(plane, mpc, mpc_work, u)
                    if outcome != MPC_SOLVED and outcome != MPC_INFEASIBLE:
                        status = 5  # the solver stopped short: the one-at-a-time path
                        break
                    if outcome == MPC_INFEASIBLE:
                        infeasible += 1
                        flags[k % tail] = 1.0
                    for i in range(m):
                        u[i] = min(max(u[i], lo[i]), hi[i])
                        held[i] = u[i]
                    has_held, next_solve = True, now + law[MPC_PERIOD]
            elif kind == NATIVE:  # its nominal: the planar LQR through its own heading law
                lqr_control(plane, target, K, u_eq, lo, hi, u)
            elif kind >= NOMINAL:  # as baselines.closed_form.ClosedFormController.control
                closed_form_control(plane, law, obs, target, K, u_eq, lo, hi, u)
            elif kind == GRAD_RHO:  # as baselines.density_gradient.DensityGradient.control
                grad_rho_step(plane, law, obs, target, P, K, u_eq, u)
            if car:  # the heading law (on the seen state) gives the car's (v, omega)
                speed = math.hypot(u[0], u[1])
                if speed > sim[MIN_SPEED]:
                    new_reference = math.atan2(u[1], u[0])
                else:
                    new_reference = reference if has_reference else seen[2]
                rate = (
                    _wrap(new_reference - reference) / sim[CONTROL_STEP] if has_reference else 0.0
                )
                reference, has_reference = new_reference, True
                omega = rate - sim[HEAD_K] * _wrap(seen[2] - reference)
                omega = min(max(omega, -sim[OMEGA_MAX]), sim[OMEGA_MAX])
                if sim[ALIGNED] > 0.0:  # speed="aligned": u projected on the heading
                    speed = max(0.0, u[0] * math.cos(seen[2]) + u[1] * math.sin(seen[2]))
                v = min(speed, sim[V_MAX])
                if sim[GUARD] > 0.0:
                    v = _guard(seen, v, obs, nd, sim[GUARD])
                command[0], command[1] = v, omega
                if bike:  # as BicycleLaw.control: creep while turning, steer towards omega
                    wanted = math.hypot(u[0], u[1])
                    if v < sim[CREEP] and wanted > sim[MIN_SPEED]:
                        v = min(sim[CREEP], wanted, sim[V_MAX])
                        if sim[GUARD] > 0.0:
                            v = _guard(seen, v, obs, nd, sim[GUARD])
                    steer = math.atan(sim[WHEELBASE] * omega / max(v, sim[CREEP]))
                    steer = min(max(steer, -sim[MAX_STEER]), sim[MAX_STEER])
                    sigma = sim[STEER_GAIN] * (steer - seen[3])
                    command[0] = v
                    command[1] = min(max(sigma, -sim[MAX_STEER_RATE]), sim[MAX_STEER_RATE])
                if kind == NATIVE:  # as CBFQPNative.control: (a, omega) filtered, v integrated
                    native_ref[0] = law[native_law.K_V] * (command[0] - native_v)
                    native_ref[1] = command[1]
                    found = native_step(seen, native_v, native_ref, law, obs, target,
                                        *native_qp, warm, native_u)  # fmt: skip
                    outcome = found[0]
                    if outcome == native_law.UNSOLVED:  # over MAX_SOFT obstacles
                        status = 5
                        break
                    if outcome == native_law.RELAXED:
                        infeasible += 1
                        flags[k % tail] = 1.0
                    native_v = min(max(native_v + native_u[0] * law[native_law.DT], 0.0),
                                   law[native_law.V_MAX])  # fmt: skip
                    command[0], command[1] = native_v, native_u[1]
            else:
                for i in range(m):
                    command[i] = u[i]
        for i in range(n_applied):  # the command of `delay` steps ago (0 before), held
            history[k % (delay + 1), i] = command[i]
            applied[i] = history[(k - delay) % (delay + 1), i] if k >= delay else 0.0
        for i in range(x.size):
            prev[i] = x[i]
        if car:  # the plant's inputs: (v, omega) for the car
            effort += (applied[0] * applied[0] + applied[1] * applied[1]) * dt
        else:
            for i in range(m):
                effort += applied[i] * applied[i] * dt
        if bike:  # x' = f(x) + g(x) (gain u), as each system's dynamics
            v = gain * applied[0]
            rates[0], rates[1] = math.cos(prev[2]) * v, math.sin(prev[2]) * v
            rates[2], rates[3] = math.tan(prev[3]) / sim[WHEELBASE] * v, gain * applied[1]
        elif car:
            v, omega = gain * applied[0], gain * applied[1]
            rates[0], rates[1], rates[2] = math.cos(prev[2]) * v, math.sin(prev[2]) * v, omega
        elif code == SINGLE_INTEGRATOR:
            for i in range(n):
                rates[i] = gain * applied[i]
        elif code == DOUBLE_INTEGRATOR:  # p' = v, v' = u
            for i in range(m):
                rates[i], rates[m + i] = prev[m + i], gain * applied[i]
        else:  # DUFFING; x1^3 written as in Duffing.f, the plant's own damping
            cube = prev[0] * prev[0] * prev[0]
            rates[0] = prev[1]
            rates[1] = prev[0] - cube - sim[PLANT_DAMPING] * prev[1] + gain * applied[0]
        for i in range(x.size):  # the Euler step, the disturbance held over it
            x[i] = prev[i] + dt * (rates[i] + disturbance[k, i] if has_disturbance else rates[i])
        if bike:  # the steering stop, as KinematicBicycle.project
            x[3] = min(max(x[3], -sim[MAX_STEER]), sim[MAX_STEER])
    out_x[:] = x
    back = ring[(k - min(k, tail)) % (tail + 1)]
    net = 0.0
    for i in range(nd):
        net += (x[i] - back[i]) ** 2
    out_tail[0], out_tail[1], out_tail[2] = segments.sum(), math.sqrt(net), flags.sum()
    return status, k, infeasible, min_clear, length, effort


@njit(cache=True, parallel=True, error_model="numpy")
def _batch(X0, sim, prm, law, obs, target, P, K, u_eq, C, lo, hi, mpc, noise, disturbance,
           status, steps, infeasible, min_clear, length, effort, final, tails):  # fmt: skip
    for j in prange(X0.shape[0]):
        st, k, inf, mc, pl, ef = _one(X0[j], sim, prm, law, obs, target, P, K, u_eq, C, lo, hi,
                                      mpc, noise[j], disturbance[j], final[j],
                                      tails[j])  # fmt: skip
        status[j], steps[j], infeasible[j], min_clear[j] = st, k, inf, mc
        length[j], effort[j] = pl, ef


@functools.cache
def _no_mpc():
    """A one-step, no-obstacle MPC model: the record the other laws pass (numba types it)."""
    one, none = np.ones((1, 1)), np.zeros(1)
    return make_model(one, one, one, one, one, one, none, none, none, none, one, none,
                      np.zeros((0, 1)), np.zeros(0), 0.5, 1.0)  # fmt: skip


@contextlib.contextmanager
def _first_compile():
    """Until this process has the batched loop, hold a machine-wide lock while it gets it:
    on a fresh clone the first process compiles it (about 100 s) and writes numba's cache,
    and the others, waiting, load it (seconds), instead of each compiling it at once on
    cores they share (decision P9)."""
    if _batch.overloads or fcntl is None:
        yield
        return
    path = Path(tempfile.gettempdir()) / f"cdfbench-compile-{_SOURCE_KEY}.lock"
    try:
        handle = open(path, "a")  # noqa: SIM115 (closed below; closing releases the lock)
    except OSError:  # another user's lock file: compile without waiting, as without a lock
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield


_SOURCE_KEY = hashlib.sha256(__file__.encode()).hexdigest()[:12]  # one lock per checkout


def _streams(scenario, B: int, start_indices) -> tuple[np.ndarray, np.ndarray]:
    """(B, L, n_x) noise and disturbance rows of each start, L = 0 where one is off."""
    n_x, n_steps = scenario.system.n_x, scenario.n_steps
    indices = range(B) if start_indices is None else [int(i) for i in start_indices]
    drawn = [scenario.perturbation.streams(scenario.name, i, n_steps, n_x) for i in indices]
    return tuple(
        np.ascontiguousarray([d[which] for d in drawn])
        if drawn and drawn[0][which] is not None
        else np.zeros((B, 0, n_x))
        for which in (0, 1)
    )


def supports(scenario) -> bool:
    """True if the batched path covers this scenario (system, obstacle shapes, and the
    Euler scheme: the compiled loops step with Euler only)."""
    if scenario.integrator != "euler":
        return False
    system = scenario.design_system  # for the car: its planar single integrator
    spheres = sphere_arrays(scenario.grown_obstacles, obstacle_width(system))
    return system_code(system) is not None and spheres is not None


def rollout_batch(scenario, x0s, controller, start_indices=None) -> dict:
    """Roll out every state of ``x0s`` (B, n_x) with ``controller`` (any study controller,
    as :func:`cdfbench.make_controller` builds it for the scenario; reset here). The
    scenario's perturbation draws the streams of ``start_indices`` (default 0 .. B-1).

    Returns:
        dict of arrays: status (str), n_steps, qp_infeasible_steps, min_clearance,
        path_length, control_effort (as :func:`cdfbench.sim.metrics.trajectory_metrics`),
        final_state, tail_path, tail_net, tail_infeasible (as
        :func:`cdfbench.sim.metrics.tail_stats` over :data:`TAIL_TIME`), time_to_goal
        (NaN unless reached), and wall_time_s and cpu_time_s for the batch: CPU time,
        which a busy core does not inflate; the calling thread's when numba runs on one
        thread (as on every study worker, whose other threads, a Dask worker's event loop
        among them, are not the batch's), else the process's, every thread's.
    """
    if not supports(scenario):
        raise CdfbenchError(
            "the batched path covers single integrators, the Duffing oscillator, the double "
            "integrator, the car and the bicycle "
            f"with circle/sphere obstacles, Euler steps; {scenario.system.name} with "
            f"{[type(o).__name__ for o in scenario.obstacles]}, {scenario.integrator} steps, "
            "is not covered"
        )
    car = scenario.system.planar_model is not None  # the car, the bicycle: a heading law
    bike = isinstance(scenario.system, KinematicBicycle)
    native = isinstance(controller, CBFQPNative)  # drives the car itself, its own heading law
    qp = controller.inner if car and not native else controller
    X0 = np.ascontiguousarray(np.asarray(x0s, dtype=float).reshape(-1, scenario.system.n_x))
    B = X0.shape[0]
    controller.reset(scenario.as_modelled())
    mpc = _no_mpc()
    if isinstance(qp, MPCCBF):
        runs = qp.solver == MPC_EXACT and qp.fallback == "relaxed" and not qp.strict
        if not (runs and qp._compiled_rows):
            raise CdfbenchError(
                f"the batched path runs MPC-CBF with {MPC_EXACT}, the 'relaxed' fallback (not "
                "strict) and circle obstacles only"
            )
        design = qp.system
        centres, r2, rs2 = sphere_arrays(scenario.grown_obstacles, obstacle_width(design))
        obs = np.hstack([centres, r2[:, None], rs2[:, None]])
        prm = np.zeros(GAMMA_C + 1)
        prm[CODE] = system_code(design)
        law = np.array([MPC_KIND, qp.eta, qp.period])
        target, P, K, u_eq = (
            qp.target,
            np.zeros((1, 1)),
            np.ascontiguousarray(qp.lqr.K),
            qp.lqr.u_eq,
        )
        C, lo, hi, mpc = np.zeros((1, 1)), qp.u_min, qp.u_max, qp._model
    elif isinstance(qp, CLFCBFQP):  # the rotated variant and the HOCBF too
        if qp.system.n_u > 2:
            raise CdfbenchError(f"the batched {qp.name} handles at most 2 inputs")
        if qp.fallback != "relaxed" or qp.strict:
            raise CdfbenchError(
                f"the batched path runs {qp.name} with the 'relaxed' fallback (not strict) only"
            )
        design = qp.system
        centres, r2, rs2 = sphere_arrays(scenario.grown_obstacles, obstacle_width(design))
        obs = np.hstack([centres, r2[:, None], rs2[:, None]])
        prm = np.zeros(GAMMA_C + 1)
        prm[CODE], prm[DAMPING] = system_code(design), getattr(design, "damping", 0.0)
        law = qp.law()
        target, P, K, u_eq = qp.target, qp.P, np.ascontiguousarray(qp.lqr.K), qp.lqr.u_eq
        C, lo, hi = np.zeros((1, 1)), qp.u_min, qp.u_max
    elif native:
        runs = qp.solver == NATIVE_EXACT and qp.fallback == "relaxed" and not qp.strict
        if not runs:
            raise CdfbenchError(
                f"the batched path runs {qp.name} with {NATIVE_EXACT} and the 'relaxed' "
                "fallback (not strict) only"
            )
        obs = np.ascontiguousarray(qp._compiled[1])
        prm = np.zeros(GAMMA_C + 1)
        prm[CODE] = SINGLE_INTEGRATOR
        law, target = qp.law(), qp._compiled[2]
        P, K, u_eq = np.zeros((1, 1)), np.ascontiguousarray(qp.planar_lqr.K), qp.planar_lqr.u_eq
        C = np.zeros((1, 1))
        lo, hi = (np.asarray(b, dtype=float).copy() for b in (scenario.u_min, scenario.u_max))
        controller = qp.heading  # the heading law's settings below are its own
    elif isinstance(qp, DensityGradient):
        centres, r2, rs2 = sphere_arrays(scenario.grown_obstacles, qp.system.n_x)
        obs = np.hstack([centres, r2[:, None], rs2[:, None]])
        prm = np.zeros(GAMMA_C + 1)
        prm[CODE] = SINGLE_INTEGRATOR
        law = density_gradient_law.law_vector(qp.k, qp.alpha, qp.goal_radius, qp.u_bound)
        target, P, K, u_eq = qp.target, qp.density.P, np.ascontiguousarray(qp.lqr.K), qp.lqr.u_eq
        C, lo, hi = (
            np.zeros((1, 1)),
            -np.full(qp.system.n_u, np.inf),
            np.full(qp.system.n_u, np.inf),
        )
    elif isinstance(qp, ClosedFormController | Nominal):
        design = qp.system
        centres, r2, rs2 = sphere_arrays(scenario.grown_obstacles, obstacle_width(design))
        obs = np.hstack([centres, r2[:, None], rs2[:, None]])
        prm = np.zeros(GAMMA_C + 1)
        prm[CODE], prm[DAMPING] = system_code(design), getattr(design, "damping", 0.0)
        law, target, K, u_eq, P = qp.law, qp.target, qp.K, qp.lqr.u_eq, qp.lqr.P
        C, lo, hi = np.zeros((1, 1)), qp.lo, qp.hi
    elif isinstance(qp, QPCDF):
        if getattr(qp, "fallback", None) != "relaxed":
            raise CdfbenchError("the batched path runs QP-CDF with the 'relaxed' fallback only")
        if qp._kernel is None:
            raise CdfbenchError("the batched path needs QP-CDF with nominal None or 'lqr'")
        prm, obs, target, P, K, u_eq, C, lo, hi = qp._kernel[:9]
        law = np.zeros(6)
    else:
        raise CdfbenchError(f"the batched path does not run {qp.name}")
    aligned = car and controller.speed == "aligned"
    heading = ([controller.k, controller.omega_max, controller.v_max, controller.min_speed,
                float(aligned), controller.guard_gain if aligned else 0.0]
               if car else [0.0] * 6)  # fmt: skip
    perturbation, dt = scenario.perturbation, scenario.dt
    plant = [perturbation.period_steps(dt), perturbation.delay_steps(dt),
             perturbation.input_gain, getattr(scenario.system, "damping", 0.0),
             scenario.control_step]  # fmt: skip
    bicycle = ([1.0, scenario.system.wheelbase, scenario.system.max_steer,
                controller.steer_gain, controller.max_steer_rate, controller.creep_speed]
               if bike else [0.0] * 6)  # fmt: skip
    sim = np.array([scenario.n_steps, dt, scenario.goal_tolerance,
                    scenario.stall_speed, round(scenario.stall_time / dt), float(car),
                    *heading, max(1, round(TAIL_TIME / dt)), *plant, *bicycle],
                   dtype=float)  # fmt: skip
    noise, disturbance = _streams(scenario, B, start_indices)
    status = np.empty(B, dtype=np.int64)
    steps = np.empty(B, dtype=np.int64)
    infeasible = np.empty(B, dtype=np.int64)
    min_clear = np.empty(B)
    length, effort = np.empty(B), np.empty(B)
    final = np.empty_like(X0)
    tails = np.empty((B, 3))
    clock = time.thread_time if numba.get_num_threads() == 1 else time.process_time
    with _first_compile():
        start, cpu = time.perf_counter(), clock()
        _batch(X0, sim, prm, law, obs, target, P, K, u_eq, C, lo, hi, mpc, noise, disturbance,
               status, steps, infeasible, min_clear, length, effort, final, tails)  # fmt: skip
        wall, cpu = time.perf_counter() - start, clock() - cpu
    names = np.array(STATUS)[status]
    return {
        "status": names,
        "n_steps": steps,
        "qp_infeasible_steps": infeasible,
        "min_clearance": min_clear,
        "path_length": length,
        "control_effort": effort,
        "final_state": final,
        "tail_path": tails[:, 0],
        "tail_net": tails[:, 1],
        "tail_infeasible": tails[:, 2].astype(np.int64),
        "time_to_goal": np.where(names == "reached", steps * scenario.dt, np.nan),
        "wall_time_s": wall,
        "cpu_time_s": cpu,
    }


__all__ = ["DUFFING", "SINGLE_INTEGRATOR", "STATUS", "rollout_batch", "supports"]
