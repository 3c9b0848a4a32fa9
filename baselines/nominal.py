"""The nominal alone: the LQR clipped to the box, with no safety (the cost of safety's
reference row)."""

from __future__ import annotations

import time

import numpy as np

from cdfbench.controllers.base import Controller, QPStatus, StepInfo
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import ControllerError
from cdfbench.model.lqr import compute_lqr

from .closed_form_laws import NOMINAL, NONFINITE, closed_form_control


class Nominal(Controller):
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
        self.law = np.array([float(NOMINAL), 0.0, 0.0])
        self.obs = np.zeros((0, self.system.n_x + 2))

    def compiled_law(self):
        args = (self.law, self.obs, self.target, self.K, self.lqr.u_eq, self.lo, self.hi)
        return closed_form_control, args

    def control(self, t, x):
        n = self.system.n_x
        if type(x) is not np.ndarray or x.dtype != np.float64 or x.shape != (n,):
            x = np.asarray(x, dtype=float)
            if x.shape != (n,):
                raise ControllerError(f"nominal got a state it cannot use: {x}")
        u = np.empty(self.system.n_u)
        start = time.perf_counter_ns()
        mode = closed_form_control(x, self.law, self.obs, self.target, self.K, self.lqr.u_eq,
                                   self.lo, self.hi, u)  # fmt: skip
        elapsed = (time.perf_counter_ns() - start) * 1e-9
        if mode == NONFINITE:
            raise ControllerError(f"nominal got a state it cannot use: {x}")
        return u, StepInfo(QPStatus.NO_QP, None, build_time=elapsed, mode="closed_form")

    def control_many(self, X) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        E = X - self.target
        return np.clip(self.lqr.u_eq - E @ self.lqr.K.T, self.lo, self.hi)
