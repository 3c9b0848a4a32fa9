"""Dubins car (unicycle) of the paper's Section V-B: state (x1, x2, theta), input (v, omega)."""

from __future__ import annotations

import numpy as np

from cdfbench.model.systems.base import ControlAffineSystem
from cdfbench.model.systems.integrator import SingleIntegrator


class DubinsCar(ControlAffineSystem):
    r"""x1' = v cos(theta), x2' = v sin(theta), theta' = omega.

    The goal and the obstacles live in the plane (x1, x2). The paper controls the car by
    designing a single-integrator control on the plane and mapping it to (v, omega) with a
    heading law (:class:`cdfbench.controllers.heading.HeadingLaw`); :attr:`planar_model`
    is that single integrator.
    """

    name = "dubins"
    in_study = True
    n_x = 3
    goal_is_position = True
    n_u = 2
    planar_model = SingleIntegrator(2)
    drive_law = "cdfbench.controllers.heading:HeadingLaw"

    @property
    def goal_dims(self):
        return (0, 1)

    def field_state(self, position, heading: float) -> np.ndarray:
        """(x1, x2, theta): the heading after the position."""
        return np.array([float(position[0]), float(position[1]), float(heading)])

    def batched_plant(self, input_gain: float):
        if type(self) is not DubinsCar:  # a subclass may change the dynamics
            return None
        from cdfbench.model.systems import plants

        return plants.plant(plants.CAR, input_gain)

    def f(self, x):
        return np.zeros(3)

    def g(self, x):
        c, s = np.cos(x[2]), np.sin(x[2])
        return np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])

    def div_f(self, x):
        return 0.0

    def div_g(self, x):
        # d(cos theta)/dx1 + d(sin theta)/dx2 = 0, and d(1)/dtheta = 0
        return np.zeros(2)

    def jacobians(self, x, u):
        c, s = np.cos(x[2]), np.sin(x[2])
        A = np.zeros((3, 3))
        A[0, 2] = -u[0] * s
        A[1, 2] = u[0] * c
        return A, self.g(x)
