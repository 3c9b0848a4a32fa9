"""Duffing oscillator of the paper's Section V-A, with damping as a parameter."""

from __future__ import annotations

import numpy as np

from cdfbench.model.systems.base import ControlAffineSystem


class Duffing(ControlAffineSystem):
    r"""x1' = x2,  x2' = x1 - x1^3 - d x2 + u  (the paper uses d = 0.1)."""

    name = "duffing"
    in_study = True
    n_x = 2
    n_u = 1

    def __init__(self, damping: float = 0.1):
        self.damping = float(damping)

    def batched_plant(self, input_gain: float):
        if type(self) is not Duffing:  # a subclass may change the dynamics
            return None
        from cdfbench.model.systems import plants

        return plants.plant(plants.DUFFING, input_gain, damping=self.damping)

    def spec(self):
        return {"name": self.name, "damping": self.damping}

    def f(self, x):
        return np.array(
            [x[1], x[0] - x[0] * x[0] * x[0] - self.damping * x[1]]
        )  # x*x*x: as compiled

    def g(self, x):
        return np.array([[0.0], [1.0]])

    def div_f(self, x):
        return -self.damping

    def div_g(self, x):
        return np.zeros(1)

    def jacobians(self, x, u):
        A = np.array([[0.0, 1.0], [1.0 - 3.0 * x[0] ** 2, -self.damping]])
        return A, self.g(x)

    def __repr__(self):
        return f"Duffing(damping={self.damping})"
