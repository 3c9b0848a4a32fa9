"""The paper's Dubins-car example (Section V-B); start and goal are the suggested ones."""

from __future__ import annotations

import math

from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import DubinsCar


def dubins_scenario(
    *,
    start=(0.0, 0.0, 0.0),
    goal=(10.0, 0.0),
    heading_gain: float = 10.0,
    horizon: float = 20.0,
    dt: float = 0.01,
    goal_tolerance: float = 0.025,
) -> Scenario:
    """Two circles of radius 2 (sensing 2.5) at (3, 1) and (7.5, -1); QP-CDF tracks the LQR."""
    return Scenario(
        name="dubins",
        system=DubinsCar(),
        target=goal,
        initial_states=(start,),
        obstacles=(Sphere((3.0, 1.0), 2.0, 2.5), Sphere((7.5, -1.0), 2.0, 2.5)),
        dt=dt,
        horizon=horizon,
        goal_tolerance=goal_tolerance,
        u_min=-2.0,
        u_max=2.0,
        integrator="euler",
        handover_radius=0.05,
        heading={"k": heading_gain, "omega_max": 10.0, "v_max": 2.0 * math.sqrt(2.0)},
    )


def scenarios() -> list[Scenario]:
    return [dubins_scenario()]
