"""The social force model (Helbing and Molnar 1995) as a controller: its interaction's
gradient against finite differences, the circle it reduces to, and its run."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.social_force import interaction
from cdfbench.controllers import make_controller
from cdfbench.model.motion import ConstantVelocity
from cdfbench.model.moving import Moving
from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SingleIntegrator
from cdfbench.sim.rollout import rollout


def test_the_elliptical_interactions_gradient_is_its_finite_difference():
    rng = np.random.default_rng(2)
    r = rng.uniform(-3, 3, (50, 2))
    step = rng.uniform(-0.8, 0.8, (50, 2))
    _, grad = interaction(r, step)
    h = 1e-6
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        fd = (interaction(r + e, step)[0] - interaction(r - e, step)[0]) / (2 * h)
        np.testing.assert_allclose(grad[:, i], fd, rtol=1e-5, atol=1e-7)


def test_a_still_obstacle_is_a_circle():
    r = np.array([[1.0, 2.0], [-0.5, 0.3]])
    b, grad = interaction(r, np.zeros_like(r))
    np.testing.assert_allclose(b, np.linalg.norm(r, axis=1))
    np.testing.assert_allclose(grad, r / np.linalg.norm(r, axis=1)[:, None])


def _scene(obstacles):
    return Scenario(name="sfm", system=SingleIntegrator(2), target=[10.0, 0.0],
                    initial_states=[np.array([0.0, 0.3])], obstacles=obstacles,
                    horizon=20.0)  # fmt: skip


def test_it_reaches_round_a_circle_and_keeps_its_velocity_when_the_obstacles_move():
    scene = _scene([Sphere([5.0, 0.0], 1.0, 1.5)])
    controller = make_controller("social_force", scene)
    run = rollout(scene, controller, scene.initial_states[0])
    assert run.status == "reached"
    speeds = np.linalg.norm(np.diff(run.x, axis=0), axis=1) / scene.dt
    assert speeds.max() <= 2.0 + 1e-9 and speeds[:5].max() < 1.0  # accelerates from rest
    moving = _scene([Moving(Sphere([5.0, -3.0], 0.8, 1.3), ConstantVelocity([0.0, 1.0]))])
    controller = make_controller("social_force", moving)
    controller.reset(moving.at(0.0))
    controller.control(0.0, np.array([0.0, 0.3]))
    built = controller.velocity.copy()
    controller.follow(moving.at(0.01))
    np.testing.assert_array_equal(controller.velocity, built)  # its state survives a step
    np.testing.assert_allclose(controller.rates, [[0.0, 1.0]])  # it reads the motion


@pytest.mark.parametrize("speed", [-1.0, 0.0])
def test_a_bad_parameter_is_refused(speed):
    from cdfbench.exceptions import ParameterError

    with pytest.raises(ParameterError, match="tau"):
        make_controller("social_force", _scene([]), tau=speed)
