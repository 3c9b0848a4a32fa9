"""Obstacle functions, their gradients, and the signed clearance used by the metrics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdfbench.exceptions import ScenarioError
from cdfbench.model.obstacles import Ellipse, FunctionObstacle, Sphere, min_clearance

H = 1e-6


def brute_force_distance(ellipse, p, samples=200_000):
    s = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    boundary = np.stack([ellipse.axes[0] * np.cos(s), ellipse.axes[1] * np.sin(s)], axis=1)
    boundary = boundary @ ellipse.R.T + ellipse.center
    return np.min(np.linalg.norm(boundary - p, axis=1))


@pytest.mark.parametrize("angle", [0.0, 0.6, -2.0])
def test_ellipse_clearance_is_the_signed_distance(angle, rng):
    ellipse = Ellipse((0.5, -0.2), (1.5, 0.4), angle=angle, sensing_margin=0.3)
    for p in rng.uniform(-2.5, 2.5, size=(40, 2)):
        expected = brute_force_distance(ellipse, p)
        sign = -1.0 if ellipse.c(p) < 0 else 1.0
        assert ellipse.clearance(p) == pytest.approx(sign * expected, abs=1e-6)


def test_ellipse_clearance_on_the_major_axis_inside():
    """The hard case: inside, on the major axis, the nearest points are off the axes."""
    ellipse = Ellipse((0.0, 0.0), (2.0, 1.0), sensing_margin=0.5)
    p = np.array([0.5, 0.0])
    assert ellipse.clearance(p) == pytest.approx(-brute_force_distance(ellipse, p), abs=1e-6)


def test_sphere_clearance_and_dims():
    sphere = Sphere((3.0, 1.0), 2.0, 2.5)
    assert sphere.clearance(np.array([3.0, 4.0])) == pytest.approx(1.0)
    assert sphere.clearance(np.array([3.0, 1.5])) == pytest.approx(-1.5)
    car_state = np.array([3.0, 4.0, 2.0])  # the heading is ignored
    assert sphere.clearance(car_state) == pytest.approx(1.0)
    assert np.array_equal(sphere.grad_c(car_state), [0.0, 6.0, 0.0])


@pytest.mark.parametrize(
    "ob",
    [
        Sphere((0.0, 0.5), 0.5, 0.8),
        Ellipse((0.2, 0.0), (0.7, 0.3), angle=1.1, sensing_axes=(1.0, 0.6)),
        FunctionObstacle(
            lambda x: x[0] ** 4 + x[1] ** 2 - 0.3, lambda x: x[0] ** 4 + x[1] ** 2 - 1, 2
        ),
    ],
)
def test_obstacle_gradients_match_finite_differences(ob, rng):
    for x in rng.uniform(-1.5, 1.5, size=(30, 2)):
        for fun, grad in ((ob.c, ob.grad_c), (ob.b, ob.grad_b)):
            fd = np.array([(fun(x + H * e) - fun(x - H * e)) / (2 * H) for e in np.eye(2)])
            assert np.allclose(grad(x), fd, atol=1e-5)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-3, 3), min_size=2, max_size=2),
    st.lists(st.floats(-3, 3), min_size=2, max_size=2),
)
def test_clearance_is_one_lipschitz(p, q):
    obstacles = [
        Sphere((0.0, 0.0), 0.5, 0.7),
        Ellipse((1.0, 1.0), (0.8, 0.2), 0.4, sensing_margin=0.1),
    ]
    p, q = np.array(p), np.array(q)
    gap = abs(min_clearance(obstacles, p) - min_clearance(obstacles, q))
    assert gap <= np.linalg.norm(p - q) + 1e-7


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"center": (0, 0), "radius": 0.0, "sensing_radius": 1.0}, "radius must be > 0"),
        ({"center": (0, 0), "radius": -1.0, "sensing_radius": 1.0}, "radius must be > 0"),
        ({"center": (0, 0), "radius": 1.0, "sensing_radius": 1.0}, "sensing_radius must be >"),
        ({"center": (0, np.nan), "radius": 1.0, "sensing_radius": 2.0}, "finite"),
        ({"center": (0, 0), "radius": np.inf, "sensing_radius": np.inf}, "finite"),
        ({"center": (0, 0), "radius": 1.0, "sensing_radius": np.inf}, "sensing_radius must be"),
        ({"center": (0, 0), "radius": np.nan, "sensing_radius": 2.0}, "radius must be > 0"),
    ],
)
def test_bad_spheres_are_rejected(kwargs, match):
    with pytest.raises(ScenarioError, match=match):
        Sphere(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"angle": np.nan}, "angle must be a finite number"),  # it made the ellipse invisible
        ({"angle": np.inf}, "angle must be a finite number"),
        ({"axes": (1.0, np.nan)}, "finite"),
        ({"sensing_margin": np.inf}, "finite"),
    ],
)
def test_bad_ellipses_are_rejected(kwargs, match):
    from cdfbench.model.obstacles import Ellipse

    spec = {"center": (0.0, 0.0), "axes": (1.0, 0.5), "sensing_margin": 0.5, **kwargs}
    with pytest.raises(ScenarioError, match=match):
        Ellipse(**spec)


def test_a_scenario_refuses_a_target_or_a_bound_that_is_not_a_number():
    from cdfbench.model.scenario import Scenario
    from cdfbench.model.systems import SingleIntegrator

    base = {"name": "s", "system": SingleIntegrator(2), "initial_states": [[0.0, 0.0]]}
    with pytest.raises(ScenarioError, match="target must be finite"):
        Scenario(target=[np.nan, 1.0], **base)
    with pytest.raises(ScenarioError, match="u_min and u_max must be numbers"):
        Scenario(target=[5.0, 0.0], u_max=np.nan, **base)


def test_an_obstacle_function_that_returns_nan_is_an_error_not_a_safe_run():
    from cdfbench import make_controller, rollout
    from cdfbench.model.obstacles import FunctionObstacle
    from cdfbench.model.scenario import Scenario
    from cdfbench.model.systems import SingleIntegrator

    def c(x):
        return float("nan") if x[0] > 1.0 else float(np.sum((x - [3.0, 0.0]) ** 2) - 1.0)

    def b(x):
        return float(np.sum((x - [3.0, 0.0]) ** 2) - 2.25)

    obstacle = FunctionObstacle(c, b, 2)
    scene = Scenario(name="nan_function", system=SingleIntegrator(2), target=[6.0, 0.0],
                     initial_states=[[0.0, 0.0]], obstacles=[obstacle])  # fmt: skip
    traj = rollout(scene, make_controller("nominal", scene), scene.initial_states[0])
    assert traj.status == "error" and "not a number" in traj.message
