r"""A high-order CBF with a relaxed CLF for the double integrator (Xiao and Belta 2019;
with linear class-K functions it is the exponential CBF of Nguyen and Sreenath 2016).

For a circle, h = ||p - c||^2 - r^2 has relative degree two: h' = 2 (p - c).v carries no
input, h'' = 2 ||v||^2 + 2 (p - c).u does. With psi_1 = h' + gamma_1 h the HOCBF row is
psi_1' + gamma_2 psi_1 >= 0, i.e.

.. math::

    -2 (p - c)^\top u \le 2\|v\|^2 + (\gamma_1 + \gamma_2)\, h' + \gamma_1 \gamma_2\, h,

the exponential CBF with K_alpha = [gamma_1 gamma_2, gamma_1 + gamma_2]. The CLF row, cost,
box, hand-over and fallback are CLF-CBF-QP's (:class:`baselines.clf_cbf_qp.CLFCBFQP`):
V = e^T P e with P the 4-D LQR's, min ||u - u_ref||^2 + p delta^2. The rows are built in
numpy for qpsolvers, or compiled (:mod:`baselines.cbf_qp_law`) for ``cbf_exact``.
"""

from __future__ import annotations

import math

import numpy as np
import qpsolvers

from cdfbench.controllers.base import check_number
from cdfbench.controllers.qp_base import NOMINAL_GAIN_RANGE
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import ControllerError, ParameterError
from cdfbench.model.obstacles import Sphere
from cdfbench.model.systems import DoubleIntegrator
from cdfbench.solvers.cbf_exact import UNCONTROLLED

from . import cbf_qp_law
from .clf_cbf_qp import CLFCBFQP


class HOCBF(CLFCBFQP):
    """CLF-CBF-QP with the second-order (HOCBF / exponential) barrier rows of the module
    docstring.

    Args:
        gamma1, gamma2: the two linear class-K gains [1/s] (psi_1 = h' + gamma1 h).
        c, p, eta, u_min, u_max, P, Q, R, fallback, ...: as CLF-CBF-QP.
    """

    name = "hocbf"
    spec = ControllerSpec(
        tuning={"gamma1": (0.1, 10.0), "gamma2": (0.1, 10.0), "c": (0.01, 2.0),
                "p": (1.0, 1000.0), "nominal_gain": NOMINAL_GAIN_RANGE},
        colour="#882255", dash=(0, (2, 1)), family="barrier", in_study=True,
        batched="any solver", batched_max_inputs=2,
    )  # fmt: skip
    dropped_parameters = ("gamma",)  # CLF-CBF-QP's first-order gain: gamma1, gamma2 here

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, DoubleIntegrator)

    @classmethod
    def applies_to_obstacles(cls, obstacles, system) -> bool:
        positions = tuple(range(getattr(system, "n", 0)))
        return all(type(ob) is Sphere and ob.dims == positions for ob in obstacles)

    def __init__(self, solver: str, *, gamma1: float = 1.0, gamma2: float = 1.0, **options):
        if "gamma" in options:
            raise ParameterError(f"{self.name} has gamma1 and gamma2, not gamma")
        super().__init__(solver, **options)
        self.gamma1 = check_number(self.name, "gamma1", gamma1)
        self.gamma2 = check_number(self.name, "gamma2", gamma2)

    def params(self) -> dict:
        found = super().params() | {"gamma1": self.gamma1, "gamma2": self.gamma2}
        found.pop("gamma")
        return found

    def reset(self, scenario) -> None:
        system = scenario.system
        positions = tuple(range(getattr(system, "n", 0)))
        for ob in scenario.grown_obstacles:
            if not (type(ob) is Sphere and ob.dims == positions):
                raise ControllerError(f"{self.name} takes circles on the position only, got {ob!r}")
        super().reset(scenario)

    def law_parameters(self) -> dict:
        return {**super().law_parameters(), "kind": cbf_qp_law.HOCBF, "gamma": self.gamma1,
                "gamma2": self.gamma2}  # fmt: skip

    def build_qp(self, t, x):
        """Variables [u, delta]; rows: the CLF, then one HOCBF row per obstacle."""
        m = self.n_u
        f, g = self.system.f(x), self.system.g(x)
        e = x - self.target
        grad_V = 2.0 * self.P @ e
        rows = [np.concatenate([grad_V @ g, [-1.0]])]
        rhs = [-(grad_V @ f) - self.c * (e @ self.P @ e)]
        p = x[:m]
        self._uncontrolled, self._barrier_min = 0, math.inf
        velocities = self.obstacle_velocities(self.scenario, m)  # zero unless the time term
        for ob, w in zip(self.scenario.grown_obstacles, velocities, strict=True):
            d = p - ob.center
            v = x[m:] - w  # relative to the obstacle
            h = float(d @ d - ob.radius**2)
            h_dot = 2.0 * float(d @ v)
            if np.linalg.norm(2.0 * d) < UNCONTROLLED:
                self._uncontrolled += 1
            rows.append(np.concatenate([-2.0 * d, [0.0]]))
            gain = self.gamma1 * self.gamma2
            rhs.append(2.0 * float(v @ v) + (self.gamma1 + self.gamma2) * h_dot + gain * h)
            self._barrier_min = min(self._barrier_min, h)
        P = np.diag(np.concatenate([np.ones(m), [self.p]]))
        q = np.concatenate([-self.lqr(x), [0.0]])
        lb = np.concatenate([self.u_min, [0.0]])
        ub = np.concatenate([self.u_max, [np.inf]])
        problem = qpsolvers.Problem(P, q, np.array(rows), np.array(rhs), lb=lb, ub=ub)
        return problem, np.arange(1, len(rows))


class HOCBFTimeTerm(HOCBF):
    """HOCBF with a moving circle: h' and h'' use the robot's velocity relative to the
    obstacle's w_k, h' = 2 (p - o_k).(v - w_k), h'' = 2 ||v - w_k||^2 + 2 (p - o_k).u, which
    holds while w_k is constant (its rate over a step is left out: exact for constant
    velocity, decision H23). On a static scene it is HOCBF; it runs with HOCBF's tuned
    parameters."""

    name = "hocbf_tv"
    time_term = True
    spec = ControllerSpec(
        tuning=HOCBF.spec.tuning, colour="#882255", dash=(0, (5, 1, 1, 1)),
        family="barrier variant", in_grid=False, batched="any solver", batched_max_inputs=2,
        time_term_of="hocbf",
    )  # fmt: skip
