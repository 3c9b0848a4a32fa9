"""Per-run metrics: pure functions of a Trajectory and its Scenario (units in docs/results.md)."""

from __future__ import annotations

import math

import numpy as np

from cdfbench.controllers.base import QPStatus
from cdfbench.model.moving import in_frames
from cdfbench.model.obstacles import path_clearance

# how a run ends (a row's status): every path, one at a time or batched, ends in one of these
OUTCOMES = ("reached", "collision", "stalled", "timeout", "diverged", "error")
# the columns of one run that both paths give (the study's runs, the basin maps, the frames)
RUN_METRICS = (
    "status",
    "time_to_goal",
    "min_clearance",
    "path_length",
    "control_effort",
    "n_steps",
    "final_x1",
    "final_x2",
    "tail_path",
    "tail_net",
    "tail_infeasible",
    "tail_solver_failures",
)
TAIL_TIME = 5.0  # s: the window of the tail statistics (tail_stats)


def _quantiles_us(seconds) -> tuple[float, float, float]:
    if len(seconds) == 0:
        return (math.nan, math.nan, math.nan)
    us = np.asarray(seconds) * 1e6
    return (float(np.median(us)), float(np.percentile(us, 95)), float(np.max(us)))


def _path_clearance(scenario, frames, finite) -> float:
    """The path's clearance from every obstacle, each moving one on the path relative to
    it (:func:`~cdfbench.model.moving.in_frames`)."""
    if not scenario.moving:
        return path_clearance(scenario.obstacles, frames[0][1][finite]) if frames else math.inf
    return float(np.min([path_clearance([ob], x[finite]) for ob, x in frames]))


def trajectory_metrics(traj, scenario) -> dict:
    """Safety, convergence, effort and QP columns of one run's result row.

    Undefined metrics are NaN (time to goal of a run that never reached), never dropped.
    """
    dt = scenario.dt
    positions = traj.x[:, list(scenario.system.position_dims)]
    body = scenario.body_radius  # clearances are from the body's surface
    # each obstacle with the path relative to it (itself and the path when it is static)
    frames = in_frames(scenario.obstacles, traj.x, traj.t)
    clearance = np.full(len(traj.x), np.inf)
    in_sensing = np.zeros(len(traj.x), dtype=bool)
    for ob, x in frames:
        clearance = np.minimum(clearance, ob.clearance(x))
        in_sensing |= (ob.b(x) <= 0) & (ob.c(x) > 0)
    clearance = clearance - body
    u = traj.u
    steps = len(u)
    du = np.diff(u, axis=0) if steps > 1 else np.zeros((0, u.shape[1]))
    infos = traj.infos
    qp_infos = [i for i in infos if i.qp_status is not QPStatus.NO_QP]
    solve_med, solve_p95, solve_max = _quantiles_us([i.solve_time for i in qp_infos])
    build_med, build_p95, _ = _quantiles_us([i.build_time for i in infos])
    relaxations = [i.relaxation for i in infos if i.fallback_used and np.isfinite(i.relaxation)]
    finite = np.all(np.isfinite(positions), axis=1)
    final_distance = float(scenario.distance_to_goal(traj.x[-1]))
    return {
        "status": traj.status,
        "success": traj.status == "reached",
        "collided": traj.status == "collision",
        "min_clearance": _path_clearance(scenario, frames, finite) - body
        if finite.any()
        else math.nan,
        "mean_clearance": float(np.mean(clearance[finite])) if finite.any() else math.nan,
        "time_in_sensing": float(np.sum(in_sensing[:-1]) * dt) if steps else 0.0,
        "time_to_goal": float(traj.t[-1]) if traj.status == "reached" else math.nan,
        "final_distance": final_distance,
        "path_length": float(np.sum(np.linalg.norm(np.diff(positions[finite], axis=0), axis=1))),
        "control_effort": float(np.sum(u**2) * dt),
        "max_abs_u": float(np.max(np.abs(u))) if steps else 0.0,
        "smoothness": float(np.sum(du**2)),
        "n_steps": steps,
        "qp_steps": len(qp_infos),
        "qp_infeasible_steps": sum(i.qp_status is QPStatus.INFEASIBLE for i in infos),
        "solver_failures": sum(i.qp_status is QPStatus.SOLVER_ERROR for i in infos),
        "fallback_steps": sum(i.fallback_used for i in infos),
        "uncontrolled_steps": sum(i.uncontrolled_rows > 0 for i in infos),
        "max_relaxation": float(max(relaxations, default=0.0)),
        "max_violation": float(np.nanmax([i.violation for i in qp_infos] or [math.nan]))
        if any(np.isfinite(i.violation) for i in qp_infos)
        else math.nan,
        "solve_time_median_us": solve_med,
        "solve_time_p95_us": solve_p95,
        "solve_time_max_us": solve_max,
        "build_time_median_us": build_med,
        "build_time_p95_us": build_p95,
        "wall_time_s": float(traj.wall_time),
        "error_msg": traj.message,
    }


def tail_stats(traj, scenario, window: float = 5.0) -> dict:
    """The last ``window`` seconds of a run: ``tail_path`` (path length in the goal
    coordinates), ``tail_net`` (distance between its first and last points) and
    ``tail_infeasible`` (steps whose QP was infeasible). A periodic tail (a limit cycle,
    chattering) has a long path and a short net move; the failure causes read these."""
    steps = max(1, round(window / scenario.dt))
    positions = traj.x[:, list(scenario.system.position_dims)]
    last = len(positions) - 1
    w = min(last, steps)
    tail = positions[last - w :]
    infos = traj.infos[len(traj.infos) - w :] if w else []
    return {
        "tail_path": float(np.sum(np.linalg.norm(np.diff(tail, axis=0), axis=1))),
        "tail_net": float(np.linalg.norm(tail[-1] - tail[0])),
        "tail_infeasible": sum(i.qp_status is QPStatus.INFEASIBLE for i in infos),
        "tail_solver_failures": sum(i.qp_status is QPStatus.SOLVER_ERROR for i in infos),
    }


def run_row(traj, scenario) -> dict:
    """The :data:`RUN_METRICS` of one run on the one-at-a-time path, and its wall time."""
    row = trajectory_metrics(traj, scenario) | tail_stats(traj, scenario, TAIL_TIME)
    final = traj.x[-1][list(scenario.system.position_dims)]
    row |= {"final_x1": float(final[0]), "final_x2": float(final[1])}
    return {k: row[k] for k in RUN_METRICS} | {"wall_time_s": row["wall_time_s"]}


def batch_rows(out: dict, scenario) -> list[dict]:
    """The :data:`RUN_METRICS` of each start of a batch (:func:`cdfbench.sim.batch
    .rollout_batch`'s arrays), computed as :func:`run_row` computes them one at a time.
    The batched laws solve their QPs exactly: no solver fails (``tail_solver_failures``)."""
    final = out["final_state"][:, list(scenario.system.position_dims)[:2]]
    columns = {k: out[k] for k in RUN_METRICS if k in out}
    columns |= {"final_x1": final[:, 0], "final_x2": final[:, 1],
                "tail_solver_failures": np.zeros(len(final), dtype=int)}  # fmt: skip
    return [{k: columns[k][i] for k in RUN_METRICS} for i in range(len(final))]
