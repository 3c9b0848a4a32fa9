"""The nominal alone: the LQR clipped to the box, with no safety (the cost of safety's
reference row)."""

from __future__ import annotations

import numpy as np

from cdfbench.controllers.base import Controller
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.model.lqr import compute_lqr

from .closed_form import ClosedFormStep
from .closed_form_laws import NOMINAL


class Nominal(ClosedFormStep, Controller):
    """u = clip(u_eq - K (x - x_T), u_min, u_max), the LQR every other controller tracks
    or hands over to; it ignores the obstacles. No parameters: its Q = R = I LQR is the
    nominal of the comparison (a car gets it through the heading law)."""

    name = "nominal"
    spec = ControllerSpec(
        tuning={},  # nothing to tune: its one configuration is the LQR
        colour="#000000", dash=(0, (6, 2)), family="reference", in_study=True,
        batched="any solver",
    )  # fmt: skip
    speed_regime = "nominal"

    def reset(self, scenario) -> None:
        self.system = scenario.system
        self.target = np.asarray(scenario.target, dtype=float)
        self.lqr = compute_lqr(self.system, self.target)
        self.K = np.ascontiguousarray(self.lqr.K)
        self.lo, self.hi = np.asarray(scenario.u_min, float), np.asarray(scenario.u_max, float)
        self.obs = np.zeros((0, self.system.n_x + 2))
        self.pack(NOMINAL)

    def follow(self, snapshot) -> None:
        """The obstacles moved: nothing to do, it ignores them."""

    def control_many(self, X) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        E = X - self.target
        return np.clip(self.lqr.u_eq - E @ self.lqr.K.T, self.lo, self.hi)
