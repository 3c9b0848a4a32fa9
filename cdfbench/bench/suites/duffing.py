"""The paper's Duffing example (Section V-A), with the authors' code's values."""

from __future__ import annotations

from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import Duffing

INITIAL_STATES = (
    (0.0, 1.5),
    (-1.0, -1.5),
    (0.5, 1.0),
    (-0.5, 2.0),
    (-1.5, -1.5),
    (-1.0, -1.0),
    (-1.5, 0.5),
)


def duffing_scenario(
    *,
    damping: float = 0.1,
    sensing_radius: float = 0.7,
    u_bound: float = 2.0,
    horizon: float = 50.0,
    dt: float = 0.01,
    goal_tolerance: float = 0.005,
    initial_states=INITIAL_STATES,
) -> Scenario:
    """Target (1, 0), obstacle of radius 0.5 at the origin, seven starts, bounds +-2."""
    return Scenario(
        name="duffing",
        system=Duffing(damping),
        target=(1.0, 0.0),
        initial_states=initial_states,
        obstacles=(Sphere((0.0, 0.0), 0.5, sensing_radius),),
        dt=dt,
        horizon=horizon,
        goal_tolerance=goal_tolerance,
        u_min=-u_bound,
        u_max=u_bound,
        integrator="euler",
        handover_radius=0.01,
    )


def scenarios() -> list[Scenario]:
    return [duffing_scenario()]
