"""Scene classes with moving obstacles (issue 33), seeded, for the planar single integrator.

- **crossing**: ``n_obstacles`` circles cross the line from the start to the goal, each
  up or down at ``speed`` times the robot's speed bound (u_max = 2 along the line), timed
  to cross it when a robot at that bound would pass, give or take a seeded phase of up to
  0.75 s: the crossing-traffic scene of the dynamic-navigation papers.
- **oncoming**: one circle starts before the goal and comes down the line towards the
  starts at ``speed`` times the bound, a little off the axis.
- **crowd**: discs walking straight lines in seeded directions across the way to the goal.

At ``speed`` 0 each is the same scene with its obstacles still where they would cross (the
static reading of the class), so success against speed starts from a static baseline.
Every field is drawn from ``numpy.random.default_rng([seed, index])`` and the speed draws
nothing: every speed level has the same radii, crossing points and times, and starts.
"""

from __future__ import annotations

import numpy as np

from cdfbench.bench.suites.random_obstacles import FIELD_SETTINGS
from cdfbench.exceptions import ScenarioError
from cdfbench.model.motion import ConstantVelocity
from cdfbench.model.moving import Moving
from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SingleIntegrator

GOAL = (10.0, 0.0)
SENSING_MARGIN = 0.5  # as the static classes
ROBOT_SPEED = FIELD_SETTINGS["u_max"]  # the bound of the input along the goal line
MAX_SPEED = 4.0  # times the robot's bound: beyond this no controller can react


def _speed(speed: float) -> float:
    if not (np.isfinite(speed) and 0.0 <= speed <= MAX_SPEED):
        raise ScenarioError(f"speed must be in 0..{MAX_SPEED:g} (times the robot's bound), "
                            f"got {speed}")  # fmt: skip
    return float(speed)


def _scene(name: str, obstacles, rng, n_starts: int) -> Scenario:
    starts = [np.array([0.0, float(y)]) for y in rng.uniform(-0.3, 0.3, n_starts)]
    return Scenario(name=name, system=SingleIntegrator(2), target=GOAL, initial_states=starts,
                    obstacles=obstacles, horizon=30.0, **FIELD_SETTINGS)  # fmt: skip


def crossing(seed: int = 0, *, n_fields: int = 4, n_starts: int = 6, speed: float = 0.5,
             n_obstacles: int = 2) -> list[Scenario]:  # fmt: skip
    """Circles (radius uniform in [0.6, 1.0]) crossing the start-goal line at x uniform in
    [3, 7]; see the module docstring."""
    v = _speed(speed) * ROBOT_SPEED
    if not 1 <= n_obstacles <= 6:
        raise ScenarioError(f"n_obstacles must be in 1..6, got {n_obstacles}")
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        obstacles = []
        for _ in range(n_obstacles):
            x, r = float(rng.uniform(3.0, 7.0)), float(rng.uniform(0.6, 1.0))
            direction = 1.0 if rng.uniform() < 0.5 else -1.0
            when = x / ROBOT_SPEED + float(rng.uniform(-0.75, 0.75))  # it crosses y = 0 then
            shape = Sphere((x, -direction * v * when), r, r + SENSING_MARGIN)
            obstacles.append(Moving(shape, ConstantVelocity([0.0, direction * v])))
        scenes.append(_scene(f"crossing_s{seed}_f{index}_v{speed:g}", obstacles, rng, n_starts))
    return scenes


def oncoming(seed: int = 0, *, n_fields: int = 4, n_starts: int = 6,
             speed: float = 0.5) -> list[Scenario]:  # fmt: skip
    """One circle (radius uniform in [0.6, 1.0]) from x = 8.5, up to 0.3 off the axis,
    coming down the line at ``speed`` times the robot's bound."""
    v = _speed(speed) * ROBOT_SPEED
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        r, y = float(rng.uniform(0.6, 1.0)), float(rng.uniform(-0.3, 0.3))
        obstacle = Moving(Sphere((8.5, y), r, r + SENSING_MARGIN), ConstantVelocity([-v, 0.0]))
        scenes.append(_scene(f"oncoming_s{seed}_f{index}_v{speed:g}", [obstacle], rng, n_starts))
    return scenes


# what a crowd's disc may not cover at t = 0: the goal and the band of the starts
AVOID = [np.array(GOAL), *(np.array([0.0, y]) for y in np.linspace(-0.3, 0.3, 13))]


def _segment_gap(a, b, q) -> float:
    """The distance from q to the segment a -> b."""
    d = b - a
    t = 0.0 if not d.any() else min(max(float((q - a) @ d / (d @ d)), 0.0), 1.0)
    return float(np.linalg.norm(a + t * d - q))


def crowd(seed: int = 0, *, n_fields: int = 4, n_starts: int = 6, speed: float = 0.5,
          n_people: int = 8) -> list[Scenario]:  # fmt: skip
    """A crowd: ``n_people`` discs (radius uniform in [0.35, 0.5]) walking straight lines
    in seeded directions, each at ``speed`` times the robot's bound times a factor uniform
    in [0.7, 1], placed so that each is at a point of [2, 8] x [-2.5, 2.5] when a robot at its
    bound would pass it (give or take 1 s); a disc that would cover a start or the goal at
    t = 0 is drawn again. The discs pass through one another (straight-line motion, not a
    social force)."""
    v = _speed(speed) * ROBOT_SPEED
    if not 1 <= n_people <= 30:
        raise ScenarioError(f"n_people must be in 1..30, got {n_people}")
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        # the starts from a stream of their own: the crowd does not depend on their number
        ys = np.random.default_rng([seed, index, 1]).uniform(-0.3, 0.3, n_starts)
        starts = [np.array([0.0, float(y)]) for y in ys]
        people = []
        while len(people) < n_people:
            point = rng.uniform([2.0, -2.5], [8.0, 2.5])
            r = float(rng.uniform(0.35, 0.5))
            heading = float(rng.uniform(0.0, 2.0 * np.pi))
            direction = np.array([np.cos(heading), np.sin(heading)])
            factor = float(rng.uniform(0.7, 1.0))
            when = point[0] / ROBOT_SPEED + float(rng.uniform(-1.0, 1.0))
            step = v * factor * direction
            centre = point - step * when
            # clear at t = 0, at every speed (the centres of all speeds lie on one segment),
            # of the goal and of the whole band the starts are drawn from (points 0.05
            # apart, 0.03 to spare): every speed and number of starts, the same crowd
            farthest = point - MAX_SPEED * ROBOT_SPEED * factor * direction * when
            if all(_segment_gap(point, farthest, q) > r + 0.03 for q in AVOID):
                shape = Sphere(tuple(centre), r, r + SENSING_MARGIN)
                people.append(Moving(shape, ConstantVelocity(step.tolist())))
        scenes.append(Scenario(name=f"crowd_s{seed}_f{index}_v{speed:g}",
                               system=SingleIntegrator(2), target=GOAL, initial_states=starts,
                               obstacles=people, horizon=30.0, **FIELD_SETTINGS))  # fmt: skip
    return scenes


__all__ = ["MAX_SPEED", "ROBOT_SPEED", "crossing", "crowd", "oncoming"]
