"""Collisions between samples and the robot's body: exact segment tests, grown obstacles,
and both rollout paths agreeing on them."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from test_rollout import Constant  # a controller that returns one control

from cdfbench import Scenario, SingleIntegrator, make_controller, rollout
from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.bench.suites.duffing import duffing_scenario
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.exceptions import ScenarioError
from cdfbench.model.obstacles import Ellipse, FunctionObstacle, Sphere, path_clearance
from cdfbench.sim.batch import rollout_batch
from cdfbench.sim.metrics import trajectory_metrics

SHAPES = [
    Sphere((0.3, -0.2), 0.8, 1.2),
    Sphere((0.0, 0.5, -0.5), 0.6, 0.9),
    Ellipse((0.5, 0.0), (1.4, 0.5), angle=0.7, sensing_margin=0.3),
    Ellipse((0.0, 0.0, 0.0), (1.0, 0.4, 0.7), sensing_margin=0.3),
]


def sampled_minimum(ob, x0, x1, samples=4_001):
    t = np.linspace(0.0, 1.0, samples)[:, None]
    return float(np.min(ob.clearance(x0 + t * (x1 - x0))))


@pytest.mark.parametrize("ob", SHAPES, ids=lambda o: f"{o.shape}{len(o.dims)}")
def test_segment_clearance_is_the_minimum_along_the_segment(ob, rng):
    d = len(ob.dims)
    for _ in range(25):
        x0, x1 = rng.uniform(-2.5, 2.5, d), rng.uniform(-2.5, 2.5, d)
        exact = float(ob.segment_clearance(x0, x1))
        sampled = sampled_minimum(ob, x0, x1)
        assert exact <= sampled + 1e-9  # never above a point of the segment
        assert exact == pytest.approx(sampled, abs=1e-3 * np.linalg.norm(x1 - x0) + 1e-9)


@pytest.mark.parametrize("ob", SHAPES, ids=lambda o: f"{o.shape}{len(o.dims)}")
@pytest.mark.parametrize("margin", [0.0, 0.15])
def test_segment_hits_agrees_with_the_sampled_segment(ob, margin, rng):
    d = len(ob.dims)
    seen = set()
    for _ in range(30):
        x0, x1 = rng.uniform(-2.5, 2.5, d), rng.uniform(-2.5, 2.5, d)
        sampled = sampled_minimum(ob, x0, x1)
        if abs(sampled - margin) < 5e-3:
            continue  # too close to the threshold for the sampled reference to decide
        hit = bool(ob.segment_hits(x0, x1, margin))
        assert hit == (sampled <= margin)
        seen.add(hit)
    assert seen == {True, False}


def test_a_segment_through_an_obstacle_between_two_outside_samples_hits():
    """The samples are 1.0 either side of a circle of radius 0.3: a point check misses it."""
    ob = Sphere((0.0, 0.0), 0.3, 0.5)
    x0, x1 = np.array([-1.0, 0.1]), np.array([1.0, 0.1])
    assert not ob.contains(x0) and not ob.contains(x1)
    assert ob.segment_hits(x0, x1)
    assert ob.segment_clearance(x0, x1) == pytest.approx(0.1 - 0.3)
    ellipse = Ellipse((0.0, 0.0), (0.3, 0.2), angle=0.4, sensing_margin=0.2)
    assert ellipse.segment_hits(x0, x1) and not ellipse.segment_hits(x0, x0 + [0.0, 1.0])


def test_a_function_obstacle_checks_only_the_samples():
    """The one shape whose segment test is sampled (documented): end points only."""
    ob = FunctionObstacle(lambda x: x @ x - 0.09, lambda x: x @ x - 0.25, n_x=2)
    x0, x1 = np.array([-1.0, 0.1]), np.array([1.0, 0.1])
    assert not ob.segment_hits(x0, x1)
    assert ob.segment_clearance(x0, x1) == pytest.approx(min(ob.clearance(x0), ob.clearance(x1)))


@pytest.mark.parametrize("ob", SHAPES[:1] + SHAPES[2:3], ids=["circle", "ellipse"])
def test_a_grown_obstacle_contains_every_point_within_the_margin(ob, rng):
    """Growing by r contains the Minkowski sum with a ball of radius r (circle: equals it;
    ellipse: adding r to every axis would not, scaling does)."""
    r = 0.4
    grown = ob.grown(r)
    points = rng.uniform(-3.0, 3.0, (20_000, 2))
    near = points[ob.clearance(points) <= r]
    assert len(near) > 1000 and np.all(grown.c(near) <= 1e-12)
    if isinstance(ob, Sphere):
        far = points[ob.clearance(points) > r + 1e-9]
        assert np.all(grown.c(far) > 0)
    else:
        naive = Ellipse(ob.center, ob.axes + r, ob.angle, sensing_axes=ob.sensing_axes + r)
        assert np.any(naive.c(near) > 0)


def test_path_clearance_counts_the_segments_and_prunes_exactly(rng):
    ellipse = SHAPES[2]
    path = np.cumsum(rng.normal(0.0, 0.15, (400, 2)), axis=0) + [-2.0, 0.3]
    segments = [ellipse.segment_clearance(a, b) for a, b in zip(path[:-1], path[1:])]
    assert path_clearance([ellipse], path) == pytest.approx(min(segments), abs=1e-12)
    assert path_clearance([ellipse], path) <= float(np.min(ellipse.clearance(path)))
    assert path_clearance([], path) == math.inf


def test_a_rollout_catches_a_collision_between_samples():
    """At 2 units/s and dt = 0.5 each step is 1 unit; the circle of radius 0.3 between two
    samples used to be jumped over."""
    scenario = Scenario(
        name="jump",
        system=SingleIntegrator(2),
        target=(5.0, 0.0),
        initial_states=((0.0, 0.1),),
        obstacles=(Sphere((1.5, 0.0), 0.3, 0.4),),
        dt=0.5,
        horizon=5.0,
        goal_tolerance=0.05,
    )
    traj = rollout(scenario, Constant([2.0, 0.0]), scenario.initial_states[0])
    assert traj.status == "collision" and len(traj.t) == 3  # the step from x = 1 to x = 2
    assert trajectory_metrics(traj, scenario)["min_clearance"] == pytest.approx(0.1 - 0.3)


def test_a_body_collides_where_the_point_passes(rng):
    """A constant control passing 0.15 from a circle: safe for a point, a collision for a
    body of radius 0.2, and the clearance is from the body's surface."""
    base = Scenario(
        name="pass",
        system=SingleIntegrator(2),
        target=(5.0, 0.45),
        initial_states=((0.0, 0.45),),
        obstacles=(Sphere((2.0, 0.0), 0.3, 0.35),),
        horizon=3.0,
    )
    point = rollout(base, Constant([2.0, 0.0]), base.initial_states[0])
    assert point.status == "reached"
    assert trajectory_metrics(point, base)["min_clearance"] == pytest.approx(0.15)
    body = replace(base, body_radius=0.2)
    traj = rollout(body, Constant([2.0, 0.0]), body.initial_states[0])
    assert traj.status == "collision"
    assert -0.02 < trajectory_metrics(traj, body)["min_clearance"] <= 0  # ends at the contact


@pytest.mark.parametrize("name,solver", [("qp_cdf", "cdf_exact"), ("clf_cbf_qp", "cbf_exact")])
def test_controllers_keep_the_body_clear_and_both_paths_agree(name, solver):
    """The controllers avoid the grown obstacles, so the car of radius 0.1 stays clear; the
    batched path (grown spheres) and the one-at-a-time path (segment + margin) agree."""
    base = dubins_scenario()
    scenario = replace(base, body_radius=0.1)
    traj = rollout(scenario, make_controller(name, scenario, solver=solver), base.initial_states[0])
    row = trajectory_metrics(traj, scenario)
    assert traj.status == "reached" and row["min_clearance"] > 0
    centre = path_clearance(scenario.obstacles, traj.x)
    assert centre == pytest.approx(row["min_clearance"] + 0.1)
    batch = rollout_batch(
        scenario, np.array(base.initial_states), make_controller(name, scenario, solver=solver)
    )
    assert batch["status"][0] == traj.status and batch["n_steps"][0] == row["n_steps"]
    assert batch["min_clearance"][0] == pytest.approx(row["min_clearance"], abs=1e-9)


def test_the_batched_path_sees_collisions_between_samples():
    field = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    scenario = replace(field, dt=0.4, horizon=8.0)
    x0s = np.array(scenario.initial_states)
    batch = rollout_batch(scenario, x0s, make_controller("grad_rho", scenario))
    for i, x0 in enumerate(x0s):
        traj = rollout(scenario, make_controller("grad_rho", scenario), x0)
        assert batch["status"][i] == traj.status
        assert batch["min_clearance"][i] == pytest.approx(
            trajectory_metrics(traj, scenario)["min_clearance"], abs=1e-9
        )


def test_bad_body_radii_are_refused():
    with pytest.raises(ScenarioError, match="body_radius must be a finite number >= 0"):
        replace(dubins_scenario(), body_radius=-0.1)
    with pytest.raises(ScenarioError, match="goal coordinates of duffing are not positions"):
        replace(duffing_scenario(), body_radius=0.1)
    with pytest.raises(ScenarioError, match=r"initial_states\[0\] is inside obstacles\[0\] grown"):
        replace(dubins_scenario(start=(0.5, 0.5, 0.0)), body_radius=1.0)
    with pytest.raises(ScenarioError, match="cannot be grown"):
        ob = FunctionObstacle(lambda x: x @ x - 0.09, lambda x: x @ x - 0.25, n_x=2)
        Scenario(
            name="f",
            system=SingleIntegrator(2),
            target=(5.0, 0.0),
            initial_states=((-2.0, 0.0),),
            obstacles=(ob,),
            body_radius=0.1,
        )


def test_the_guarded_car_never_collides_and_both_paths_agree():
    """Grid starts up to the obstacles' surfaces, facing the goal (often through an
    obstacle): with the heading law's guard no run collides, batched or one at a time;
    without it some do."""
    from cdfbench.studies.basins import start_grid

    car = random_scenarios(0, n_fields=1, systems=("dubins",))[0]
    states, _, inside = start_grid(car, 16)
    x0s = states[~inside]
    near = x0s[min_clearance_of(car, x0s) < 0.3]
    assert len(near) >= 10
    guarded = rollout_batch(car, near, make_controller("qp_cdf", car, solver="cdf_exact"))
    assert "collision" not in set(guarded["status"])
    for i, x0 in enumerate(near[:6]):
        traj = rollout(car, make_controller("qp_cdf", car, solver="cdf_exact"), x0)
        assert traj.status == guarded["status"][i]
        assert guarded["min_clearance"][i] == pytest.approx(
            trajectory_metrics(traj, car)["min_clearance"], abs=1e-9
        )
    bare = replace(car, heading={**car.heading, "guard_gain": 0.0})
    unguarded = rollout_batch(bare, near, make_controller("qp_cdf", bare, solver="cdf_exact"))
    assert "collision" in set(unguarded["status"])


def min_clearance_of(scenario, states):
    from cdfbench.model.obstacles import min_clearance

    return min_clearance(scenario.obstacles, states)
