"""The multi-agent position swap (issue 33): N planar single-integrator agents start on a
circle and each goes to the antipodal point, every agent running the same controller and
seeing the others as circles that move (decision H24).

Agent i's controller is designed on a scene of its own (its target, the other N - 1 agents
as circles of radius 2 r around their centres: the Minkowski sum of two bodies of radius
r, so agent i's centre must stay out of them), and at each step it follows that scene with
the others where they are and, for a controller with the time term, moving at their last
velocities. An agent that reaches its target stops there and stays an obstacle. The run
succeeds when every agent has reached with no two bodies ever touching; the contact test
between two agents over a step is exact (both move linearly over it).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass

import numpy as np

from cdfbench.controllers.base import checked_control
from cdfbench.exceptions import CdfbenchError, ScenarioError
from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SingleIntegrator
from cdfbench.sim.rollout import MAX_WALL_TIME

CIRCLE = 5.0  # the radius of the circle the agents start on
BODY = 0.25  # each agent's radius
RING = 1.0  # the sensing ring around another agent's collision circle
JITTER = 0.2  # each start's seeded angular jitter, as a share of the spacing (no symmetry)
HORIZON = 40.0  # seconds
DT, U_MAX, TOLERANCE = 0.01, 2.0, 0.05  # the random fields' step, bound and goal tolerance
MAX_AGENTS = 16


@dataclass
class SwapRun:
    """One swap: ``status`` "reached" (every agent), "collision" (two bodies touched),
    "timeout" or "error" (``message``); ``time`` when the last agent reached (NaN
    otherwise); ``reached`` how many did; ``min_clearance`` the smallest gap between two
    bodies over the run (<= 0: contact); ``step_time_us`` the median wall time of one
    agent's control step (follow and control); ``paths`` (steps + 1, N, 2)."""

    status: str
    time: float
    reached: int
    min_clearance: float
    step_time_us: float
    paths: np.ndarray
    message: str = ""


def swap_positions(n_agents: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(starts, targets), each (N, 2): angles 2 pi i / N jittered by up to JITTER of the
    spacing (``numpy.random.default_rng([seed, n_agents])``), targets antipodal."""
    if not (isinstance(n_agents, int) and 2 <= n_agents <= MAX_AGENTS):
        raise ScenarioError(f"the swap takes 2..{MAX_AGENTS} agents, got {n_agents!r}")
    rng = np.random.default_rng([seed, n_agents])
    spacing = 2.0 * math.pi / n_agents
    angles = spacing * (np.arange(n_agents) + rng.uniform(-JITTER, JITTER, n_agents))
    starts = CIRCLE * np.column_stack([np.cos(angles), np.sin(angles)])
    return starts, -starts


def agent_scene(i: int, starts, targets) -> Scenario:
    """Agent i's scene: its start and target, the other agents as circles parked far away
    (a scene as written may not cover its target; :func:`run_swap` moves them in at once)."""
    others = [Sphere([1e3 + 10.0 * j, 1e3], 2.0 * BODY, 2.0 * BODY + RING)
              for j in range(len(starts) - 1)]  # fmt: skip
    return Scenario(name=f"swap{len(starts)}_agent{i}", system=SingleIntegrator(2),
                    target=targets[i], initial_states=[starts[i]], obstacles=others,
                    dt=DT, horizon=HORIZON, u_min=-U_MAX, u_max=U_MAX,
                    goal_tolerance=TOLERANCE)  # fmt: skip


def pair_clearance(x0, x1) -> float:
    """The smallest gap between two bodies over a step where every agent moves linearly
    from x0 (N, 2) to x1: per pair, the closest approach of the relative segment."""
    i, j = np.triu_indices(len(x0), 1)
    r0, r1 = x0[i] - x0[j], x1[i] - x1[j]
    d = r1 - r0
    dd = np.sum(d * d, axis=1)
    s = np.clip(np.divide(-np.sum(r0 * d, axis=1), dd, out=np.zeros_like(dd), where=dd > 0),
                0.0, 1.0)  # fmt: skip
    return float(np.min(np.linalg.norm(r0 + s[:, None] * d, axis=1))) - 2.0 * BODY


def _snapshot(scene: Scenario, positions, velocities) -> Scenario:
    """``scene`` with its circles at ``positions`` moving at ``velocities``."""
    moved = []
    for ob, centre in zip(scene.obstacles, positions, strict=True):
        ob = copy.copy(ob)
        ob.center = np.array(centre, dtype=float)
        moved.append(ob)
    return scene.snapshot(moved, velocities)


def run_swap(make, n_agents: int, seed: int = 0, max_wall_time: float = MAX_WALL_TIME) -> SwapRun:
    """The swap of ``n_agents`` with ``make(scene)`` giving each agent's controller (reset
    by this function). A :class:`CdfbenchError` from a controller ends the run "error";
    ``max_wall_time`` seconds of wall time, "timeout" with a message (as the rollout's)."""
    clock = time.perf_counter()
    starts, targets = swap_positions(n_agents, seed)
    scenes = [agent_scene(i, starts, targets) for i in range(n_agents)]
    x, v = starts.copy(), np.zeros_like(starts)
    paths, timings = [x.copy()], []
    done = np.zeros(n_agents, dtype=bool)
    status, message, least, finished = "timeout", "", math.inf, math.nan
    steps = int(round(HORIZON / DT))
    try:
        controllers = [make(scene) for scene in scenes]
        for controller, scene in zip(controllers, scenes, strict=True):
            controller.reset(scene)
        for k in range(steps + 1):
            if k > 0:
                least = min(least, pair_clearance(paths[-2], x))
                if least <= 0.0:
                    status = "collision"
                    break
            done |= np.linalg.norm(x - targets, axis=1) <= TOLERANCE
            if done.all():
                status, finished = "reached", k * DT
                break
            if k == steps:
                break
            if k % 64 == 63 and time.perf_counter() - clock > max_wall_time:
                message = f"wall-time limit: stopped after {max_wall_time:g} s at t = {k * DT:g} s"
                break
            u = np.zeros_like(x)
            for i in np.flatnonzero(~done):
                others = np.arange(n_agents) != i
                start = time.perf_counter()
                controllers[i].follow(_snapshot(scenes[i], x[others], v[others]))
                control, _ = controllers[i].control(k * DT, x[i].copy())
                timings.append(time.perf_counter() - start)
                u[i] = checked_control(type(controllers[i]).name, control, 2, k * DT)
            x = x + DT * u
            v = u
            paths.append(x.copy())
    except CdfbenchError as exc:
        status, message = "error", f"{type(exc).__name__}: {exc}"
    median = float(np.median(timings)) * 1e6 if timings else math.nan
    return SwapRun(status, finished, int(done.sum()), least, median, np.array(paths), message)


__all__ = ["SwapRun", "agent_scene", "pair_clearance", "run_swap", "swap_positions"]
