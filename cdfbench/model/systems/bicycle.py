"""The kinematic bicycle (rear-axle reference): state (x1, x2, theta, delta), input (v, sigma).

x1' = v cos(theta), x2' = v sin(theta), theta' = v tan(delta) / L, delta' = sigma.

Steering enters through the state delta, so the model stays control-affine (with delta
as an input, theta' = v tan(delta) / L is not affine in the inputs). The steering limit
|delta| <= max_steer is the plant's stop (:meth:`KinematicBicycle.project` clips delta
after each step); the bicycle law (:class:`cdfbench.controllers.bicycle.BicycleLaw`) keeps
away from it, its steering rate moving delta towards a reference inside the limit. Unlike
the unicycle (``dubins``) it cannot turn in place: its tightest turn has radius
L / tan(max_steer).
"""

from __future__ import annotations

import math

import numpy as np

from cdfbench.model.systems.base import ControlAffineSystem
from cdfbench.model.systems.integrator import SingleIntegrator


class KinematicBicycle(ControlAffineSystem):
    r"""f = 0, g = [(cos theta, sin theta, tan(delta) / L, 0), (0, 0, 0, 1)].

    div g_1 = d(cos theta)/dx1 + d(sin theta)/dx2 + d(tan(delta)/L)/dtheta = 0 and g_2 is
    constant, so every divergence is 0. The goal and the obstacles live in the plane
    (x1, x2); the planar controllers design a velocity for :attr:`planar_model` and the
    bicycle law turns it into (v, sigma).

    Args:
        wheelbase: L, the distance between the axles (F1TENTH's 0.33 m by default).
        max_steer: the steering limit, rad, in (0, pi / 2): 0.6 (34 degrees, a road car's)
            gives a tightest turn of radius 0.48, about the sensing rings' width 0.5 in the
            random fields (decision BI1).
    """

    name = "bicycle"
    in_study = True
    field_headings = "random"  # it cannot turn in place: a facing start hides its steering
    n_x = 4
    n_u = 2
    goal_is_position = True
    planar_model = SingleIntegrator(2)
    drive_law = "cdfbench.controllers.bicycle:BicycleLaw"

    def __init__(self, wheelbase: float = 0.33, max_steer: float = 0.6):
        def number(v):
            return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

        if not (number(wheelbase) and wheelbase > 0):
            raise ValueError(f"bicycle wheelbase must be a number > 0, got {wheelbase!r}")
        if not (number(max_steer) and 0 < max_steer < math.pi / 2):
            raise ValueError(f"bicycle max_steer must be in (0, pi/2) rad, got {max_steer!r}")
        self.wheelbase, self.max_steer = float(wheelbase), float(max_steer)

    @property
    def goal_dims(self):
        return (0, 1)

    def field_state(self, position, heading: float) -> np.ndarray:
        """(x1, x2, theta, delta): the heading after the position; the wheels straight."""
        return np.array([float(position[0]), float(position[1]), float(heading), 0.0])

    @property
    def turning_radius(self) -> float:
        """The tightest turn's radius, L / tan(max_steer)."""
        return self.wheelbase / math.tan(self.max_steer)

    def batched_plant(self, input_gain: float):
        if type(self) is not KinematicBicycle:  # a subclass may change the dynamics
            return None
        from cdfbench.model.systems import plants

        return plants.plant(plants.BICYCLE, input_gain, wheelbase=self.wheelbase,
                            max_steer=self.max_steer)  # fmt: skip

    def spec(self):
        return {"name": self.name, "wheelbase": self.wheelbase, "max_steer": self.max_steer}

    def f(self, x):
        return np.zeros(4)

    def g(self, x):
        c, s = math.cos(x[2]), math.sin(x[2])
        return np.array([[c, 0.0], [s, 0.0], [math.tan(x[3]) / self.wheelbase, 0.0], [0.0, 1.0]])

    def project(self, x):
        """The steering stop: delta clipped to +-max_steer."""
        if abs(x[3]) <= self.max_steer:
            return x
        x = np.array(x, dtype=float)
        x[3] = min(max(x[3], -self.max_steer), self.max_steer)
        return x

    def state_problem(self, x):
        if abs(x[3]) > self.max_steer:
            return f"its steering angle {x[3]:g} is past the limit max_steer = {self.max_steer:g}"
        return ""

    def div_f(self, x):
        return 0.0

    def div_g(self, x):
        return np.zeros(2)

    def jacobians(self, x, u):
        c, s = math.cos(x[2]), math.sin(x[2])
        A = np.zeros((4, 4))
        A[0, 2] = -u[0] * s
        A[1, 2] = u[0] * c
        A[2, 3] = u[0] / (self.wheelbase * math.cos(x[3]) ** 2)
        return A, self.g(x)

    def __repr__(self):
        return f"KinematicBicycle(wheelbase={self.wheelbase:g}, max_steer={self.max_steer:g})"
