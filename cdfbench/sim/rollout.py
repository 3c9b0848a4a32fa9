"""Rollouts: forward Euler with the control held over each step (the paper's scheme) or RK4."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from cdfbench.controllers.base import Controller, QPStatus, StepInfo, checked_control
from cdfbench.exceptions import CdfbenchError, ScenarioError
from cdfbench.model.moving import Moving, segment_clearance_at
from cdfbench.model.obstacles import FunctionObstacle, Sphere

DIVERGED = 1e12  # a state coordinate beyond this counts as diverged (before it overflows)
MAX_WALL_TIME = 600.0  # s: a run still going after this ends "timeout" (decision S8)


def step_euler(system, x, u, dt, d=None):
    """One Euler step of x' = f(x) + g(x) u (+ d, a disturbance held over the step)."""
    rate = system.dynamics(x, u)
    return system.project(x + dt * (rate if d is None else rate + d))


def step_rk4(system, x, u, dt, d=None):
    def rate(y):
        r = system.dynamics(y, u)
        return r if d is None else r + d

    k1 = rate(x)
    k2 = rate(x + 0.5 * dt * k1)
    k3 = rate(x + 0.5 * dt * k2)
    k4 = rate(x + dt * k3)
    return system.project(x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))


INTEGRATORS = {"euler": step_euler, "rk4": step_rk4}


@dataclass
class Trajectory:
    """One run: states x[0..N], controls u[0..N-1] (u[k] held on [t_k, t_k+1)), records.

    ``status`` is how the rollout ended: one of :data:`OUTCOMES`.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    infos: list[StepInfo]
    status: str
    message: str = ""
    wall_time: float = 0.0
    meta: dict = field(default_factory=dict)


def _packed_spheres(obstacles):
    """(centres, radii) and their common coordinates if every obstacle is a sphere on the
    same coordinates (the compiled segment test serves), else (None, None)."""
    if not obstacles or not all(type(ob) is Sphere for ob in obstacles):
        return None, None
    dims = obstacles[0].dims
    if any(ob.dims != dims for ob in obstacles):
        return None, None
    centres = np.array([ob.center for ob in obstacles], dtype=float)
    return (centres, np.array([ob.radius for ob in obstacles])), list(dims)


@njit(cache=True, error_model="numpy")
def _segment_clearance(p0, p1, centres, radii):
    """min over spheres of Sphere.segment_clearance(p0, p1): the distance from each centre
    to the closest point of the segment, minus the radius (the same arithmetic)."""
    dd = 0.0
    for i in range(p0.size):
        dd += (p1[i] - p0[i]) ** 2
    best = np.inf
    for o in range(centres.shape[0]):
        along = 0.0
        for i in range(p0.size):
            along += (centres[o, i] - p0[i]) * (p1[i] - p0[i])
        t = min(max(along / dd, 0.0), 1.0) if dd > 0.0 else 0.0
        s = 0.0
        for i in range(p0.size):
            s += (p0[i] + t * (p1[i] - p0[i]) - centres[o, i]) ** 2
        best = min(best, math.sqrt(s) - radii[o])
    return best


@njit(cache=True, error_model="numpy")
def _relative_segment_clearance(p0, p1, centres, radii, offsets0, offsets1):
    """min over circles o of the distance from centres[o] to the segment p0 - offsets0[o] ->
    p1 - offsets1[o] minus radii[o]: each circle's Moving.moving_segment_clearance (its
    centre displaced by offsets0 at the step's start and offsets1 at its end)."""
    best = np.inf
    for o in range(centres.shape[0]):
        dd, along = 0.0, 0.0
        for i in range(p0.size):
            d = (p1[i] - offsets1[o, i]) - (p0[i] - offsets0[o, i])
            dd += d * d
            along += (centres[o, i] - (p0[i] - offsets0[o, i])) * d
        t = min(max(along / dd, 0.0), 1.0) if dd > 0.0 else 0.0
        s = 0.0
        for i in range(p0.size):
            q0, q1 = p0[i] - offsets0[o, i], p1[i] - offsets1[o, i]
            s += (q0 + t * (q1 - q0) - centres[o, i]) ** 2
        value = math.sqrt(s) - radii[o]
        if value != value:  # NaN: no test of safety passes on it
            return value
        best = min(best, value)
    return best


def moving_clearance(obstacles, dt: float):
    """``clearance(previous, x, k)``: the smallest clearance over step k - 1 -> k among
    ``obstacles``, some moving (exact on the relative motion, NaN propagating). Circles on
    one set of coordinates are tested in compiled code with their offsets at both ends of
    the step (each computed once); other shapes shape by shape."""
    shapes = [ob.shape if isinstance(ob, Moving) else ob for ob in obstacles]
    spheres, dims = _packed_spheres(shapes)
    if spheres is None:

        def clearance(previous, x, k):
            t0, t1 = max(k - 1, 0) * dt, k * dt
            found = [segment_clearance_at(ob, previous, x, t0, t1) for ob in obstacles]
            return float(np.min(found))

        return clearance
    offsets = np.zeros((len(obstacles), len(dims)))
    movers = [(i, ob.motion) for i, ob in enumerate(obstacles) if isinstance(ob, Moving)]
    state = {"k": 0, "at": offsets, "before": offsets}

    def at(k):
        found = offsets.copy()
        for i, motion in movers:
            found[i] = motion.offset(k * dt)
        return found

    def clearance(previous, x, k):
        if k != state["k"]:  # the last step's end is this one's start
            state["before"] = state["at"] if k == state["k"] + 1 else at(max(k - 1, 0))
            state["at"], state["k"] = at(k), k
        return _relative_segment_clearance(previous[dims], x[dims], *spheres, state["before"],
                                           state["at"])  # fmt: skip

    return clearance


def rollout(
    scenario,
    controller: Controller,
    x0,
    *,
    integrator: str | None = None,
    max_wall_time: float = MAX_WALL_TIME,
    start_index: int = 0,
) -> Trajectory:
    """Run ``controller`` on ``scenario`` from ``x0`` until an outcome.

    The run ends when the state is non-finite or beyond :data:`DIVERGED` ("diverged"),
    when the segment from the last state (or the body of ``body_radius`` swept along it)
    touches an obstacle ("collision"), within ``goal_tolerance`` of the target ("reached"),
    stopped away from the goal (speed below ``stall_speed`` for ``stall_time`` seconds:
    "stalled"; not among moving obstacles, where waiting for one to pass is a way through),
    or at the horizon or after ``max_wall_time`` seconds of wall time ("timeout",
    the latter with a message). A :class:`CdfbenchError` raised by the
    controller or the system ends it with status "error" and the message; other exceptions
    propagate (the harness records them).

    The scenario's :class:`~cdfbench.model.perturbation.Perturbation` applies: the
    controller is designed on :meth:`Scenario.as_modelled`, sees the state plus the noise,
    updates every ``control_period`` (the plant holds the input in between; the records of
    held steps have mode "held") and acts ``control_delay`` late; the plant steps with the
    input gain and the disturbance. Its streams are those of start ``start_index``.
    """
    start = time.perf_counter()
    system = scenario.system
    stepper = INTEGRATORS[integrator or scenario.integrator]
    dt = scenario.dt
    x = np.asarray(x0, dtype=float).copy()
    xs, us, infos = [x.copy()], [], []
    status, message = "timeout", ""
    position_dims = list(system.position_dims)
    stall_steps = int(round(scenario.stall_time / dt))
    stopped = 0
    body = scenario.body_radius
    moving = scenario.moving  # collisions on the relative motion; a snapshot a step (H22)
    spheres, sphere_dims = (None, None) if moving else _packed_spheres(scenario.obstacles)
    moving_test = moving_clearance(scenario.obstacles, dt) if moving else None
    # a user's obstacle function can return NaN; the built-in shapes are checked when made
    user_functions = [ob for ob in scenario.obstacles if isinstance(ob, FunctionObstacle)]
    perturbation = scenario.perturbation
    noise, disturbance = perturbation.streams(
        scenario.name, start_index, scenario.n_steps, system.n_x
    )
    period, delay = perturbation.period_steps(dt), perturbation.delay_steps(dt)
    gain = perturbation.input_gain
    computed: list[np.ndarray] = []  # the controls by step, for the delay
    held = StepInfo(QPStatus.NO_QP, mode="held")
    try:
        controller.reset((scenario.at(0.0) if moving else scenario).as_modelled())
        for k in range(scenario.n_steps + 1):
            if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > DIVERGED:
                status = "diverged"
                break
            previous = xs[-2] if k > 0 else x  # the segment since the last sample
            if spheres is not None:
                clear = _segment_clearance(previous[sphere_dims], x[sphere_dims], *spheres)
                unknown, hit = clear != clear, clear <= body
            elif moving:
                clear = moving_test(previous, x, k)
                unknown, hit = clear != clear, clear <= body
            else:
                unknown = not all(np.isfinite(ob.c(x)) for ob in user_functions)
                hit = any(ob.segment_hits(previous, x, body) for ob in scenario.obstacles)
            if unknown:  # NaN: no test of safety can pass on it, nor may it count as safe
                raise ScenarioError(f"an obstacle's function is not a number at x = {x}")
            if hit:
                status = "collision"
                break
            if scenario.distance_to_goal(x) <= scenario.goal_tolerance:
                status = "reached"
                break
            if k > 0 and not moving:  # among moving obstacles waiting can be a strategy
                speed = np.linalg.norm(x[position_dims] - xs[-2][position_dims]) / dt
                stopped = stopped + 1 if speed < scenario.stall_speed else 0
                if stopped >= stall_steps:
                    status = "stalled"
                    break
            if k == scenario.n_steps:
                break
            if k % 256 == 255 and time.perf_counter() - start > max_wall_time:
                message = f"wall-time limit: stopped after {max_wall_time:g} s at t = {k * dt:g} s"
                break
            if k % period == 0:
                if moving:
                    controller.follow(scenario.at(k * dt).as_modelled())
                seen = x if noise is None else x + noise[k]
                u, info = controller.control(k * dt, seen)
                u = checked_control(controller.name, u, system.n_u, k * dt)  # a copy
            else:
                info = held
            if delay:
                computed.append(u)
                applied = computed[k - delay] if k >= delay else np.zeros(system.n_u)
            else:
                applied = u
            d = None if disturbance is None else disturbance[k]
            with np.errstate(all="ignore"):
                x = stepper(system, x, applied if gain == 1.0 else gain * applied, dt, d)
            us.append(applied)
            infos.append(info)
            xs.append(x.copy())
    except CdfbenchError as exc:
        status, message = "error", f"{type(exc).__name__}: {exc}"
    n_u = system.n_u
    u_arr = np.array(us).reshape(len(us), n_u)
    return Trajectory(
        t=dt * np.arange(len(xs)),
        x=np.array(xs),
        u=u_arr,
        infos=infos,
        status=status,
        message=message,
        wall_time=time.perf_counter() - start,
    )
