"""Moving obstacles (issue 33): the motions, the exact collision test under relative motion
(checked against dense sampling), scenario files, and the one-at-a-time rollout."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench.bench.scenario_files import parse_scenario
from cdfbench.controllers import make_controller
from cdfbench.exceptions import ScenarioError
from cdfbench.model.motion import ConstantVelocity, Sinusoid, Waypoints, motion_from_spec
from cdfbench.model.moving import Moving, in_frames, segment_clearance_at, shifted
from cdfbench.model.obstacles import Ellipse, Sphere, path_clearance
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SingleIntegrator
from cdfbench.sim.batch import supports
from cdfbench.sim.metrics import trajectory_metrics
from cdfbench.sim.rollout import rollout

MOTIONS = [
    ConstantVelocity([0.3, -0.7]),
    Waypoints([0.0, 1.0, 2.5], [[0.0, 0.0], [1.0, 0.5], [1.0, -1.0]]),
    Sinusoid([0.8, 0.2], omega=2.0, phase=0.4),
]


@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: m.kind)
def test_a_motion_starts_at_its_centre_and_its_velocity_is_its_offsets_rate(motion):
    assert np.array_equal(motion.offset(0.0), np.zeros(2))
    h = 1e-6
    for t in (0.3, 0.7, 1.7, 3.0):
        rate = (motion.offset(t + h) - motion.offset(t - h)) / (2 * h)
        np.testing.assert_allclose(motion.velocity(t), rate, atol=1e-6)
    speeds = [np.linalg.norm(motion.velocity(t)) for t in np.linspace(0, 4, 4001)]
    assert max(speeds) <= motion.top_speed() + 1e-9
    assert max(speeds) >= motion.top_speed() * 0.999
    assert motion_from_spec(motion.spec(), 2).spec() == motion.spec()  # the file form


@pytest.mark.parametrize(
    "spec,message",
    [
        ({"kind": "constant_velocity", "velocity": [float("nan"), 0.0]}, "finite"),
        ({"kind": "constant_velocity", "velocity": [1.0]}, "2 finite numbers"),
        ({"kind": "constant_velocity", "velocity": "fast"}, "2 finite numbers"),
        ({"kind": "teleport"}, "kind must be one of"),
        ({"kind": "sinusoid", "amplitude": [1.0, 0.0], "omega": 0.0}, "omega must be"),
        ({"kind": "sinusoid", "amplitude": [1.0, 0.0], "omega": 1.0, "speed": 2}, "unknown"),
        ({"kind": "waypoints", "times": [0.0, 1.0]}, "needs points"),
        ({"kind": "waypoints", "times": [0.0, 0.0], "points": [[0, 0], [1, 1]]}, "increase"),
        ({"kind": "waypoints", "times": [0.0, 1.0], "points": [[1, 0], [1, 1]]}, "zero"),
        ({"kind": "waypoints", "times": [0.0, 1.0], "points": [[0, 0]]}, "a point per time"),
        ("fast", "a table"),
        ({"kind": "constant_velocity", "velocity": ["1", "0"]}, "2 finite numbers"),
        ({"kind": "sinusoid", "amplitude": [1.0, 0.0], "omega": True}, "must be a number"),
    ],
)
def test_a_bad_motion_is_refused_with_one_message(spec, message):
    with pytest.raises(ScenarioError, match=message):
        motion_from_spec(spec, 2)


def _dense(obstacle: Moving, x0, x1, t0, t1, n=20001):
    """The same minimum by brute force: the robot and the obstacle posed at n instants of
    the step (its centre linear over the step), each pose's own clearance. A pose's
    clearance is the t = 0 shape's at the robot's position less the centre's offset (a
    translation; checked on a few poses through :func:`shifted`)."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    c0, c1 = obstacle.motion.offset(t0), obstacle.motion.offset(t1)
    robot, offset = x0 + s * (x1 - x0), c0 + s * (c1 - c0)
    clearances = obstacle.shape.clearance(robot - offset)
    for i in (0, n // 3, n - 1):
        posed = shifted(obstacle.shape, offset[i])
        assert float(posed.clearance(robot[i])) == pytest.approx(clearances[i], abs=1e-12)
    return float(np.min(clearances))


@pytest.mark.parametrize("shape", [Sphere([1.0, 0.5], 0.4, 0.8),
                                   Ellipse([1.0, 0.5], [0.6, 0.25], 0.5, sensing_margin=0.3)],
                         ids=["circle", "ellipse"])  # fmt: skip
def test_the_moving_collision_test_is_exact_against_dense_sampling(shape):
    """Over a step the robot and a constant-velocity obstacle both move; the clearance of
    the relative segment equals the dense minimum over the step's instants (to the grid's
    resolution), where testing the end poses alone would miss the pass through."""
    rng = np.random.default_rng(3)
    missed_by_samples = 0
    for _ in range(25):
        x0, x1 = rng.uniform(-1.0, 3.0, 2), rng.uniform(-1.0, 3.0, 2)
        moving = Moving(shape, ConstantVelocity(rng.uniform(-3.0, 3.0, 2)))
        t0, t1 = 0.4, 0.9
        exact = moving.moving_segment_clearance(x0, x1, t0, t1)
        dense = _dense(moving, x0, x1, t0, t1)
        assert exact <= dense + 1e-9
        assert exact >= dense - 1e-3  # the grid's spacing times the relative speed
        ends = min(float(moving.at(t0).clearance(x0)), float(moving.at(t1).clearance(x1)))
        missed_by_samples += exact < 0 < ends
    assert missed_by_samples >= 1  # cases where only the exact test sees the collision


def _crossing(velocity=(0.0, 1.0), dt=0.01, start=(5.0, -3.0), horizon=30.0):
    obstacle = Moving(Sphere(list(start), 0.6, 1.2), ConstantVelocity(list(velocity)))
    return Scenario(name="crossing", system=SingleIntegrator(2), target=np.array([10.0, 0.0]),
                    initial_states=(np.zeros(2),), obstacles=(obstacle,), dt=dt,
                    horizon=horizon)  # fmt: skip


def test_an_obstacle_that_crosses_the_path_between_samples_is_a_collision():
    """The nominal drives straight at 2 units/s; a fast obstacle crosses its line where it
    passes. At a coarse step neither sample is inside it; the relative segment is."""
    scene = _crossing(velocity=(0.0, 12.0), dt=0.25, start=(5.25, -31.5))
    traj = rollout(scene, make_controller("nominal", scene), scene.initial_states[0])
    assert traj.status == "collision"
    last = len(traj.t) - 1
    moving = scene.obstacles[0]
    inside = [float(moving.at(traj.t[k]).clearance(traj.x[k])) for k in (last - 1, last)]
    assert min(inside) > 0  # the samples alone are clear
    assert trajectory_metrics(traj, scene)["min_clearance"] < 0


def test_the_clearance_metric_is_relative_to_each_obstacle():
    scene = _crossing()
    traj = rollout(scene, make_controller("nominal", scene), scene.initial_states[0])
    ((shape, relative),) = in_frames(scene.obstacles, traj.x, traj.t)
    expected = path_clearance([shape], relative)
    assert trajectory_metrics(traj, scene)["min_clearance"] == pytest.approx(expected)
    # the static reading (the obstacle where it starts) differs: the metric moves with it
    assert expected != pytest.approx(path_clearance([scene.obstacles[0].shape], traj.x))


def test_each_controller_step_sees_the_obstacles_where_they_are_then():
    """The frozen reading: a controller that knows no motion is reset on the scene at t = 0
    and follows it at each step's time, so the centre it avoids is the obstacle's then."""
    scene = _crossing(velocity=(0.0, 0.5))
    controller = make_controller("clf_cbf_qp", scene, "cbf_exact")
    seen = []
    follow = controller.follow

    def recording(scenario):
        follow(scenario)
        seen.append(controller._law.obs[0, :2].copy())  # the compiled rows' centre

    controller.follow = recording
    traj = rollout(scene, controller, scene.initial_states[0])
    steps = len(traj.t) - 1
    assert len(seen) == steps  # one per control step
    for k in (0, steps // 2, steps - 1):
        np.testing.assert_allclose(seen[k], [5.0, -3.0 + 0.5 * k * scene.dt])


FOLLOWERS = [("qp_cdf", "cdf_exact"), ("qp_cdf", "piqp"), ("qp_cdf_tv", "cdf_exact"),
             ("clf_cbf_qp", "cbf_exact"), ("clf_cbf_qp", "piqp"), ("clf_cbf_qp_tv", "cbf_exact"),
             ("clf_cbf_qp_rotated", "cbf_exact"), ("clf_cbf_qp_rotated", "piqp"),
             ("grad_rho", None), ("grad_rho_tv", None), ("apf", None),
             ("nominal", None)]  # fmt: skip


@pytest.mark.parametrize("name,solver", FOLLOWERS)
def test_following_the_obstacles_in_place_gives_the_controls_of_a_reset(name, solver):
    """``follow`` moves a law's packed circles in place instead of resetting: the controls
    it gives must be a fresh reset's, at the snapshot's time, over several steps."""
    scene = _crossing(velocity=(0.3, 0.6))
    moved = make_controller(name, scene, solver)
    moved.reset(scene.at(0.0))
    rng = np.random.default_rng(7)
    for t in (0.4, 1.3, 2.2, 3.1):
        snapshot = scene.at(t)
        moved.follow(snapshot)
        fresh = make_controller(name, scene, solver)
        fresh.reset(snapshot)
        for x in rng.uniform([1.0, -2.0], [6.0, 2.0], (5, 2)):
            if any(ob.c(x) <= 0 for ob in snapshot.grown_obstacles):
                continue
            np.testing.assert_allclose(moved.control(t, x)[0], fresh.control(t, x)[0],
                                       rtol=1e-9, atol=1e-9)  # fmt: skip


def test_moving_scenes_run_one_start_at_a_time():
    scene = _crossing()
    assert not supports(scene)
    assert supports(scene.at(0.0))


def test_scenario_files_carry_a_motion_and_refuse_a_bad_one():
    data = {
        "schema_version": 1,
        "name": "m",
        "system": {"name": "single_integrator", "n": 2},
        "target": [5.0, 0.0],
        "initial_states": [[0.0, 0.0]],
        "obstacles": [{"shape": "circle", "center": [2.5, 0.3], "radius": 0.5,
                       "sensing_radius": 0.8,
                       "motion": {"kind": "constant_velocity", "velocity": [0.0, -0.2]}}],
    }  # fmt: skip
    scene = parse_scenario(data)
    assert scene.moving and scene.obstacles[0].motion.spec()["velocity"] == [0.0, -0.2]
    # the file form of the obstacle (its spec but the coordinates) reads back the same
    data["obstacles"] = [{k: v for k, v in scene.obstacles[0].spec().items() if k != "dims"}]
    assert parse_scenario(data).obstacles[0].spec() == scene.obstacles[0].spec()
    data["obstacles"][0]["motion"]["velocity"] = [float("inf"), 0.0]
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.motion velocity must be 2 finite"):
        parse_scenario(data)


@pytest.mark.parametrize("suite", ["crossing", "oncoming", "crowd"])
def test_a_dynamic_class_keeps_its_geometry_and_starts_at_every_speed(suite):
    from cdfbench import suite_scenarios

    slow, fast, still = (suite_scenarios(suite, 3, n_fields=2, n_starts=2, speed=v)
                         for v in (0.25, 1.0, 0.0))  # fmt: skip
    for a, b, c in zip(slow, fast, still):
        assert [x.tolist() for x in a.initial_states] == [x.tolist() for x in b.initial_states]
        for p, q, r in zip(a.obstacles, b.obstacles, c.obstacles):
            assert p.shape.radius == q.shape.radius == r.shape.radius
            assert r.motion.top_speed() == 0.0
            np.testing.assert_allclose(4 * p.motion.top_speed(), q.motion.top_speed())
            if suite == "crossing":  # each crosses the line at the same point and moment
                crossing_time = -p.shape.center[1] / p.motion.velocity(0.0)[1]
                np.testing.assert_allclose(q.at(crossing_time).center, r.shape.center)
                np.testing.assert_allclose(r.shape.center[1], 0.0)
            if suite == "crowd":  # each is at the same point at the same moment
                when = (r.shape.center - p.shape.center) @ p.motion.v / (p.motion.v @ p.motion.v)
                np.testing.assert_allclose(p.at(when).center, r.shape.center, atol=1e-9)
                np.testing.assert_allclose(q.at(when).center, r.shape.center, atol=1e-9)
    with pytest.raises(ScenarioError, match="speed must be in"):
        suite_scenarios(suite, 0, speed=float("nan"))


def test_the_static_scene_study_refuses_a_moving_class_and_points_at_its_own(tmp_path):
    """The moving classes have their own study (results/dynamic/): through the static one
    they would replace its classes.csv."""
    from cdfbench.exceptions import CdfbenchError
    from cdfbench.studies.scene_study import run_scene_study

    with pytest.raises(CdfbenchError, match="cdfbench dynamic runs it"):
        run_scene_study(tmp_path, classes=["crossing"], tuned=False, log=lambda m: None)
    assert not (tmp_path / "results").exists()


def test_what_moving_obstacles_do_not_support_yet_is_refused():
    from cdfbench.model.systems import DubinsCar

    moving = Moving(Sphere([5.0, 0.5], 0.6, 1.2), ConstantVelocity([0.0, 0.1]))
    with pytest.raises(ScenarioError, match="without a heading law"):
        Scenario(name="car", system=DubinsCar(), target=np.array([10.0, 0.0]),
                 initial_states=(np.zeros(3),), obstacles=(moving,))  # fmt: skip
    fast = Moving(Sphere([5.0, 0.5], 0.6, 1.2), Sinusoid([1.0, 0.0], omega=50.0))
    with pytest.raises(ScenarioError, match="rad of its sinusoid in a step"):
        Scenario(name="fast", system=SingleIntegrator(2), target=np.array([10.0, 0.0]),
                 initial_states=(np.zeros(2),), obstacles=(fast,), dt=0.01)  # fmt: skip


def test_the_compiled_moving_circle_test_is_each_circles_exact_relative_test():
    """The rollout's compiled clearance among circles (static and moving) equals the smallest
    of the shape-by-shape relative segment tests, step after step and after a jump."""
    from cdfbench.sim.rollout import moving_clearance

    obstacles = [Moving(Sphere([3.0, 1.0], 0.7, 1.4), ConstantVelocity([0.4, -0.9])),
                 Sphere([6.0, -1.0], 0.5, 1.0),
                 Moving(Sphere([5.0, 2.0], 0.6, 1.2), Sinusoid([1.0, -0.5], 0.8, 0.2))]  # fmt: skip
    dt = 0.05
    compiled = moving_clearance(obstacles, dt)
    rng = np.random.default_rng(11)
    for k in [*range(1, 40), 75, 76, 12]:
        previous, x = rng.uniform([0.0, -2.0], [8.0, 3.0], (2, 2))
        t0, t1 = (k - 1) * dt, k * dt
        expected = min(segment_clearance_at(ob, previous, x, t0, t1) for ob in obstacles)
        assert compiled(previous, x, k) == pytest.approx(expected, abs=1e-12)


def test_a_crowd_does_not_depend_on_the_number_of_starts():
    """The figures replay field 0 with one start: it must be the table's crowd."""
    from cdfbench import suite_scenarios

    one, many = (suite_scenarios("crowd", 5, n_fields=2, n_starts=n, speed=1.0) for n in (1, 6))
    for a, b in zip(one, many):
        assert [ob.spec() for ob in a.obstacles] == [ob.spec() for ob in b.obstacles]
        np.testing.assert_array_equal(a.initial_states[0], b.initial_states[0])
