"""The kinematic bicycle: its law keeps the steering limit and the turning radius, the
batched loop equals the one-at-a-time path, and bad parameters are refused."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from test_batch import assert_same_run

from cdfbench import make_controller, rollout
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.exceptions import CdfbenchError
from cdfbench.model.perturbation import Perturbation
from cdfbench.model.systems import KinematicBicycle
from cdfbench.sim.batch import rollout_batch

PLANAR = [("qp_cdf", "cdf_exact"), ("clf_cbf_qp", "cbf_exact"), ("clf_cbf_qp_rotated", "cbf_exact"),
          ("grad_rho", None), ("apf", None), ("nav_fn", None), ("nominal", None)]  # fmt: skip


@pytest.fixture(scope="module")
def fields():
    return random_scenarios(100, n_fields=2, n_starts=3, systems=("bicycle",))


def test_the_suite_starts_it_at_the_cars_random_headings_wheels_straight(fields):
    cars = random_scenarios(100, n_fields=2, n_starts=3, systems=("dubins_random_heading",))
    for bike, car in zip(fields, cars):
        assert isinstance(bike.system, KinematicBicycle)
        for x, y in zip(bike.initial_states, car.initial_states):
            assert np.array_equal(x[:3], y) and x[3] == 0.0


@pytest.mark.parametrize("name,solver", PLANAR)
def test_batched_equals_one_at_a_time(fields, name, solver):
    for scene in fields:
        controller = make_controller(name, scene, solver=solver)
        batch = rollout_batch(scene, np.array(scene.initial_states), controller)
        for i, x0 in enumerate(scene.initial_states):
            traj = rollout(scene, controller, x0)  # grad rho's sums run in another order
            assert_same_run(batch, i, scene, traj, final_atol=1e-9 if name == "grad_rho" else 1e-12)


def test_batched_equals_one_at_a_time_under_noise_and_a_delay(fields):
    scene = replace(fields[0], perturbation=Perturbation(noise="gaussian", noise_scale=(0.01,),
                                                         control_delay=0.03, seed=4))  # fmt: skip
    controller = make_controller("qp_cdf", scene, solver="cdf_exact")
    batch = rollout_batch(scene, np.array(scene.initial_states), controller)
    for i, x0 in enumerate(scene.initial_states):
        traj = rollout(scene, controller, x0, start_index=i)
        assert_same_run(batch, i, scene, traj)


@pytest.mark.parametrize("name,solver", [("qp_cdf", "cdf_exact"), ("apf", None)])
def test_steering_limit_and_turning_radius_hold(fields, name, solver):
    """|delta| <= max_steer at every step, and the heading turns at most tan(max_steer) / L
    per unit of path: the bicycle never turns in place."""
    for scene in fields:
        bike = scene.system
        controller = make_controller(name, scene, solver=solver)
        for x0 in scene.initial_states:
            x = rollout(scene, controller, x0).x
            assert np.abs(x[:, 3]).max() <= bike.max_steer + 1e-12
            path = np.hypot(*np.diff(x[:, :2], axis=0).T)
            turn = np.abs(np.diff(x[:, 2]))
            curvature = math.tan(bike.max_steer) / bike.wheelbase
            assert np.all(turn <= path * curvature * (1 + 1e-9) + 1e-12)


def test_it_creeps_forward_to_turn_towards_a_goal_behind_it(fields):
    """From a heading away from the goal a unicycle would turn in place; the bicycle moves
    on at the creep speed while it turns, and the steering angle reaches the limit."""
    scene = replace(fields[0], obstacles=(), initial_states=(np.array([0.0, 0.0, math.pi, 0.0]),))
    controller = make_controller("nominal", scene)
    controller.reset(scene)
    (v, sigma), _ = controller.control(0.0, scene.initial_states[0])
    assert v == pytest.approx(controller.creep_speed)
    assert sigma == pytest.approx(-controller.max_steer_rate) or sigma == pytest.approx(
        controller.max_steer_rate
    )
    traj = rollout(scene, controller, scene.initial_states[0])
    assert traj.status == "reached"
    assert np.abs(traj.x[:, 3]).max() == pytest.approx(scene.system.max_steer)


def test_bad_parameters_are_refused(fields):
    with pytest.raises(ValueError, match="wheelbase"):
        KinematicBicycle(wheelbase=0.0)
    with pytest.raises(ValueError, match="max_steer"):
        KinematicBicycle(max_steer=math.pi / 2)
    scene = replace(fields[0], heading={**fields[0].heading, "steer_gain": 200.0})
    controller = make_controller("apf", scene)
    with pytest.raises(CdfbenchError, match="steer_gain must be <= 1 / \\(control step\\) = 100"):
        controller.reset(scene)


def test_f_and_g_match_the_exact_arc():
    """At constant speed and steering angle the bicycle drives a circle of radius
    L / tan(delta); the central difference of that exact motion is f + g u."""
    bike, rng = KinematicBicycle(wheelbase=0.7, max_steer=0.8), np.random.default_rng(3)
    for _ in range(20):
        x = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi),
                      rng.uniform(-0.7, 0.7)])  # fmt: skip
        v = rng.uniform(-2, 2)

        def exact(t, x=x, v=v):
            radius = bike.wheelbase / math.tan(x[3])
            theta = x[2] + v * t / radius
            return np.array([x[0] + radius * (math.sin(theta) - math.sin(x[2])),
                             x[1] - radius * (math.cos(theta) - math.cos(x[2])), theta,
                             x[3]])  # fmt: skip

        h = 1e-5
        rate = (exact(h) - exact(-h)) / (2 * h)
        sigma = rng.uniform(-1, 1)
        rate[3] = sigma  # the steering angle moves at the steering rate
        assert np.allclose(bike.dynamics(x, np.array([v, sigma])), rate, atol=1e-6)


def test_the_plant_stops_the_steering_at_its_limit(fields):
    """Noise on the seen steering angle makes the law's rate push past the limit; the
    plant's stop holds delta there, batched and one at a time alike."""
    noisy = Perturbation(noise="gaussian", noise_scale=(0.0, 0.0, 0.0, 0.5), seed=1)
    scene = replace(fields[0], perturbation=noisy)
    controller = make_controller("apf", scene)
    batch = rollout_batch(scene, np.array(scene.initial_states), controller)
    limit, reached = scene.system.max_steer, 0.0
    for i, x0 in enumerate(scene.initial_states):
        traj = rollout(scene, controller, x0, start_index=i)
        assert_same_run(batch, i, scene, traj)
        assert np.abs(traj.x[:, 3]).max() <= limit
        reached = max(reached, np.abs(traj.x[:, 3]).max())
    assert reached == limit  # the stop was met


def test_a_start_past_the_steering_limit_is_refused(fields):
    from cdfbench.exceptions import ScenarioError

    with pytest.raises(ScenarioError, match="steering angle 1.4 is past the limit"):
        replace(fields[0], initial_states=(np.array([0.0, 0.0, 0.0, 1.4]),))
