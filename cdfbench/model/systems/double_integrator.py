"""The planar double integrator p'' = u: the relative-degree-two test of position barriers."""

from __future__ import annotations

import numpy as np

from cdfbench.model.systems.base import ControlAffineSystem


class DoubleIntegrator(ControlAffineSystem):
    """x = (p, v) in R^(2n), p' = v, v' = u: f = (v, 0), g = (0; I).

    div f = 0 (f's i-th component does not depend on x_i) and g is constant, so div g = 0.
    Obstacles act on the position coordinates (dims 0..n-1); the target is a position at
    rest, so every coordinate is a goal coordinate (arriving means stopping there).
    """

    name = "double_integrator"
    in_study = True

    def __init__(self, n: int = 2):
        if int(n) < 1:
            raise ValueError(f"double integrator dimension must be >= 1, got {n}")
        self.n = int(n)
        self.n_x, self.n_u = 2 * self.n, self.n

    @property
    def position_dims(self) -> tuple[int, ...]:
        return tuple(range(self.n))

    def batched_plant(self, input_gain: float):
        if type(self) is not DoubleIntegrator:  # a subclass may change the dynamics
            return None
        from cdfbench.model.systems import plants

        return plants.plant(plants.DOUBLE_INTEGRATOR, input_gain)

    def spec(self):
        return {"name": self.name, "n": self.n}

    def f(self, x):
        x = np.asarray(x, dtype=float)
        return np.concatenate([x[self.n :], np.zeros(self.n)])

    def g(self, x):
        return np.vstack([np.zeros((self.n, self.n)), np.eye(self.n)])

    def dynamics(self, x, u):
        x = np.asarray(x, dtype=float)
        return np.concatenate([x[self.n :], np.asarray(u, dtype=float)])

    def div_f(self, x):
        return 0.0

    def div_g(self, x):
        return np.zeros(self.n_u)

    def jacobians(self, x, u):
        A = np.zeros((self.n_x, self.n_x))
        A[: self.n, self.n :] = np.eye(self.n)
        return A, self.g(x)

    def __repr__(self):
        return f"DoubleIntegrator(n={self.n})"
