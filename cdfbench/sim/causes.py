"""A cause for every failed run, from where it ended and how its last seconds went.

In this order (thresholds: ``docs/study.md``, "Failure causes"; decision X3): a **solver
failure** if the solver failed on more than :data:`SLIDING_SHARE` of the last steps; a
**boundary equilibrium** (Reis, Aguiar and Tabuada 2021; barrier controllers, no density)
within :data:`BOUNDARY_CLEARANCE` of an obstacle where the CLF's descent direction and the
barrier's gradient are opposed (cosine below :data:`OPPOSED`); a **trap** of the
controller's density if the gradient ascent of log rho from the last position ends at one
of the density's strict local maxima (its basin) no farther than :data:`TRAP_REACH`;
**sliding along the infeasible set** if more than :data:`SLIDING_SHARE` of the last steps
had an infeasible QP; a **periodic tail** (a limit cycle, chattering) if a timeout moved
along a path more than 1 / PERIODIC_RATIO times its net displacement; **creeping** if a
timeout's net speed over the tail was below :data:`CREEP_SPEED`; else **moving at the
horizon** (a timeout) or **stopped elsewhere** (a stall).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

# a run stopped beside a trap, not on it: QP-CDF's 1,359 planar stalls on field 0 sit 0.112
# from it (its closed loop's equilibrium), the car's 0.02-0.62 (its speed, u projected on
# the heading, vanishes first); so the test is the ascent's basin, bounded by TRAP_REACH
TRAP_REACH = 1.0
TRAP_MATCH = 0.25  # the ascent (steps of 0.05) ends this close to the trap it climbs to
CREEP_SPEED = 0.01  # units/s: net speed over the tail below this is creeping
BOUNDARY_CLEARANCE = 0.05
OPPOSED = -0.9
SLIDING_SHARE = 0.5
PERIODIC_RATIO = 0.1
MOVING = 0.05  # a tail shorter than this did not move
CAUSES = (
    "collision",
    "diverged",
    "solver_failure",
    "boundary_equilibrium",
    "trap",
    "infeasible_sliding",
    "periodic_tail",
    "creeping",
    "moving_at_horizon",
    "stopped_elsewhere",
)


def _boundary_equilibrium(scene, position, P) -> bool:
    design = scene.design()
    target = np.asarray(design.target, dtype=float)
    clearances = [float(ob.clearance(position)) for ob in design.grown_obstacles]
    if not clearances or min(clearances) > BOUNDARY_CLEARANCE:
        return False
    ob = design.grown_obstacles[int(np.argmin(clearances))]
    descent = -2.0 * P @ (position - target)  # -grad V
    barrier = np.asarray(ob.grad_c(position), dtype=float)
    norm = np.linalg.norm(descent) * np.linalg.norm(barrier)
    return bool(norm > 0 and descent @ barrier / norm < OPPOSED)


def failure_causes(scene, runs: pd.DataFrame, controller=None, tail_steps: int = 500) -> list[str]:
    """The cause of each row of ``runs`` (one scene, one controller): "" for a run that
    reached. ``controller``: the design-system controller that ran (its density and P),
    or None. Rows need status, final_x1, final_x2, tail_path, tail_net, tail_infeasible
    (and tail_solver_failures, 0 if absent)."""
    from cdfbench.model.critical_points import ascent_ends, cached_traps

    density = getattr(controller, "density", None)
    P = getattr(controller, "P", None)
    if P is None and density is not None:
        P = density.P
    P = np.asarray(P if P is not None else np.eye(2), dtype=float)
    if P.shape != (2, 2):
        P = np.eye(2)
    rows = list(runs.itertuples(index=False))
    positions = np.array([[r.final_x1, r.final_x2] for r in rows], dtype=float).reshape(-1, 2)
    stopped = np.array([r.status not in ("reached", "collision", "diverged") for r in rows])
    boundary = np.zeros(len(rows), dtype=bool)
    if density is None:  # a barrier controller's equilibrium; a density has none there
        boundary = np.array(
            [bool(s) and _boundary_equilibrium(scene, p, P) for s, p in zip(stopped, positions)]
        )
    trap = np.zeros(len(rows), dtype=bool)
    check = np.flatnonzero(stopped & ~boundary)
    if density is not None and len(check):
        known = cached_traps(density)
        if len(known):
            ends = ascent_ends(density, positions[check])
            to_end = np.linalg.norm(ends[:, None, :] - known[None], axis=2)
            to_start = np.linalg.norm(positions[check][:, None, :] - known[None], axis=2)
            nearest = np.nanargmin(np.where(np.isnan(to_end), np.inf, to_end), axis=1)
            rows_ = np.arange(len(check))
            trap[check] = (to_end[rows_, nearest] < TRAP_MATCH) & (
                to_start[rows_, nearest] < TRAP_REACH
            )
    tail_time = tail_steps * scene.dt
    causes = []
    for i, r in enumerate(rows):
        status = r.status
        # most of the tail, or every step of a stall's stopped window (u = 0 stops it)
        solver_failed = getattr(r, "tail_solver_failures", 0) >= min(
            SLIDING_SHARE * tail_steps, round(scene.stall_time / scene.dt)
        )
        if status == "reached":
            causes.append("")
        elif status in ("collision", "diverged"):
            causes.append(status)
        elif solver_failed:
            causes.append("solver_failure")
        elif boundary[i]:
            causes.append("boundary_equilibrium")
        elif trap[i]:
            causes.append("trap")
        elif r.tail_infeasible > SLIDING_SHARE * tail_steps:
            causes.append("infeasible_sliding")
        elif (
            status == "timeout"
            and r.tail_path > MOVING
            and r.tail_net < PERIODIC_RATIO * r.tail_path
        ):
            causes.append("periodic_tail")
        elif status == "timeout" and r.tail_net < CREEP_SPEED * tail_time:
            causes.append("creeping")
        elif status == "timeout":
            causes.append("moving_at_horizon")
        else:
            causes.append("stopped_elsewhere")
    return causes
