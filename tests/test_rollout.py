"""Rollouts: the integrators and every way a run can end."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench import Scenario, SingleIntegrator, Sphere, UserSystem
from cdfbench.controllers.base import Controller, QPStatus, StepInfo
from cdfbench.exceptions import ControllerError
from cdfbench.sim.rollout import rollout


class Constant(Controller):
    name = "constant"

    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)

    def reset(self, scenario):
        pass

    def control(self, t, x):
        return self.u, StepInfo(QPStatus.NO_QP, mode="closed_form")


def scenario(system=None, obstacles=(), **kwargs):
    defaults = dict(
        name="t",
        system=system or SingleIntegrator(2),
        target=(5.0, 0.0),
        initial_states=((0.0, 0.0),),
        obstacles=obstacles,
        dt=0.01,
        horizon=1.0,
    )
    return Scenario(**{**defaults, **kwargs})


@pytest.mark.parametrize("integrator, tol", [("euler", 2e-2), ("rk4", 1e-9)])
def test_integrators_on_a_linear_system(integrator, tol):
    system = UserSystem(lambda x: -x, lambda x: np.eye(1), n_x=1, n_u=1)
    sc = scenario(system, target=(5.0,), initial_states=((1.0,),), integrator=integrator)
    traj = rollout(sc, Constant([0.0]), sc.initial_states[0])
    assert traj.status == "timeout"
    assert traj.x[-1, 0] == pytest.approx(np.exp(-1.0), abs=tol)
    assert traj.x.shape == (101, 1) and traj.u.shape == (100, 1)


def test_euler_is_the_papers_scheme():
    system = UserSystem(lambda x: -x, lambda x: np.eye(1), n_x=1, n_u=1)
    sc = scenario(system, target=(5.0,), initial_states=((1.0,),), horizon=0.05)
    traj = rollout(sc, Constant([0.5]), sc.initial_states[0])
    x = 1.0
    for _ in range(5):
        x = x + 0.01 * (-x + 0.5)
    assert traj.x[-1, 0] == pytest.approx(x, rel=1e-14)


def test_reached_collision_timeout():
    sc = scenario(horizon=10.0, goal_tolerance=0.05)
    assert rollout(sc, Constant([1.0, 0.0]), (0.0, 0.0)).status == "reached"
    sc_obs = scenario(obstacles=(Sphere((2.0, 0.0), 0.5, 0.8),), horizon=10.0)
    traj = rollout(sc_obs, Constant([1.0, 0.0]), (0.0, 0.0))
    assert traj.status == "collision" and traj.x[-1, 0] >= 1.5
    assert rollout(sc, Constant([0.0, 1.0]), (0.0, 0.0)).status == "timeout"


def test_a_run_reaches_at_the_first_sample_within_the_goal_tolerance():
    """At speed 1 and dt = 0.01 towards (1, 0) from the origin, the first sample within
    0.045 is x = 0.96 (0.04 from the goal): the run ends there, not nearer the goal."""
    sc = scenario(target=(1.0, 0.0), goal_tolerance=0.045, horizon=5.0)
    traj = rollout(sc, Constant([1.0, 0.0]), (0.0, 0.0))
    assert traj.status == "reached"
    assert traj.t[-1] == pytest.approx(0.96, abs=1e-9)
    assert 1.0 - traj.x[-1, 0] == pytest.approx(0.04, abs=1e-9)


def test_diverged_and_error():
    system = UserSystem(lambda x: x**3, lambda x: np.eye(1), n_x=1, n_u=1)
    sc = scenario(system, target=(-5.0,), initial_states=((3.0,),), horizon=10.0, dt=0.1)
    assert rollout(sc, Constant([0.0]), (3.0,)).status == "diverged"

    class Broken(Constant):
        def control(self, t, x):
            raise ControllerError("broken on purpose")

    traj = rollout(scenario(), Broken([0, 0]), (0.0, 0.0))
    assert traj.status == "error" and "broken on purpose" in traj.message


class StopAndGo(Controller):
    """Stops for 1.5 s, moves for 0.5 s, and so on: never stopped for 2 s at a stretch."""

    name = "stop_and_go"

    def reset(self, scenario):
        pass

    def control(self, t, x):
        moving = (t % 2.0) >= 1.5
        return np.array([1.0 if moving else 0.0, 0.0]), StepInfo(QPStatus.NO_QP)


def test_stall_needs_stall_time_without_a_break():
    """Stopped 1.5 s at a time, with motion between: a timeout, not a stall; a controller
    that stops for good stalls after stall_time."""
    traj = rollout(scenario(horizon=7.0, target=(50.0, 0.0)), StopAndGo(), np.zeros(2))
    assert traj.status == "timeout" and traj.t[-1] == pytest.approx(7.0)
    still = rollout(scenario(horizon=7.0, target=(50.0, 0.0)), Constant([0.0, 0.0]), np.zeros(2))
    assert still.status == "stalled" and still.t[-1] == pytest.approx(2.0)


@pytest.mark.parametrize(
    "u, phrase",
    [([np.nan, 0.0], "not finite"), ([np.inf, 1.0], "not finite"),
     ([1.0] * 7, "of shape (7,)"), ([1.0], "of shape (1,)"), (["fast", 1.0], "not numbers")],
)  # fmt: skip
@pytest.mark.parametrize("car", [False, True])
def test_a_bad_control_is_an_error_naming_the_controller(u, phrase, car):
    """A control of the wrong size or not finite ends the run "error" with the controller's
    name (issue 30: NaN ended "diverged" on the plane and "stalled" on the car, 7 entries
    were taken on the car), on the plane and through the car's heading law alike."""
    from cdfbench.bench.suites.dubins import dubins_scenario
    from cdfbench.controllers.heading import HeadingLaw

    bad = Constant([0.0, 0.0])
    bad.u = np.array(u, dtype=object)
    if car:
        scene = dubins_scenario()
        traj = rollout(scene, HeadingLaw(bad), scene.initial_states[0])
    else:
        traj = rollout(scenario(), bad, [0.0, 0.0])
    assert traj.status == "error"
    assert "controller 'constant'" in traj.message and phrase in traj.message
    assert len(traj.u) == 0  # the first control: nothing was applied
