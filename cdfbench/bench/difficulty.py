"""How hard a scene and a start are: features the study sets outcomes against.

Scene features: the obstacle count, the fraction of the scene's box the obstacles cover, and
how many pairs of sensing regions overlap (where two rings overlap, rho can have a local
maximum; see the diagnosis issue). Start features: whether the straight segment from the
start to the target is blocked, whether it crosses a place where two sensing regions
overlap, the narrowest gap between two obstacles it passes between, and the shortest
collision-free path of a point to the target with whether there is one
(:mod:`cdfbench.model.shortest_paths`; planar scenes among circles, NaN elsewhere). Circles
and spheres are exact; other shapes give NaN where a feature needs a radius. Definitions in
``docs/results.md``.
"""

from __future__ import annotations

import math

import numpy as np

from cdfbench.model.obstacles import Sphere
from cdfbench.model.shortest_paths import VisibilityGraph
from cdfbench.model.systems import Duffing

FEATURES = ("n_obstacles", "area_covered", "ring_overlaps", "line_blocked", "line_ring_overlap",
            "narrowest_gap", "shortest_path", "solvable")  # fmt: skip
AREA_GRID = 200  # points per axis of the grid that measures the covered area
LINE_SAMPLES = 400  # points along the start-goal segment


def _plane(x, scenario) -> np.ndarray:
    return np.asarray(x, dtype=float)[..., list(scenario.system.position_dims)]


def _box(scenario) -> tuple[np.ndarray, np.ndarray]:
    """The smallest box holding the target, the starts and every sensing region."""
    points = [np.asarray(scenario.target_position, dtype=float)]
    points += [_plane(x0, scenario) for x0 in scenario.initial_states]
    for ob in scenario.obstacles:
        reach = getattr(ob, "sensing_radius", None)
        if reach is None:
            reach = float(np.max(getattr(ob, "sensing_axes", [0.0])))
        c = np.asarray(ob.center, dtype=float)
        points += [c - reach, c + reach]
    points = np.array(points)
    return points.min(axis=0), points.max(axis=0)


def _crosses(p0, p1, q0, q1) -> bool:
    """Whether the planar segments p0-p1 and q0-q1 cross (proper or touching)."""

    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q0, q1, p0), orient(q0, q1, p1)
    d3, d4 = orient(p0, p1, q0), orient(p0, p1, q1)
    return d1 * d2 <= 0.0 and d3 * d4 <= 0.0


def scene_features(scenario) -> dict:
    """n_obstacles, area_covered (fraction of the box of :func:`_box`; planar scenes),
    ring_overlaps (pairs of sensing spheres that intersect); moving obstacles where they
    are at t = 0."""
    scenario = scenario.at(0.0) if scenario.moving else scenario
    obstacles = scenario.grown_obstacles
    spheres = all(isinstance(ob, Sphere) for ob in obstacles)
    overlaps = math.nan
    if spheres:
        overlaps = sum(
            bool(np.linalg.norm(a.center - b.center) < a.sensing_radius + b.sensing_radius)
            for i, a in enumerate(obstacles)
            for b in obstacles[i + 1 :]
        )
    covered = math.nan
    lo, hi = _box(scenario)
    if lo.size == 2:
        xs = np.linspace(lo[0], hi[0], AREA_GRID)
        ys = np.linspace(lo[1], hi[1], AREA_GRID)
        grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        inside = np.zeros(len(grid), dtype=bool)
        for ob in obstacles:
            inside |= np.asarray(ob.c(grid)) <= 0.0
        covered = float(inside.mean())
    return {"n_obstacles": len(obstacles), "area_covered": covered, "ring_overlaps": overlaps}


def start_features(scenario, x0) -> dict:
    """line_blocked, line_ring_overlap and narrowest_gap (NaN when the segment passes
    between no pair of obstacles) of the straight segment from ``x0`` to the target."""
    obstacles = scenario.grown_obstacles
    start = _plane(x0, scenario)
    goal = np.asarray(scenario.target_position, dtype=float)
    blocked = any(ob.segment_hits(start, goal) for ob in obstacles)
    line = start + np.linspace(0.0, 1.0, LINE_SAMPLES)[:, None] * (goal - start)
    rings = np.zeros(LINE_SAMPLES, dtype=int)
    for ob in obstacles:
        rings += np.asarray(ob.b(line)) <= 0.0
    gap = math.nan
    if start.size == 2 and all(isinstance(ob, Sphere) for ob in obstacles):
        gaps = [
            np.linalg.norm(a.center - b.center) - a.radius - b.radius
            for i, a in enumerate(obstacles)
            for b in obstacles[i + 1 :]
            if _crosses(start, goal, a.center, b.center)
        ]
        gap = float(max(min(gaps), 0.0)) if gaps else math.nan
    return {
        "line_blocked": bool(blocked),
        "line_ring_overlap": bool(np.any(rings >= 2)),
        "narrowest_gap": gap,
    }


def path_features(scenario) -> list[dict]:
    """shortest_path (the length of the shortest collision-free path of a point from each
    start to the target among the grown circles) and solvable (1.0 where one exists, 0.0
    where none: a float, so a column with NaN reads back as one type), per start; NaN for
    both where the geometry does not decide the path: a system with drift (the Duffing
    oscillator: its circles lie in the state space), more than two position coordinates,
    or an obstacle that is not a circle (decision V5)."""
    obstacles = scenario.grown_obstacles
    starts = _plane(np.asarray(scenario.initial_states, dtype=float), scenario)
    planar = starts.shape[-1] == 2 and not isinstance(scenario.system, Duffing)
    if not planar or not all(isinstance(ob, Sphere) for ob in obstacles):
        return [{"shortest_path": math.nan, "solvable": math.nan} for _ in starts]
    centres = [ob.center for ob in obstacles]
    graph = VisibilityGraph(centres, [ob.radius for ob in obstacles], scenario.target_position)
    return [
        {"shortest_path": float(length), "solvable": float(np.isfinite(length))}
        for length in graph.lengths(starts)
    ]
