r"""The social force model (Helbing and Molnar, Phys. Rev. E 1995) as a robot's controller:
the crowd-navigation reference the dynamic density papers compare with.

The robot keeps a velocity v (its control, u = v) and accelerates by

.. math::

    \dot v = \frac{v_0 \hat e - v}{\tau} + \sum_k A\,
             e^{-(b_k - R_k)/\sigma}\, \frac{\partial b_k}{\partial r_k},\qquad
    2 b_k = \sqrt{(\|r_k\| + \|r_k - w_k \Delta t\|)^2 - \|w_k \Delta t\|^2},

with e the unit vector to the goal, v0 the speed bound, r_k = p - o_k from obstacle k's
centre, R_k its radius (grown by the body) and w_k its velocity: the elliptical interaction
of the 1995 paper, whose ellipse stretches along the obstacle's step w_k dt, measured from
the disc's surface (a circle, b_k = ||r_k||, when the obstacle is still); the repulsion is
minus the gradient of the potential A sigma e^{-(b_k - R_k)/sigma}. The speed is
capped at the bound; within the hand-over radius the LQR takes over, as for every
controller. Obstacles farther than ``cutoff`` from their surface exert nothing. The
defaults are pysocialforce's (relaxation 0.5 s, obstacle factor 10, step 0.4 s, threshold
3 m) but sigma 0.5 for its 0.2, which at the robot's bound reacts too late to stop
(decision H25); our own implementation of the equations, tested in
``tests/test_social_force.py``.
"""

from __future__ import annotations

import time

import numpy as np

from cdfbench.controllers.base import (
    Controller,
    QPStatus,
    StepInfo,
    check_number,
    handover_radius,
)
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import ControllerError
from cdfbench.model.lqr import compute_lqr
from cdfbench.model.systems import SingleIntegrator
from cdfbench.solvers.packed_scene import sphere_arrays


def interaction(r, step):
    """(b, db/dr) of the 1995 elliptical interaction for r = p - o (N, n) and the obstacle's
    step w dt (N, n); a still obstacle (step 0) gives b = ||r||, db/dr = r / ||r||."""
    r2 = r - step
    a, c = np.linalg.norm(r, axis=-1), np.linalg.norm(r2, axis=-1)
    s2 = np.sum(step * step, axis=-1)
    b = 0.5 * np.sqrt(np.maximum((a + c) ** 2 - s2, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = r / a[..., None] + r2 / c[..., None]
        grad = (a + c)[..., None] * unit / (4.0 * b[..., None])
    # at b = 0 (the robot on the obstacle's centre or on its step) no direction: no push
    return b, np.where(np.isfinite(grad), grad, 0.0)


class SocialForce(Controller):
    """The robot as a social-force pedestrian among the obstacles (module docstring).

    Args:
        tau: relaxation time towards the desired velocity [s].
        strength: A, the obstacles' repulsion at their surface [units/s^2].
        sigma: its range [units].
        step_time: dt of the obstacles' step in the elliptical interaction [s].
        cutoff: obstacles farther than this from their surface are ignored [units].
        goal_radius: the LQR region (default: the scenario's hand-over radius).
    """

    name = "social_force"
    time_term = True  # its interaction reads the obstacles' velocities
    spec = ControllerSpec(
        tuning={"tau": (0.1, 2.0), "strength": (1.0, 100.0), "sigma": (0.05, 2.0)},
        colour="#AA4499", dash=(0, (3, 1)), family="potential", in_grid=False,
    )  # fmt: skip
    speed_regime = "saturated"

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, SingleIntegrator) and system.n_x == 2

    @classmethod
    def applies_to_obstacles(cls, obstacles, system) -> bool:
        return sphere_arrays(obstacles, system.n_x) is not None

    def __init__(self, *, tau: float = 0.5, strength: float = 10.0, sigma: float = 0.5,
                 step_time: float = 0.4, cutoff: float = 3.0,
                 goal_radius: float | None = None):  # fmt: skip
        self.tau = check_number(self.name, "tau", tau)
        self.strength = check_number(self.name, "strength", strength, strict=False)
        self.sigma = check_number(self.name, "sigma", sigma)
        self.step_time = check_number(self.name, "step_time", step_time, strict=False)
        self.cutoff = check_number(self.name, "cutoff", cutoff)
        self._goal_radius = goal_radius
        if goal_radius is not None:
            self._goal_radius = check_number(self.name, "goal_radius", goal_radius, strict=False)
        self.goal_radius = self._goal_radius

    def params(self) -> dict:
        return {"tau": self.tau, "strength": self.strength, "sigma": self.sigma,
                "step_time": self.step_time, "cutoff": self.cutoff,
                "goal_radius": self.goal_radius}  # fmt: skip

    def reset(self, scenario) -> None:
        if not self.applies_to(scenario.system):
            raise ControllerError(f"{self.name} is defined for the planar single integrator")
        self.system, self.dt = scenario.system, scenario.dt
        self.target = np.asarray(scenario.target, dtype=float)
        self.lqr = compute_lqr(self.system, self.target)
        self.goal_radius = handover_radius(self._goal_radius, scenario)
        self.bound = float(min(np.min(scenario.u_max), np.min(-np.asarray(scenario.u_min))))
        self.velocity = np.zeros(2)  # the pedestrian's own state
        self._take(scenario)

    def follow(self, snapshot) -> None:
        """The obstacles moved: take them; the velocity it has built up is kept."""
        self._take(snapshot)

    def _take(self, scenario) -> None:
        spheres = sphere_arrays(scenario.grown_obstacles, 2)
        if spheres is None:
            raise ControllerError(f"{self.name} is defined among circles only")
        self.centres, r2, _ = spheres
        self.radii = np.sqrt(r2)
        self.rates = self.obstacle_velocities(scenario, 2)

    def acceleration(self, x, v) -> np.ndarray:
        """dv/dt at position x with velocity v (module docstring)."""
        to_goal = self.target - x
        distance = float(np.linalg.norm(to_goal))
        desired = self.bound * to_goal / distance if distance > 0 else np.zeros(2)
        push = (desired - v) / self.tau
        if len(self.centres):
            b, grad = interaction(x - self.centres, self.rates * self.step_time)
            gap = b - self.radii
            near = gap < self.cutoff
            weight = self.strength * np.exp(-gap[near] / self.sigma)
            push = push + (weight[:, None] * grad[near]).sum(axis=0)
        return push

    def control(self, t, x):
        x = np.asarray(x, dtype=float)
        if x.shape != (2,) or not np.all(np.isfinite(x)):
            raise ControllerError(f"{self.name} got a state it cannot use: {x}")
        start = time.perf_counter_ns()
        if np.linalg.norm(x - self.target) <= self.goal_radius:
            u = np.clip(self.lqr(x), -self.bound, self.bound)
            self.velocity = u.copy()
            mode = "local"
        else:
            v = self.velocity + self.dt * self.acceleration(x, self.velocity)
            speed = float(np.linalg.norm(v))
            if speed > self.bound:
                v = v * (self.bound / speed)
            self.velocity = v
            u, mode = v.copy(), "closed_form"
        elapsed = (time.perf_counter_ns() - start) * 1e-9
        return u, StepInfo(QPStatus.NO_QP, None, build_time=elapsed, mode=mode)


__all__ = ["SocialForce", "interaction"]
