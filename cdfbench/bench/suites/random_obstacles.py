"""Seeded random fields of circular obstacles for the 2-D single integrator and the car.

A field is drawn from ``numpy.random.default_rng([seed, index])`` (PCG64), so the same seed
gives the same fields on every machine and numpy version that keeps PCG64's stream.
"""

from __future__ import annotations

import math

import numpy as np

from cdfbench.exceptions import ScenarioError
from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SYSTEMS

GOAL = (10.0, 0.0)
RINGS = ("any", "disjoint")
START_BOX = ((-0.5, 0.5), (-3.0, 3.0))  # x1, x2 ranges of the starts
OBSTACLE_BOX = ((2.5, 7.5), (-3.5, 3.5))  # x1, x2 ranges of the obstacle centres
# the settings every generated field shares (these fields, the scene classes, the n-D family)
FIELD_SETTINGS = {"dt": 0.01, "goal_tolerance": 0.025, "u_min": -2.0, "u_max": 2.0,
                  "handover_radius": 0.05}  # fmt: skip
HEADING = {"k": 10.0, "omega_max": 10.0, "v_max": 2 * math.sqrt(2)}  # the car's heading law


def random_field(
    rng: np.random.Generator,
    *,
    n_obstacles: tuple[int, int] | None = None,
    radius: tuple[float, float] = (0.5, 1.2),
    sensing_margin: float = 0.5,
    overlap: bool = False,
    clear: float = 0.2,
    n_starts: int = 2,
    max_tries: int = 10_000,
    rings: str = "any",
):
    """Obstacles (circles) and starts; starts and goal lie outside every sensing ring.

    Args:
        n_obstacles: inclusive range of the number of circles (default 3-6; with disjoint
            rings 2-4, what fits in the obstacle box).
        radius: range of the radii.
        sensing_margin: sensing radius minus radius.
        overlap: allow circles to overlap (else they keep ``clear`` apart).
        rings: "any", or "disjoint": the sensing rings keep ``clear`` apart too (where two
            rings overlap, rho can have a trap; ``docs/study.md``).
        clear: extra distance the start and goal keep from every sensing ring.
        n_starts: starts per field.
    """
    if rings not in RINGS:
        raise ScenarioError(f"rings must be one of {RINGS}, got {rings!r}")
    if n_obstacles is None:  # six disjoint rings do not fit in the obstacle box
        n_obstacles = (3, 6) if rings == "any" else (2, 4)
    goal = np.array(GOAL)
    count = int(rng.integers(n_obstacles[0], n_obstacles[1] + 1))
    obstacles: list[Sphere] = []
    for _ in range(max_tries):
        if len(obstacles) == count:
            break
        centre = np.array([rng.uniform(*OBSTACLE_BOX[0]), rng.uniform(*OBSTACLE_BOX[1])])
        r = float(rng.uniform(*radius))
        if np.linalg.norm(centre - goal) <= r + sensing_margin + clear:
            continue
        if not overlap and any(
            np.linalg.norm(centre - ob.center) <= r + ob.radius + clear for ob in obstacles
        ):
            continue
        if rings == "disjoint" and any(
            np.linalg.norm(centre - ob.center) <= r + sensing_margin + ob.sensing_radius + clear
            for ob in obstacles
        ):
            continue
        obstacles.append(Sphere(centre, r, r + sensing_margin))
    else:
        raise ScenarioError(f"could not place {count} obstacles in {max_tries} tries")
    starts = []
    for _ in range(max_tries):
        if len(starts) == n_starts:
            break
        p = np.array([rng.uniform(*START_BOX[0]), rng.uniform(*START_BOX[1])])
        if all(np.linalg.norm(p - ob.center) > ob.sensing_radius + clear for ob in obstacles):
            starts.append(p)
    else:
        raise ScenarioError(f"could not place {n_starts} starts in {max_tries} tries")
    return obstacles, starts


# the suite's own readings of a system: the car from random headings
VARIANTS = {"dubins_random_heading": ("dubins", "random")}


def field_system(name: str):
    """The system a row ``name`` of these fields runs, and how its starts are headed: any
    registered system whose position is planar (a new one needs no edit here)."""
    base, headings = VARIANTS.get(name, (name, None))
    if base not in SYSTEMS:
        known = ", ".join([*SYSTEMS, *VARIANTS])
        raise ScenarioError(f"random_obstacles has no system '{name}' (known: {known})")
    system = SYSTEMS[base]()
    if len(system.position_dims) != 2:
        raise ScenarioError(f"random_obstacles needs a planar position; {name} has "
                            f"{len(system.position_dims)} position coordinates")  # fmt: skip
    return system, headings or system.field_headings


def random_scenarios(
    seed: int,
    *,
    n_fields: int = 4,
    n_starts: int = 2,
    systems=("single_integrator", "dubins", "dubins_random_heading"),
    overlap: bool = False,
    horizon: float = 30.0,
    rings: str = "any",
) -> list[Scenario]:
    """``n_fields`` fields of ``n_starts`` starts, each for every system in ``systems``.

    "dubins" starts the car facing the goal, "dubins_random_heading" from the same
    positions at headings drawn uniformly from [-pi, pi) by ``default_rng([seed, index, 1])``
    (the facing start hides the heading law's behaviour when u points behind the car);
    "bicycle" starts the kinematic bicycle at those random headings, wheels straight.
    """
    scenarios = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        obstacles, starts = random_field(rng, n_starts=n_starts, overlap=overlap, rings=rings)
        for system_name in systems:
            system, headings_from = field_system(system_name)
            if headings_from == "random":
                headings = np.random.default_rng([seed, index, 1]).uniform(
                    -math.pi, math.pi, len(starts)
                )
            else:
                headings = [math.atan2(GOAL[1] - p[1], GOAL[0] - p[0]) for p in starts]
            states = [system.field_state(p, h) for p, h in zip(starts, headings)]
            extra = {"heading": dict(HEADING)} if system.planar_model is not None else {}
            field = obstacles
            if system.position_dims != (0, 1):  # circles on the position, not the state
                field = [
                    Sphere(ob.center, ob.radius, ob.sensing_radius, system.position_dims)
                    for ob in obstacles
                ]
            scenarios.append(
                Scenario(
                    name=f"random_s{seed}_f{index}_{system_name}"
                    + ("_disjoint_rings" if rings == "disjoint" else ""),
                    system=system,
                    initial_states=states,
                    obstacles=field,
                    horizon=horizon,
                    **FIELD_SETTINGS,
                    target=system.field_target(GOAL),
                    **extra,
                )
            )
    return scenarios


def scenarios(seed: int = 0, **options) -> list[Scenario]:
    return random_scenarios(seed, **options)
