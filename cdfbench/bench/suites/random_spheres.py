"""Seeded random fields of spheres for the n-D single integrator: the scaling family.

The goal is (10, 0, ..., 0). The first coordinate of every obstacle centre and start is
drawn as in the planar random fields (:mod:`cdfbench.bench.suites.random_obstacles`); the
other n - 1 are a direction uniform on the sphere times a length uniform in [0,
``AXIS_OFFSET``]: the starts and the obstacles keep near the axis towards the goal, so the
obstacles block the straight way at every n (with the planar fields' spread, two random
directions in many dimensions are nearly orthogonal and the way is rarely blocked). The
share of blocked starts per n is in the report (decision N2). Field ``index`` of dimension
n is drawn from ``default_rng([seed, n, index])``.
"""

from __future__ import annotations

import numpy as np

from cdfbench.bench.suites.random_obstacles import FIELD_SETTINGS, OBSTACLE_BOX, START_BOX
from cdfbench.exceptions import ScenarioError
from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SingleIntegrator

GOAL_X = 10.0
DIMS = range(2, 11)  # the family's dimensions
AXIS_OFFSET = {"start": 0.5, "obstacle": 1.5}  # the largest distance from the axis


def _point(rng, first: tuple[float, float], half_width: float, n: int) -> np.ndarray:
    """First coordinate uniform in ``first``; the rest a uniform direction times a length
    uniform in [0, half_width]."""
    direction = rng.standard_normal(n - 1)
    direction /= np.linalg.norm(direction)
    return np.concatenate([[rng.uniform(*first)], rng.uniform(0.0, half_width) * direction])


def random_sphere_field(rng, n: int, *, n_starts: int = 2, n_obstacles=(3, 6),
                        radius=(0.5, 1.2), sensing_margin: float = 0.5, clear: float = 0.2,
                        max_tries: int = 10_000):  # fmt: skip
    """Spheres kept ``clear`` apart and starts outside every sensing sphere, as in the
    planar ``random_field`` (rings "any")."""
    goal = np.zeros(n)
    goal[0] = GOAL_X
    count = int(rng.integers(n_obstacles[0], n_obstacles[1] + 1))
    spheres: list[Sphere] = []
    for _ in range(max_tries):
        if len(spheres) == count:
            break
        centre = _point(rng, OBSTACLE_BOX[0], AXIS_OFFSET["obstacle"], n)
        r = float(rng.uniform(*radius))
        if np.linalg.norm(centre - goal) <= r + sensing_margin + clear:
            continue
        if any(np.linalg.norm(centre - s.center) <= r + s.radius + clear for s in spheres):
            continue
        spheres.append(Sphere(centre, r, r + sensing_margin))
    else:
        raise ScenarioError(f"could not place {count} spheres in {max_tries} tries")
    starts: list[np.ndarray] = []
    for _ in range(max_tries):
        if len(starts) == n_starts:
            break
        p = _point(rng, START_BOX[0], AXIS_OFFSET["start"], n)
        if all(np.linalg.norm(p - s.center) > s.sensing_radius + clear for s in spheres):
            starts.append(p)
    else:
        raise ScenarioError(f"could not place {n_starts} starts in {max_tries} tries")
    return spheres, starts, goal


def random_spheres(seed: int = 0, *, n: int = 3, n_fields: int = 4, n_starts: int = 2,
                   horizon: float = 30.0) -> list[Scenario]:  # fmt: skip
    """``n_fields`` fields of ``n_starts`` starts for the ``n``-D single integrator."""
    if isinstance(n, bool) or not isinstance(n, int) or n not in DIMS:
        raise ScenarioError(f"random_spheres: n must be an integer in 2..10, got {n!r}")
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, n, index])
        spheres, starts, goal = random_sphere_field(rng, n, n_starts=n_starts)
        scenes.append(
            Scenario(
                name=f"spheres_n{n}_s{seed}_f{index}",
                system=SingleIntegrator(n),
                target=goal,
                initial_states=starts,
                obstacles=spheres,
                horizon=horizon,
                **FIELD_SETTINGS,
            )
        )
    return scenes


__all__ = ["DIMS", "random_sphere_field", "random_spheres"]
