"""Scene classes built to provoke the known failures, seeded, for the planar single
integrator (and the car or the bicycle through their heading laws, ``systems=("dubins",)``
or ``("bicycle",)``, facing the goal).

- **head_on**: one circle on the line from start to goal; the starts sit at lateral offsets
  drawn uniformly from -0.5 .. 0.5 radii, never exactly 0.
- **head_on_axis**: the same circles, one start exactly on the axis: the collinear
  boundary-equilibrium probe, a measure-zero set of starts that a controller's symmetry
  decides, reported apart and never pooled into a success rate (decision V2).
- **u_trap**: a U of overlapping circles on an arc, open away from the goal (towards the
  starts: the cup catches a descent) or towards it.
- **corridor**: a wall of overlapping circles across the way with one passage of width
  ``gap`` (the narrow-passage probe).
- **poisson_forest**: circles at the points of a Poisson process of intensity ``intensity``
  (per unit area) over the obstacle box (Karaman and Frazzoli 2012); the starts are drawn
  outside every sensing ring.

Every field is drawn from ``numpy.random.default_rng([seed, index])``.
"""

from __future__ import annotations

import math

import numpy as np

from cdfbench.bench.suites.random_obstacles import FIELD_SETTINGS, HEADING
from cdfbench.exceptions import ScenarioError
from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import DubinsCar, KinematicBicycle, SingleIntegrator

GOAL = (10.0, 0.0)
SENSING_MARGIN = 0.5  # sensing radius minus radius, as in the random fields
OBSTACLE_BOX = ((2.5, 7.5), (-3.5, 3.5))
OPENINGS = ("away", "towards")
WALL = 12.0  # the corridor's wall spans |y| <= WALL
MAX_GAP = 6.0  # a wider passage is no corridor


def _scenario(name, obstacles, starts, system_name, goal=GOAL, horizon=30.0):
    if system_name == "single_integrator":
        system, states, extra = SingleIntegrator(2), [np.asarray(p, float) for p in starts], {}
    elif system_name in ("dubins", "bicycle"):  # facing the goal (the bicycle: wheels straight)
        system = DubinsCar() if system_name == "dubins" else KinematicBicycle()
        states = [
            np.array([p[0], p[1], math.atan2(goal[1] - p[1], goal[0] - p[0])]) for p in starts
        ]
        if system_name == "bicycle":
            states = [np.append(x, 0.0) for x in states]
        extra = {"heading": dict(HEADING)}
    else:
        raise ScenarioError(f"the scene classes have no system '{system_name}'")
    return Scenario(name=f"{name}_{system_name}", system=system, target=goal,
                    initial_states=states, obstacles=obstacles, horizon=horizon,
                    **FIELD_SETTINGS, **extra)  # fmt: skip


def head_on(seed: int = 0, *, n_fields: int = 4, n_starts: int = 6, max_offset: float = 0.5,
            systems=("single_integrator",)) -> list[Scenario]:  # fmt: skip
    """One circle (radius uniform in [0.8, 1.2], centre (5, 0)) between the starts at
    x = 0 and the goal (10, 0); the starts' lateral offsets are uniform in
    [-``max_offset``, ``max_offset``] radii and never 0 (that start is
    :func:`head_on_axis`'s)."""
    if not 0 < max_offset:
        raise ScenarioError(f"max_offset must be > 0, got {max_offset}")
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        r = float(rng.uniform(0.8, 1.2))
        obstacle = Sphere((5.0, 0.0), r, r + SENSING_MARGIN)
        offsets = rng.uniform(-max_offset, max_offset, n_starts)
        offsets[offsets == 0.0] = max_offset / 2  # probability 0: off the axis all the same
        starts = [(0.0, float(f * r)) for f in offsets]
        for system in systems:
            scenes.append(_scenario(f"head_on_s{seed}_f{index}", [obstacle], starts, system))
    return scenes


def head_on_axis(seed: int = 0, *, n_fields: int = 4, n_starts: int = 1,
                 systems=("single_integrator",)) -> list[Scenario]:  # fmt: skip
    """:func:`head_on`'s circles (the same seeds draw the same radii) with one start exactly
    on the line through the centre to the goal: the symmetry-set probe. ``n_starts`` is
    accepted for the suites' common signature; the probe has the one start."""
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        r = float(rng.uniform(0.8, 1.2))
        obstacle = Sphere((5.0, 0.0), r, r + SENSING_MARGIN)
        for system in systems:
            name = f"head_on_axis_s{seed}_f{index}"
            scenes.append(_scenario(name, [obstacle], [(0.0, 0.0)], system))
    return scenes


def u_trap_obstacles(rng, opening: str) -> list[Sphere]:
    """Overlapping circles (radius 0.4) every ~0.5 along an arc of radius uniform in
    [1.6, 2.2] round (5, 0), with a gap of 120 degrees facing the starts (``"away"`` from the
    goal) or the goal (``"towards"``)."""
    if opening not in OPENINGS:
        raise ScenarioError(f"opening must be one of {OPENINGS}, got {opening!r}")
    arc = float(rng.uniform(1.6, 2.2))
    facing = math.pi if opening == "away" else 0.0  # the direction the cup opens to
    half_gap = math.radians(60.0)
    span = 2 * math.pi - 2 * half_gap
    count = max(2, math.ceil(span * arc / 0.5) + 1)
    angles = facing + half_gap + np.linspace(0.0, span, count)
    centre = np.array([5.0, 0.0])
    return [Sphere(centre + arc * np.array([math.cos(a), math.sin(a)]), 0.4, 0.4 + SENSING_MARGIN)
            for a in angles]  # fmt: skip


def u_trap(seed: int = 0, *, n_fields: int = 4, n_starts: int = 5, opening: str = "away",
           systems=("single_integrator",)) -> list[Scenario]:  # fmt: skip
    """A U-shaped trap between the starts (x = 0, |y| <= 1) and the goal."""
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        obstacles = u_trap_obstacles(rng, opening)
        starts = [(0.0, float(y)) for y in rng.uniform(-1.0, 1.0, n_starts)]
        for system in systems:
            name = f"u_trap_{opening}_s{seed}_f{index}"
            scenes.append(_scenario(name, obstacles, starts, system))
    return scenes


def corridor_obstacles(rng, gap: float) -> tuple[list[Sphere], float]:
    """A wall at x = 5 of circles (radius 0.5, centres 0.8 apart, so they overlap) from
    y = -12 to 12, with one passage of width ``gap`` centred at a height uniform in
    [-1.5, 1.5]; returns the circles and the passage's centre height. Round the wall's end
    is at least 2.5 times the straight line from any start (not forbidden, not counted)."""
    if not 0 < gap <= MAX_GAP:
        raise ScenarioError(f"gap must be in (0, {MAX_GAP:g}], got {gap}")
    r, step = 0.5, 0.8
    middle = float(rng.uniform(-1.5, 1.5))
    edge = gap / 2 + r  # the centre of a circle beside the passage
    above = np.arange(middle + edge, WALL + 1e-9, step)
    below = np.arange(middle - edge, -WALL - 1e-9, -step)
    centres = [(5.0, float(y)) for y in np.concatenate([below[::-1], above])]
    return [Sphere(c, r, r + SENSING_MARGIN) for c in centres], middle


def corridor(seed: int = 0, *, n_fields: int = 4, n_starts: int = 5, gap: float = 1.5,
             systems=("single_integrator",)) -> list[Scenario]:  # fmt: skip
    """A wall with one passage of width ``gap`` between the starts (x = 0, |y| <= 2) and the
    goal."""
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        obstacles, _ = corridor_obstacles(rng, gap)
        starts = [(0.0, float(y)) for y in rng.uniform(-2.0, 2.0, n_starts)]
        for system in systems:
            name = f"corridor_w{gap:g}_s{seed}_f{index}"
            scenes.append(_scenario(name, obstacles, starts, system))
    return scenes


def poisson_obstacles(rng, intensity: float, radius=(0.3, 0.6)) -> list[Sphere]:
    """Circles at a Poisson process of ``intensity`` per unit area over the obstacle box
    (their count Poisson(intensity x area), centres uniform), radii uniform in ``radius``.
    A circle whose ring would reach the goal is dropped (a guard: in the default box none
    can)."""
    if not intensity >= 0:
        raise ScenarioError(f"intensity must be >= 0, got {intensity}")
    (x0, x1), (y0, y1) = OBSTACLE_BOX
    count = int(rng.poisson(intensity * (x1 - x0) * (y1 - y0)))
    centres = rng.uniform([x0, y0], [x1, y1], size=(count, 2))
    radii = rng.uniform(*radius, size=count)
    goal = np.array(GOAL)
    return [Sphere(c, float(r), float(r) + SENSING_MARGIN) for c, r in zip(centres, radii)
            if np.linalg.norm(c - goal) > r + SENSING_MARGIN + 0.2]  # fmt: skip


def poisson_forest(seed: int = 0, *, n_fields: int = 4, n_starts: int = 5, intensity: float = 0.2,
                   systems=("single_integrator",)) -> list[Scenario]:  # fmt: skip
    """A Poisson forest of ``intensity`` circles per unit area; starts in x in [-0.5, 0.5],
    |y| <= 3, outside every sensing ring."""
    scenes = []
    for index in range(n_fields):
        rng = np.random.default_rng([seed, index])
        obstacles = poisson_obstacles(rng, intensity)
        starts = []
        for _ in range(10_000):
            if len(starts) == n_starts:
                break
            p = rng.uniform([-0.5, -3.0], [0.5, 3.0])
            if all(np.linalg.norm(p - ob.center) > ob.sensing_radius + 0.2 for ob in obstacles):
                starts.append(p)
        else:
            raise ScenarioError(f"could not place {n_starts} starts in the forest")
        for system in systems:
            name = f"poisson_l{intensity:g}_s{seed}_f{index}"
            scenes.append(_scenario(name, obstacles, starts, system))
    return scenes


def u_trap_towards(seed: int = 0, **options) -> list[Scenario]:
    """:func:`u_trap` open towards the goal (the cup's closed back faces the starts)."""
    return u_trap(seed, opening="towards", **options)


__all__ = ["corridor", "head_on", "head_on_axis", "poisson_forest", "u_trap", "u_trap_towards"]
