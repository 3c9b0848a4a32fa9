"""n-dimensional single integrator x' = u, the model of Zheng et al. and of the Dubins plane."""

from __future__ import annotations

import numpy as np

from cdfbench.model.systems.base import ControlAffineSystem


class SingleIntegrator(ControlAffineSystem):
    """x' = u with x, u in R^n; no drift, so div f = 0 and div g_i = 0."""

    name = "single_integrator"
    in_study = True
    goal_is_position = True

    def __init__(self, n: int = 2):
        if int(n) < 1:
            raise ValueError(f"single integrator dimension must be >= 1, got {n}")
        self.n_x = self.n_u = int(n)

    def batched_plant(self, input_gain: float):
        if type(self) is not SingleIntegrator:  # a subclass may change the dynamics
            return None
        from cdfbench.model.systems import plants

        return plants.plant(plants.SINGLE_INTEGRATOR, input_gain)

    def spec(self):
        return {"name": self.name, "n": self.n_x}

    def f(self, x):
        return np.zeros(self.n_x)

    def g(self, x):
        return np.eye(self.n_x)

    def dynamics(self, x, u):
        return np.asarray(u, dtype=float).copy()

    def div_f(self, x):
        return 0.0

    def div_g(self, x):
        return np.zeros(self.n_u)

    def jacobians(self, x, u):
        return np.zeros((self.n_x, self.n_x)), np.eye(self.n_x)

    def __repr__(self):
        return f"SingleIntegrator(n={self.n_x})"
