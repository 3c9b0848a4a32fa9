"""Built-in suites: the paper's values, and random fields that a seed fixes."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench.bench.suites import suite_scenarios
from cdfbench.bench.suites.random_obstacles import GOAL, random_field, random_scenarios


def test_paper_suites():
    (duffing,) = suite_scenarios("duffing")
    assert len(duffing.initial_states) == 7 and duffing.obstacles[0].radius == 0.5
    assert duffing.obstacles[0].sensing_radius == 0.7 and np.all(duffing.u_max == 2.0)
    (car,) = suite_scenarios("dubins")
    assert [ob.center.tolist() for ob in car.obstacles] == [[3.0, 1.0], [7.5, -1.0]]
    assert car.heading["k"] == 10.0


def test_same_seed_same_fields_and_known_values():
    a = random_scenarios(7, n_fields=2)
    b = random_scenarios(7, n_fields=2)
    for sa, sb in zip(a, b):
        assert sa.fingerprint() == sb.fingerprint()
    c = random_scenarios(8, n_fields=2)
    assert a[0].fingerprint() != c[0].fingerprint()
    # PCG64 is stable across platforms: the first field of seed 0 is fixed
    first = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    assert first.obstacles[0].center == pytest.approx([3.84893, -3.21319], abs=1e-5)


@pytest.mark.parametrize("overlap", [False, True])
def test_starts_and_goal_are_clear(overlap):
    for index in range(20):
        obstacles, starts = random_field(
            np.random.default_rng([3, index]), overlap=overlap, n_starts=3
        )
        for ob in obstacles:
            assert np.linalg.norm(np.array(GOAL) - ob.center) > ob.sensing_radius
            for p in starts:
                assert np.linalg.norm(p - ob.center) > ob.sensing_radius
        if not overlap:
            for i, a in enumerate(obstacles):
                for b in obstacles[:i]:
                    assert np.linalg.norm(a.center - b.center) > a.radius + b.radius


def test_overlap_option_produces_overlaps():
    overlaps = 0
    for index in range(40):
        obstacles, _ = random_field(np.random.default_rng([5, index]), overlap=True)
        overlaps += any(
            np.linalg.norm(a.center - b.center) < a.radius + b.radius
            for i, a in enumerate(obstacles)
            for b in obstacles[:i]
        )
    assert overlaps > 0


def test_car_fields_share_the_obstacles_and_face_the_goal_or_not():
    si, car, turned = random_scenarios(0, n_fields=1, n_starts=50)
    assert turned.name == "random_s0_f0_dubins_random_heading"
    for scenario in (car, turned):
        assert [o.spec() for o in si.obstacles] == [o.spec() for o in scenario.obstacles]
    for p, x, y in zip(si.initial_states, car.initial_states, turned.initial_states):
        assert np.allclose(p, x[:2]) and np.allclose(p, y[:2])
        assert np.isclose(x[2], np.arctan2(GOAL[1] - p[1], GOAL[0] - p[0]))
    headings = np.array([y[2] for y in turned.initial_states])
    assert np.all(np.abs(headings) <= np.pi) and np.ptp(headings) > 5.0  # all round
    again = random_scenarios(0, n_fields=1, n_starts=50)[2]
    assert [x.tolist() for x in again.initial_states] == [y.tolist() for y in turned.initial_states]


def test_suites_and_files_build_the_same_controllers():
    """No suite overrides a controller default, so a scene in scenario-file form gets
    exactly the controllers (and hand-over) the suite's runs get."""
    from cdfbench import make_controller
    from cdfbench.bench.scenario_files import parse_scenario
    from cdfbench.bench.suites import SUITES, suite_scenarios
    from cdfbench.controllers import is_applicable
    from cdfbench.controllers.registry import CONTROLLERS

    for suite in SUITES:
        scenario = suite_scenarios(suite, 0)[0]
        assert scenario.controllers == {}, suite
        spec = {"schema_version": 1, **scenario.spec()}
        spec.pop("controllers")
        for ob in spec["obstacles"]:
            ob.pop("dims")
        loaded = parse_scenario(spec, suite)
        for name in CONTROLLERS:
            if not is_applicable(name, scenario):
                continue
            solver = "piqp" if CONTROLLERS[name].uses_qp else None
            built = [make_controller(name, s, solver=solver) for s in (scenario, loaded)]
            for controller, s in zip(built, (scenario, loaded)):
                controller.reset(s.at(0.0) if s.moving else s)  # as the rollout gives it
            assert built[0].params() == built[1].params(), (suite, name)


def test_disjoint_rings_keep_every_pair_of_sensing_discs_apart():
    import itertools

    import numpy as np

    from cdfbench.bench.difficulty import scene_features
    from cdfbench.bench.suites.random_obstacles import random_scenarios
    from cdfbench.exceptions import ScenarioError

    scenes = random_scenarios(7, n_fields=20, systems=("single_integrator",), rings="disjoint")
    for scene in scenes:
        assert scene.name.endswith("_disjoint_rings")
        assert 2 <= len(scene.obstacles) <= 4
        for a, b in itertools.combinations(scene.obstacles, 2):
            assert np.linalg.norm(a.center - b.center) > a.sensing_radius + b.sensing_radius + 0.2
        assert scene_features(scene)["ring_overlaps"] == 0
    overlapping = random_scenarios(7, n_fields=20, systems=("single_integrator",))
    assert sum(scene_features(s)["ring_overlaps"] for s in overlapping) > 0
    import pytest

    with pytest.raises(ScenarioError, match="rings must be one of"):
        random_scenarios(7, n_fields=1, rings="apart")
