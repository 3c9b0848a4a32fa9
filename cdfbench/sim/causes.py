"""A cause for every failed run, from where it ended and how its last seconds went.

Thresholds (decision D in docs/decisions.md, "Failure causes"): a run that stopped or timed
out ends at a **trap** if a strict local maximum of its density lies within
:data:`TRAP_RADIUS` of its last position (density controllers only); at a **boundary
equilibrium** (Reis, Aguiar and Tabuada 2021) if it is within :data:`BOUNDARY_CLEARANCE`
of an obstacle where the CLF's descent direction and the barrier's gradient are opposed
(cosine below :data:`OPPOSED`); **sliding along the infeasible set** if more than
:data:`SLIDING_SHARE` of its last steps had an infeasible QP; a **periodic tail** (a limit
cycle or chattering) if it timed out moving along a path more than 1 / PERIODIC_RATIO
times its net displacement over the tail; else **moving at the horizon** (a timeout) or
**stopped elsewhere** (a stall).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

# measured on random field 0: all 1,359 QP-CDF stalls of 2,000 planar starts stop at one
# point 0.112 from the trap (the closed loop's equilibrium, not the maximum itself); the car
# stops 0.12-0.24 from it (its speed, u projected on the heading, vanishes first)
TRAP_RADIUS = 0.3
BOUNDARY_CLEARANCE = 0.05
OPPOSED = -0.9
SLIDING_SHARE = 0.5
PERIODIC_RATIO = 0.1
MOVING = 0.05  # a tail shorter than this did not move
CAUSES = (
    "collision",
    "diverged",
    "boundary_equilibrium",
    "trap",
    "infeasible_sliding",
    "periodic_tail",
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
    or None. Rows need status, final_x1, final_x2, tail_path, tail_net, tail_infeasible."""
    from cdfbench.model.critical_points import settle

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
    boundary = np.array(
        [bool(s) and _boundary_equilibrium(scene, p, P) for s, p in zip(stopped, positions)]
    )
    trap = np.zeros(len(rows), dtype=bool)
    check = np.flatnonzero(stopped & ~boundary)
    if density is not None and len(check):
        trap[check] = settle(density, positions[check], TRAP_RADIUS)
    causes = []
    for i, r in enumerate(rows):
        status = r.status
        if status == "reached":
            causes.append("")
        elif status in ("collision", "diverged"):
            causes.append(status)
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
        elif status == "timeout":
            causes.append("moving_at_horizon")
        else:
            causes.append("stopped_elsewhere")
    return causes
