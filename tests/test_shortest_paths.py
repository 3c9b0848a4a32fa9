"""Shortest collision-free paths among circles (decision V5) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cdfbench.model.shortest_paths as sp
from cdfbench.model.shortest_paths import SIDES, VisibilityGraph, shortest_path_lengths


def around_one_circle(d: float, r: float) -> float:
    """The exact shortest path between two points at distance d on opposite sides of a
    circle of radius r: two tangents and the arc between their touching points."""
    return 2.0 * math.sqrt(d * d - r * r) + r * (math.pi - 2.0 * math.acos(r / d))


@pytest.mark.parametrize("d, r", [(3.0, 1.0), (1.5, 1.0), (10.0, 0.5)])
def test_around_one_circle_between_the_exact_lengths_of_the_circle_and_its_polygon(d, r):
    length = shortest_path_lengths([(-d, 0.0)], [(0.0, 0.0)], [r], (d, 0.0))[0]
    outer = r / math.cos(math.pi / SIDES)  # the polygon lies inside this circle
    assert around_one_circle(d, r) <= length <= around_one_circle(d, outer) + 1e-12
    assert length > around_one_circle(d, r) + 1e-6  # the polygon is not the circle


def test_a_grazing_path_stays_within_the_larger_circles_bound():
    """A reviewer's case: start and target far off on a line that grazes the circle, where
    the excess over the arc is largest (the wrapped angle grows with the radius)."""
    rng = np.random.default_rng(7)
    outer = 1.0 / math.cos(math.pi / SIDES)
    for _ in range(20):
        d, tilt = rng.uniform(1.05, 20.0), rng.uniform(0.0, math.pi)
        start, goal = np.array([-d, 0.0]), np.array([d * math.cos(tilt), d * math.sin(tilt)])
        length = shortest_path_lengths([start], [(0.0, 0.0)], [1.0], goal)[0]
        exact = {radius: _around(start, goal, radius) for radius in (1.0, outer)}
        assert exact[1.0] - 1e-12 <= length <= exact[outer] + 1e-12


def _around(start, goal, radius: float) -> float:
    """The exact shortest path between two points outside a circle at the origin: straight
    if the segment misses it, else the two tangents and the shorter arc between them."""
    from cdfbench.model.shortest_paths import segment_distances

    if segment_distances(start[None], goal[None], np.zeros((1, 2)))[0, 0] >= radius:
        return float(np.linalg.norm(goal - start))
    a, b = np.linalg.norm(start), np.linalg.norm(goal)
    between = math.acos(np.clip(start @ goal / (a * b), -1.0, 1.0))
    arc = between - math.acos(radius / a) - math.acos(radius / b)
    return math.sqrt(a * a - radius**2) + math.sqrt(b * b - radius**2) + radius * arc


def test_a_free_segment_is_the_straight_line_and_a_margin_grows_the_circles():
    centres, radii = [(0.0, 3.0), (0.0, -3.0)], [1.0, 1.0]  # a wide gap on the line
    length = shortest_path_lengths([(-4.0, 0.0)], centres, radii, (4.0, 0.0))[0]
    assert length == pytest.approx(8.0, abs=1e-12)
    blocked = shortest_path_lengths([(-4.0, 0.0)], [(0.0, 0.0)], [1.0], (4.0, 0.0))[0]
    wider = shortest_path_lengths([(-4.0, 0.0)], [(0.0, 0.0)], [1.0], (4.0, 0.0), margin=0.5)
    assert 8.0 < blocked < wider[0]


def test_a_start_walled_in_has_no_path():
    angles = 2 * np.pi * np.arange(12) / 12
    centres = np.stack([3 * np.cos(angles), 3 * np.sin(angles)], axis=1)  # 12 overlapping
    graph = VisibilityGraph(centres, np.full(12, 1.0), (10.0, 0.0))
    assert np.isinf(graph.lengths([(0.0, 0.0)])[0])
    assert np.isfinite(graph.lengths([(6.0, 0.0)])[0])  # outside the wall: a path


def test_never_shorter_than_a_finer_polygon_and_within_the_bound(rng):
    """On random fields the 32-gons' length stays above that of 256-gons (which are
    closer to the circles) by at most the polygon's bound."""
    for _ in range(5):
        centres = rng.uniform([2.5, -3.5], [7.5, 3.5], size=(5, 2))
        radii = rng.uniform(0.5, 1.0, size=5)
        starts = np.column_stack([np.full(4, -0.5), rng.uniform(-3, 3, size=4)])
        coarse = sp.shortest_path_lengths(starts, centres, radii, (10.0, 0.0))
        sides = sp.SIDES
        try:
            sp.SIDES = 256
            fine = sp.shortest_path_lengths(starts, centres, radii, (10.0, 0.0))
        finally:
            sp.SIDES = sides
        finite = np.isfinite(fine)
        assert np.array_equal(finite, np.isfinite(coarse))
        assert np.all(coarse[finite] >= fine[finite] * (1 - 1e-12))
        assert np.all(coarse[finite] <= fine[finite] / math.cos(math.pi / SIDES))


def test_the_study_scenes_carry_the_path_features():
    """Every start of a random field is solvable; the Duffing's paths are the drift's, not
    the geometry's (NaN); SPL divides by the shortest path, never above 1."""
    from cdfbench.bench.difficulty import path_features
    from cdfbench.bench.suites import suite_scenarios

    field = next(s for s in suite_scenarios("random_obstacles", 0)
                 if s.system.name == "single_integrator")  # fmt: skip
    rows = path_features(field)
    straight = [float(np.linalg.norm(np.asarray(x0) - field.target)) for x0 in field.initial_states]
    assert all(r["solvable"] == 1.0 for r in rows)
    assert all(r["shortest_path"] >= s - 1e-12 for r, s in zip(rows, straight))
    duffing = suite_scenarios("duffing")[0]
    assert all(math.isnan(r["shortest_path"]) for r in path_features(duffing))


def test_the_solvable_sentence_counts_starts_and_gives_success_among_the_solvable():
    import pandas as pd

    from cdfbench.report.solvability import solvable_lines

    runs = pd.DataFrame({
        "scene": ["a", "a", "b", "a", "a", "b"], "start": [0, 1, 0, 0, 1, 0],
        "controller": ["x"] * 3 + ["y"] * 3, "solvable": [1.0, 1.0, 0.0] * 2,
        "success": [True, False, False, True, True, False],
    })  # fmt: skip
    line = solvable_lines(runs)[0]
    assert "2 of 3 starts" in line and "x 50.0%, y 100.0%" in line
    assert "Success among" not in solvable_lines(runs[runs["scene"] == "a"])[0]
    assert solvable_lines(runs.assign(solvable=float("nan"))) == []  # not computed: silent
    as_read = runs.assign(solvable=runs["solvable"].map({1.0: "True", 0.0: "False"}))
    assert solvable_lines(as_read) == solvable_lines(runs)  # True/False text reads the same
    assert "gap 1: 2 of 2; gap 2: 0 of 1" in solvable_lines(
        runs.assign(gap=[1, 1, 2, 1, 1, 2]), ["gap"])[0]  # fmt: skip


def test_the_compiled_visibility_test_equals_numpys_bit_for_bit(rng):
    """Random segments among random circles, zero-length ones, and tangents within a few
    1e-9 of the circle: the compiled test (box pruning included) gives numpy's answers, and
    the graph's visible pairs are numpy's, in np.triu_indices' order."""
    mismatches = total = 0
    for _ in range(120):
        count = int(rng.integers(0, 30))
        centres, radii = rng.uniform(-5, 5, (count, 2)), rng.uniform(0.1, 1.5, count)
        p, q = rng.uniform(-6, 6, (300, 2)), rng.uniform(-6, 6, (300, 2))
        q[:30] = p[:30]
        if count:
            k, angle = rng.integers(0, count, 100), rng.uniform(0, 2 * np.pi, 100)
            normal = np.stack([np.cos(angle), np.sin(angle)], axis=1)
            tangent = normal[:, ::-1] * [-1.0, 1.0]
            scale = 1.0 - 1e-9 * rng.uniform(-2, 2, 100)
            touch = centres[k] + (radii[k] * scale)[:, None] * normal
            p[100:200], q[100:200] = touch - 3 * tangent, touch + 2 * tangent
        fast = sp._clear(p, q, centres, radii)
        mismatches += int(np.sum(fast != sp.clear_numpy(p, q, centres, radii)))
        total += len(p)
    assert mismatches == 0 and total == 36_000
    # far from the origin with tiny circles (the box skip's slack scales with the size),
    # and segments that are not finite (nothing is skipped: numpy's False)
    for scale in (1e3, 1e5):
        centres = rng.uniform(-scale, scale, (6, 2))
        radii = scale * 10 ** rng.uniform(-9, -1, 6)
        p, q = rng.uniform(-scale, scale, (500, 2)), rng.uniform(-scale, scale, (500, 2))
        assert np.array_equal(sp._clear(p, q, centres, radii),
                              sp.clear_numpy(p, q, centres, radii))  # fmt: skip
    p = np.array([[1.0, 0.0], [0.0, 0.0], [np.inf, 0.0], [0.0, np.nan]])
    q = np.array([[np.nan, 0.0], [np.inf, 0.0], [np.inf, 0.0], [0.0, 1.0]])
    with np.errstate(invalid="ignore"):
        expected = sp.clear_numpy(p, q, np.array([[0.5, 5.0]]), np.array([0.1]))
    assert not expected.any()
    assert np.array_equal(sp._clear(p, q, np.array([[0.5, 5.0]]), np.array([0.1])), expected)
    graph = VisibilityGraph(rng.uniform(-8, 8, (12, 2)), np.full(12, 0.7), (10.0, 0.0))
    i, j = np.triu_indices(len(graph.nodes), k=1)
    seen = sp.clear_numpy(graph.nodes[i], graph.nodes[j], graph.centres, graph.radii)
    fast_i, fast_j = sp._visible_pairs(graph.nodes, graph.centres, graph.radii * (1 - sp.TOUCH))
    assert np.array_equal(fast_i, i[seen]) and np.array_equal(fast_j, j[seen])
