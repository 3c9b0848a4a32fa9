"""Batched rollouts: B trajectories at once, each a compiled loop, on numba's threads.

Each trajectory is an independent compiled loop over its steps (the controller's compiled
law, the drive that turns its control into the plant's input, the plant's Euler step, the
outcome checks of :func:`cdfbench.sim.rollout.rollout`); threads spread the B loops over
the cores. The loop knows no controller or system by name: the controller offers
its law and drive and the system its plant as records (:mod:`cdfbench.model.batched`), and
numba compiles one loop per type of record, cached on disk (the built-in drives share one
type, as the built-in plants do: one loop per law, decision P12). The outcomes equal the
one-at-a-time path (``tests/test_batch.py``).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import tempfile
import time
import types
from collections import namedtuple
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numba
import numpy as np
from numba import njit

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock, each process compiles
    fcntl = None

from cdfbench.exceptions import CdfbenchError
from cdfbench.model.batched import (
    RELAXED,
    UNSOLVED,
    drive_step,
    drive_work,
    law_step,
    law_vehicle,
    law_work,
    plant_project,
    plant_rates,
)
from cdfbench.sim.metrics import OUTCOMES, TAIL_TIME
from cdfbench.sim.rollout import DIVERGED
from cdfbench.solvers.packed_scene import obstacle_width, sphere_arrays

# the batch's statuses: the outcomes a run can end in here (sim.metrics.OUTCOMES; "error" is
# the one-at-a-time path's), and HAND_OVER for a start whose law returned UNSOLVED, which
# the one-at-a-time path must run (sim.runs.run_starts does): it never reaches a row
HAND_OVER = "unsolved"


class NotBatched(CdfbenchError):
    """The controller gives no compiled law for this scene (QP-CDF's rows on a system
    without a code): its starts run one at a time."""


STATUS = (*OUTCOMES[:5], HAND_OVER)

# the scene as the loop checks it: obstacle rows [centre, r^2, r_s^2] (the grown circles or
# spheres on the position) and the target (the goal coordinates: the first target.size)
Scene = namedtuple("Scene", "obs target")
# the run's settings: steps, dt, goal tolerance, the stall test, the tail window in steps;
# the perturbation's steps per control update and of delay; the law's outputs, the plant's
# inputs
Settings = namedtuple(
    "Settings",
    "n_steps dt goal_tolerance stall_speed stall_steps tail period delay n_controls n_inputs",
)
# one trajectory's outcome (status: an index into STATUS)
Outcome = namedtuple(
    "Outcome",
    "status steps infeasible min_clearance path_length control_effort final tail_path "
    "tail_net tail_infeasible",
)


@njit(cache=True, inline="always", error_model="numpy")
def _crossing(prev, x, obs):
    """(the segment prev -> x meets a (grown) sphere, its least clearance)."""
    nd = obs.shape[1] - 2
    inside, least = False, np.inf
    for o in range(obs.shape[0]):
        dd = along = 0.0
        for i in range(nd):
            dd += (x[i] - prev[i]) ** 2
            along += (obs[o, i] - prev[i]) * (x[i] - prev[i])
        t = min(max(along / dd, 0.0), 1.0) if dd > 0.0 else 0.0
        s = 0.0
        for i in range(nd):
            s += (prev[i] + t * (x[i] - prev[i]) - obs[o, i]) ** 2
        least = min(least, math.sqrt(s) - math.sqrt(obs[o, nd]))
        if s - obs[o, nd] <= 0.0:
            inside = True
    return inside, least


@njit(cache=True, inline="always", error_model="numpy")
def _moved(prev, x, nd):
    """|x - prev| over the first nd coordinates."""
    step = 0.0
    for i in range(nd):
        step += (x[i] - prev[i]) ** 2
    return math.sqrt(step)


@njit(cache=True, error_model="numpy")
def _one(x0, scene, settings, law, drive, plant, noise, disturbance):
    """One trajectory to its outcome (:data:`Outcome`): the law's control at each update
    (an UNSOLVED step is status 5: the one-at-a-time path must run it), the drive's input,
    the plant's Euler step, with the perturbations of :func:`cdfbench.sim.rollout.rollout`
    (``noise`` and ``disturbance`` have a row per step, or none: off)."""
    obs, target = scene.obs, scene.target
    n, nd, m = target.size, obs.shape[1] - 2, settings.n_controls
    work, state = law_work(law, n, m), drive_work(drive)
    u, plane = np.empty(m), np.empty(n)
    seen, rates = np.empty(x0.size), np.empty(x0.size)
    period, delay, dt = settings.period, settings.delay, settings.dt
    n_inputs = settings.n_inputs
    history = np.zeros((delay + 1, n_inputs))  # the last commands, for the delay
    applied, command = np.zeros(n_inputs), np.zeros(n_inputs)
    has_noise, has_disturbance = noise.shape[0] > 0, disturbance.shape[0] > 0
    x, prev = x0.copy(), x0.copy()
    stopped = infeasible = 0
    min_clear = np.inf
    length = effort = 0.0  # path length of the position; sum of |applied u|^2 dt
    tail = settings.tail  # the last `tail` steps: their path, net move and infeasible QPs
    ring = np.empty((tail + 1, nd))
    segments, flags = np.zeros(tail), np.zeros(tail)
    status = 3
    k = 0
    for k in range(settings.n_steps + 1):
        finite = True
        for i in range(x.size):
            if not (abs(x[i]) <= DIVERGED):
                finite = False
        if not finite:
            status = 4
            break
        if k > 0:
            step_length = _moved(prev, x, nd)
            length += step_length
            segments[k % tail] = step_length
        for i in range(nd):
            ring[k % (tail + 1), i] = x[i]
        inside, least = _crossing(prev, x, obs)  # x itself at k = 0
        min_clear = min(min_clear, least)
        if inside:
            status = 1
            break
        if _moved(target, x, n) <= settings.goal_tolerance:
            status = 0
            break
        if k > 0:
            stopped = stopped + 1 if _moved(prev, x, nd) / dt < settings.stall_speed else 0
            if stopped >= settings.stall_steps:
                status = 2
                break
        if k == settings.n_steps:
            break
        flags[k % tail] = 0.0
        if k % period == 0:  # a control update (else the plant holds its input)
            for i in range(x.size):
                seen[i] = x[i] + noise[k, i] if has_noise else x[i]
            for i in range(n):
                plane[i] = seen[i]
            outcome = law_step(law, work, plane, k * dt, u)
            if outcome != UNSOLVED:
                drive_step(drive, state, seen, u, obs, command)
                filtered = law_vehicle(law, work, seen, command)
                outcome = outcome if filtered != RELAXED else RELAXED
                outcome = UNSOLVED if filtered == UNSOLVED else outcome
            if outcome == UNSOLVED:
                status = 5
                break
            if outcome == RELAXED:
                infeasible += 1
                flags[k % tail] = 1.0
        for i in range(n_inputs):  # the command of `delay` steps ago (0 before), held
            history[k % (delay + 1), i] = command[i]
            applied[i] = history[(k - delay) % (delay + 1), i] if k >= delay else 0.0
        for i in range(x.size):
            prev[i] = x[i]
        if plant.joint_effort:  # |applied|^2 dt as one term
            square = 0.0
            for i in range(n_inputs):
                square += applied[i] * applied[i]
            effort += square * dt
        else:
            for i in range(n_inputs):
                effort += applied[i] * applied[i] * dt
        plant_rates(plant, prev, applied, rates)
        for i in range(x.size):  # the Euler step, the disturbance held over it
            x[i] = prev[i] + dt * (rates[i] + disturbance[k, i] if has_disturbance else rates[i])
        plant_project(plant, x)
    back = ring[(k - min(k, tail)) % (tail + 1)]
    return Outcome(status, k, infeasible, min_clear, length, effort, x, segments.sum(),
                   _moved(back, x, nd), flags.sum())  # fmt: skip


@njit(cache=True, nogil=True, error_model="numpy")
def _batch(X0, scene, settings, law, drive, plant, streams, out):
    """Every row of X0 through :func:`_one`, into the arrays of ``out`` (:data:`Outcome`);
    without the GIL, so that threads run slices of a batch at once (:func:`_run`)."""
    noise, disturbance = streams
    for j in range(X0.shape[0]):
        one = _one(X0[j], scene, settings, law, drive, plant, noise[j], disturbance[j])
        out.status[j] = one.status
        out.steps[j] = one.steps
        out.infeasible[j] = one.infeasible
        out.min_clearance[j] = one.min_clearance
        out.path_length[j] = one.path_length
        out.control_effort[j] = one.control_effort
        out.final[j] = one.final
        out.tail_path[j] = one.tail_path
        out.tail_net[j] = one.tail_net
        out.tail_infeasible[j] = one.tail_infeasible


def _twin(function, name: str, *, cache: bool, **replaced):
    """A twin of the compiled ``function`` named ``name`` (numba's cache files are named by
    it), its global names ``replaced``."""
    py = function.py_func
    twin = types.FunctionType(py.__code__, {**py.__globals__, **replaced}, name)
    twin.__qualname__ = name
    return njit(cache=cache, nogil=True, error_model="numpy")(twin)


# the loop for records of other packages (a plugin's law): numba's cache index of a loop
# holds the argument types of every loop it has cached, and a process without the plugin
# could not read the index again (decision P12)
_one_own = _twin(_one, "_one_own", cache=False)
_batch_own = _twin(_batch, "_batch_own", cache=False, _one=_one_own)
BUILT_IN = ("cdfbench", "baselines")  # the packages whose records the cached loop takes
_LOOPS: dict = {}  # a built-in law's loop, by its record type


def _law_key(law_type: type) -> str:
    name = f"{law_type.__module__}.{law_type.__qualname__}"
    return hashlib.sha256(name.encode()).hexdigest()[:10]


def _loop(*records):
    """The loop of these records: a cached loop of its own for each built-in law (its own
    cache files, so that two processes compiling two laws at once write different indexes),
    the uncached twin for a plugin's."""
    types_ = [r if isinstance(r, type) else type(r) for r in records]
    if not all(t.__module__.partition(".")[0] in BUILT_IN for t in types_):
        return _batch_own
    key = _law_key(types_[0])
    if key not in _LOOPS:
        one = _twin(_one, f"_one_{key}", cache=True)
        _LOOPS[key] = _twin(_batch, f"_batch_{key}", cache=True, _one=one)
    return _LOOPS[key]


def _run(X0, scene, settings, law, drive, plant, streams, out) -> None:
    """The loop (:func:`_loop`) over numba's thread count (1 on every study worker):
    contiguous slices of the batch on as many threads. Threads, not numba's ``prange``: a
    parallel loop costs seconds more to compile for each law, and the rows are
    independent."""
    batch = _loop(law, drive, plant)
    threads = min(numba.get_num_threads(), X0.shape[0])
    if threads <= 1:
        batch(X0, scene, settings, law, drive, plant, streams, out)
        return
    edges = np.linspace(0, X0.shape[0], threads + 1).astype(int)

    def part(a, b):
        part_streams = tuple(s[a:b] for s in streams)
        part_out = type(out)(*(column[a:b] for column in out))
        batch(X0[a:b], scene, settings, law, drive, plant, part_streams, part_out)

    with ThreadPoolExecutor(threads) as pool:
        for done in [pool.submit(part, a, b) for a, b in zip(edges[:-1], edges[1:])]:
            done.result()


@contextlib.contextmanager
def _first_compile(kinds):
    """Until this process has the loop of these (law, drive, plant) record types, hold a
    machine-wide lock while it gets it: on a fresh clone the first process compiles it and
    writes numba's cache, and the others, waiting, load it (seconds), instead of each
    compiling it at once on cores they share (decision P9). One lock per law: each law's
    loop has its own cache files (:func:`_loop`), so two processes compile two laws at once
    without writing one index. A plugin's loop (never cached) takes no lock."""
    if kinds in _LOADED or fcntl is None or _loop(*kinds) is _batch_own:
        yield
        return
    name = f"cdfbench-compile-{_SOURCE_KEY}-{_law_key(kinds[0])}.lock"
    path = Path(tempfile.gettempdir()) / name
    try:
        handle = open(path, "a")  # noqa: SIM115 (closed below; closing releases the lock)
    except OSError:  # another user's lock file: compile without waiting, as without a lock
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    _LOADED.add(kinds)


_LOADED: set[tuple[type, type, type]] = set()  # the loops this process has
_SOURCE_KEY = hashlib.sha256(__file__.encode()).hexdigest()[:12]  # one lock per checkout


def _streams(scenario, indices) -> tuple[np.ndarray, np.ndarray]:
    """(B, L, n_x) noise and disturbance rows of the starts ``indices`` (B of them), L = 0
    where one is off."""
    n_x, n_steps = scenario.system.n_x, scenario.n_steps
    drawn = [scenario.perturbation.streams(scenario.name, int(i), n_steps, n_x) for i in indices]
    return tuple(
        np.ascontiguousarray([d[which] for d in drawn])
        if drawn and drawn[0][which] is not None
        else np.zeros((len(indices), 0, n_x))
        for which in (0, 1)
    )


STREAM_BYTES = 64 * 2**20  # the noise and disturbance rows a batch holds at once, at most


def _chunks(scenario, B: int) -> list[tuple[int, int]]:
    """Start ranges whose perturbation streams fit in :data:`STREAM_BYTES` (robustness at
    dt 5e-6 held 160 MB per start, every start of a scene at once); one range without
    streams. Each start's streams are its own, so the chunks change no result."""
    perturbation = scenario.perturbation
    kinds = (perturbation.noise != "none") + (perturbation.disturbance != "none")
    per_start = kinds * scenario.n_steps * scenario.system.n_x * 8
    size = max(1, B if per_start == 0 else STREAM_BYTES // per_start)
    return [(lo, min(lo + size, B)) for lo in range(0, B, size)] or [(0, 0)]


def supports(scenario) -> bool:
    """True if the batched path covers this scenario: its system has a compiled plant, its
    obstacles are circles or spheres on the position, and it steps with Euler (the compiled
    loops' only scheme), and no obstacle moves (moving scenes run one start at a time)."""
    if scenario.integrator != "euler" or scenario.moving:
        return False
    spheres = sphere_arrays(scenario.grown_obstacles, obstacle_width(scenario.design_system))
    return spheres is not None and scenario.system.batched_plant(1.0) is not None


def rollout_batch(scenario, x0s, controller, start_indices=None) -> dict:
    """Roll out every state of ``x0s`` (B, n_x) with ``controller`` (any controller whose
    :meth:`~cdfbench.controllers.base.Controller.batched_law` gives a record, as
    :func:`cdfbench.make_controller` builds it for the scenario; reset here). The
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
            "the batched path covers systems with a compiled plant (single integrators, the "
            "Duffing oscillator, the double integrator, the car and the bicycle) "
            f"with circle/sphere obstacles, Euler steps; {scenario.system.name} with "
            f"{[type(o).__name__ for o in scenario.obstacles]}, {scenario.integrator} steps, "
            "is not covered"
        )
    X0 = np.ascontiguousarray(np.asarray(x0s, dtype=float).reshape(-1, scenario.system.n_x))
    B = X0.shape[0]
    controller.reset(scenario.as_modelled())
    law = controller.batched_law(scenario)
    if law is None:
        raise NotBatched(f"the batched path does not run {controller.name} on {scenario.name}")
    drive = controller.batched_drive(scenario)
    perturbation, dt, design = scenario.perturbation, scenario.dt, scenario.design_system
    plant = scenario.system.batched_plant(perturbation.input_gain)
    centres, r2, rs2 = sphere_arrays(scenario.grown_obstacles, obstacle_width(design))
    scene = Scene(np.hstack([centres, r2[:, None], rs2[:, None]]), scenario.target)
    settings = Settings(int(scenario.n_steps), float(dt), float(scenario.goal_tolerance),
                        float(scenario.stall_speed), round(scenario.stall_time / dt),
                        max(1, round(TAIL_TIME / dt)), perturbation.period_steps(dt),
                        perturbation.delay_steps(dt), design.n_u, scenario.system.n_u)  # fmt: skip
    indices = np.arange(B) if start_indices is None else np.asarray(start_indices)
    count = (np.empty(B, dtype=np.int64) for _ in range(3))
    out = Outcome(*count, np.empty(B), np.empty(B), np.empty(B), np.empty_like(X0),
                  np.empty(B), np.empty(B), np.empty(B))  # fmt: skip
    clock = time.thread_time if numba.get_num_threads() == 1 else time.process_time
    wall = cpu = 0.0
    for lo, hi in _chunks(scenario, B):  # the perturbation's streams, a chunk's at a time
        streams = _streams(scenario, indices[lo:hi])
        part = Outcome(*(a[lo:hi] for a in out))  # views: the chunk fills its rows of out
        with _first_compile((type(law), type(drive), type(plant))):
            start, began = time.perf_counter(), clock()
            _run(X0[lo:hi], scene, settings, law, drive, plant, streams, part)
            wall, cpu = wall + time.perf_counter() - start, cpu + clock() - began
    names = np.array(STATUS)[out.status]
    return {
        "status": names,
        "n_steps": out.steps,
        "qp_infeasible_steps": out.infeasible,
        "min_clearance": out.min_clearance,
        "path_length": out.path_length,
        "control_effort": out.control_effort,
        "final_state": out.final,
        "tail_path": out.tail_path,
        "tail_net": out.tail_net,
        "tail_infeasible": out.tail_infeasible.astype(np.int64),
        "time_to_goal": np.where(names == "reached", out.steps * scenario.dt, np.nan),
        "wall_time_s": wall,
        "cpu_time_s": cpu,
    }


__all__ = ["HAND_OVER", "STATUS", "TAIL_TIME", "rollout_batch", "supports"]
