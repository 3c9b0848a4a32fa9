"""The scene classes: seeded, the geometry each is named for, and its difficulty features."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cdfbench.bench.difficulty import scene_features, start_features
from cdfbench.bench.suites import SUITES, suite_scenarios
from cdfbench.bench.suites.scene_classes import poisson_obstacles
from cdfbench.exceptions import ScenarioError

CLASSES = ("head_on", "u_trap", "u_trap_towards", "corridor", "poisson_forest")


@pytest.mark.parametrize("name", CLASSES)
def test_seeded_and_registered(name):
    assert name in SUITES
    first = [s.fingerprint() for s in suite_scenarios(name, 3)]
    assert first == [s.fingerprint() for s in suite_scenarios(name, 3)]
    assert first != [s.fingerprint() for s in suite_scenarios(name, 4)]
    for scene in suite_scenarios(name, 3, systems=("single_integrator", "dubins")):
        for x0 in scene.initial_states:  # every start outside every sensing ring
            assert all(ob.b(x0[:2]) > 0 for ob in scene.obstacles), scene.name


def test_head_on_starts_are_off_the_axis_within_half_a_radius_and_all_blocked():
    """Decision V2: no start on the symmetry set; the axis is head_on_axis's probe, on the
    same circles."""
    offsets = []
    probes = suite_scenarios("head_on_axis", 0)
    for scene, probe in zip(suite_scenarios("head_on", 0, n_fields=8), probes, strict=False):
        (ob,) = scene.obstacles
        offsets += [x0[1] / ob.radius for x0 in scene.initial_states]
        assert all(start_features(scene, x0)["line_blocked"] for x0 in scene.initial_states)
        assert probe.obstacles[0].radius == ob.radius  # the same circle
        assert [x0.tolist() for x0 in probe.initial_states] == [[0.0, 0.0]]
    assert 0.0 not in offsets and max(np.abs(offsets)) <= 0.5
    assert min(offsets) < -0.2 and max(offsets) > 0.2  # both sides of the axis


@pytest.mark.parametrize("opening,facing", [("away", -1.0), ("towards", 1.0)])
def test_u_trap_opens_where_it_says(opening, facing):
    for scene in suite_scenarios("u_trap", 0, opening=opening):
        centre = np.array([5.0, 0.0])
        arc = np.linalg.norm(scene.obstacles[0].center - centre)

        def inside(p, obstacles=scene.obstacles):
            return any(ob.c(np.asarray(p)) <= 0 for ob in obstacles)

        assert not inside(centre)  # the cup
        assert not inside(centre + [facing * arc, 0.0])  # the open side
        assert inside(centre - [facing * arc, 0.0])  # the closed side
        centres = np.array([ob.center for ob in scene.obstacles])
        steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
        assert np.all(steps < 2 * scene.obstacles[0].radius)  # neighbours overlap: no holes
        angles = np.arctan2(*(centres - centre)[[0, -1]].T[::-1])
        mouth = np.degrees(np.abs(np.angle(np.exp(1j * (angles[0] - angles[1])))))
        assert mouth == pytest.approx(120.0)  # the gap between the arc's two ends


@pytest.mark.parametrize("gap", [0.8, 1.5])
def test_corridor_passage_has_the_gap_width(gap):
    for scene in suite_scenarios("corridor", 1, gap=gap):
        ys = sorted(ob.center[1] for ob in scene.obstacles)
        assert ys[0] < -11 and ys[-1] > 11  # the wall spans the way, not just the starts
        widths = np.diff(ys) - 2 * scene.obstacles[0].radius
        assert widths.max() == pytest.approx(gap)  # the passage
        assert np.all(np.sort(widths)[:-1] < 0)  # every other pair overlaps: a wall
        # a straight line through the passage crosses exactly that pair: the narrowest gap
        passage = ys[int(np.argmax(widths))] + gap / 2 + scene.obstacles[0].radius
        level = replace(scene, target=(10.0, passage), initial_states=((0.0, passage),))
        features = start_features(level, level.initial_states[0])
        assert features["narrowest_gap"] == pytest.approx(gap)
        assert not features["line_blocked"]


def test_poisson_forest_count_follows_the_intensity():
    counts = [len(poisson_obstacles(np.random.default_rng([s, 0]), 0.3)) for s in range(300)]
    area = 5.0 * 7.0
    assert np.mean(counts) == pytest.approx(0.3 * area, rel=0.08)
    assert 0.8 < np.var(counts) / np.mean(counts) < 1.2  # Poisson: variance = mean
    assert len(poisson_obstacles(np.random.default_rng(0), 0.0)) == 0
    with pytest.raises(ScenarioError, match="intensity"):
        poisson_obstacles(np.random.default_rng(0), -1.0)
    dense = suite_scenarios("poisson_forest", 0, intensity=0.4)
    sparse = suite_scenarios("poisson_forest", 0, intensity=0.1)
    assert np.mean([scene_features(s)["area_covered"] for s in dense]) > np.mean(
        [scene_features(s)["area_covered"] for s in sparse]
    )


def test_bad_class_options_say_so():
    with pytest.raises(ScenarioError, match="opening"):
        suite_scenarios("u_trap", 0, opening="sideways")
    with pytest.raises(ScenarioError, match="gap"):
        suite_scenarios("corridor", 0, gap=0.0)
    with pytest.raises(ScenarioError, match="gap"):
        suite_scenarios("corridor", 0, gap=9.0)  # no wall left on one side
