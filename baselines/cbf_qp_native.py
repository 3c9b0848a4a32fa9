"""A CBF-QP on the Dubins car's own inputs, with a second-order barrier on its position.

The car-native row of the comparison (docs/decisions.md, B4): the other controllers drive
the car through the heading law.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import qpsolvers

from cdfbench.controllers.base import QPStatus, StepInfo, check_number, handover_radius
from cdfbench.controllers.heading import HeadingLaw
from cdfbench.controllers.qp_base import QPController
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import CdfbenchError
from cdfbench.model.lqr import compute_lqr
from cdfbench.model.systems import DubinsCar, SingleIntegrator
from cdfbench.solvers.cbf_exact import (
    cold_start,
    row_violation,
    solve_relaxed_qp,
    solve_small_qp,
)

from . import cbf_qp_native_law as law
from .clf_cbf_qp import EXACT, dense_rows, infeasible_step, over_max_soft


class CBFQPNative(QPController):
    r"""A CBF-QP on the Dubins car's own state, with a second-order barrier.

    The car's speed becomes a state of the controller (v_{k+1} = v_k + a dt, 0 <= v <= v_max)
    and the QP decides the acceleration a and the turn rate omega. With
    d_k = ||p - o_k||^2 - r_k^2 (= c_k) and B_k = d_k' + gamma0 d_k, the rows are
    B_k' + gamma1 B_k >= 0, where

        d'' = 2 v^2 + 2 a (p - o).e_theta + 2 v omega (p - o).e_theta_perp.

    The nominal (a_ref, omega_ref) tracks the planar LQR through the same heading law as
    the other controllers (the scenario's [heading] table; ``k``, ``omega_max``, ``v_max``
    override it): omega_ref from the law, a_ref = k_v (v_ref - v). There is no CLF:
    this is a safety filter on that nominal, the car-native row of the comparison.

    The cost is w_a (a - a_ref)^2 + w_omega (omega - omega_ref)^2 with, by default, each
    input measured against its bound, w_a = 1 / a_max^2 and w_omega = 1 / omega_max^2: a
    dimensionless cost in which a full brake and a full turn cost the same (the identity,
    mixing m/s^2 with rad/s, made braking 6x cheaper than turning and deadlocked the car
    in front of the paper's first obstacle; docs/decisions.md B4). gamma0 and gamma1 [1/s]
    are the two class-K (linear) gains of the second-order barrier. Within ``eta`` of the
    target (default: the scenario's ``handover_radius``, as for every controller) the nominal
    is applied unfiltered: the common hand-over.
    """

    name = "cbf_qp_native"
    spec = ControllerSpec(
        tuning={"gamma0": (0.1, 5.0), "gamma1": (0.1, 5.0), "k_v": (0.5, 20.0)},
        colour="#CC79A7", dash=":", family="barrier", in_study=True, batched="own solver",
    )  # fmt: skip
    drives_car_directly = True
    extra_solvers = (EXACT,)

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, DubinsCar)

    def __init__(
        self,
        solver: str,
        *,
        gamma0: float = 1.0,
        gamma1: float = 1.0,
        a_max: float = 4.0,
        k_v: float = 5.0,
        k: float | None = None,
        omega_max: float | None = None,
        v_max: float | None = None,
        weight_a: float | None = None,
        weight_omega: float | None = None,
        eta: float | None = None,
        **qp_options,
    ):
        super().__init__(solver, **qp_options)
        for key, value in dict(gamma0=gamma0, gamma1=gamma1, a_max=a_max, k_v=k_v).items():
            setattr(self, key, check_number(self.name, key, value))
        # None: the scenario's heading law (k, omega_max, v_max) and the bound-scaled weights
        given = dict(k=k, omega_max=omega_max, v_max=v_max, weight_a=weight_a,
                     weight_omega=weight_omega)  # fmt: skip
        self._given = {
            key: None if value is None else check_number(self.name, key, value)
            for key, value in given.items()
        }
        for key, value in self._given.items():
            setattr(self, key, value)
        self._eta = None if eta is None else check_number(self.name, "eta", eta, strict=False)
        self.eta = self._eta  # the scenario's hand-over radius once reset, if None
        self.n_u = 2

    def params(self) -> dict:
        return {
            "gamma0": self.gamma0,
            "gamma1": self.gamma1,
            "a_max": self.a_max,
            "k_v": self.k_v,
            "weight_a": self.weight_a,
            "weight_omega": self.weight_omega,
            "heading_k": self.k,
            "omega_max": self.omega_max,
            "v_max": self.v_max,
            "heading_speed": getattr(getattr(self, "heading", None), "speed", None),
            "eta": self.eta,
            "fallback": self.fallback,
        }

    def reset(self, scenario) -> None:
        self.scenario, self.dt = scenario, scenario.control_step  # its speed's integration
        self.eta = handover_radius(self._eta, scenario)
        self.target = np.asarray(scenario.target, dtype=float)
        self.planar_lqr = compute_lqr(SingleIntegrator(2), scenario.target)
        own = {key: self._given[key] for key in ("k", "omega_max", "v_max")}
        law = {**dict(scenario.heading), **{k: v for k, v in own.items() if v is not None}}
        self.heading = HeadingLaw(_Planar(self.planar_lqr, scenario), **law)
        self.heading.reset(scenario)
        self.k, self.omega_max, self.v_max = (
            self.heading.k,
            self.heading.omega_max,
            self.heading.v_max,
        )
        weight_a, weight_omega = self._given["weight_a"], self._given["weight_omega"]
        self.weight_a = 1.0 / self.a_max**2 if weight_a is None else weight_a
        self.weight_omega = 1.0 / self.omega_max**2 if weight_omega is None else weight_omega
        self.v = 0.0
        self.u_min = np.array([-self.a_max, -self.omega_max])
        self.u_max = np.array([self.a_max, self.omega_max])
        self.reset_fallback_state()
        self._law = None  # the compiled step's record, for circles with cbf_exact
        if self.solver == EXACT:
            self._reset_exact(scenario)

    def _reset_exact(self, scenario) -> None:
        from cdfbench.solvers.packed_scene import sphere_arrays

        rows = len(scenario.grown_obstacles) + 6  # the obstacles, the two speed limits, the box
        self._small = (np.empty(2), np.empty(2), np.empty((rows, 2)), np.empty(rows),
                       np.empty(2))  # fmt: skip
        self._warm = cold_start()
        spheres = sphere_arrays(scenario.grown_obstacles, 2)
        if spheres is not None:  # else build_qp's rows, solved by cbf_exact (_dense_step)
            centres, r2, rs2 = spheres
            obs = np.ascontiguousarray(np.hstack([centres, r2[:, None], rs2[:, None]]))
            box = (np.asarray(b, dtype=float).copy() for b in (scenario.u_min, scenario.u_max))
            self._law = law.NativeLaw(
                gamma0=self.gamma0, gamma1=self.gamma1, weight_a=self.weight_a,
                weight_omega=self.weight_omega, a_max=self.a_max, omega_max=self.omega_max,
                v_max=self.v_max, dt=self.dt, eta=self.eta, relax_weight=self.relax_weight,
                k_v=self.k_v, obs=obs, target=self.target[:2].copy(),
                K=np.ascontiguousarray(self.planar_lqr.K), u_eq=self.planar_lqr.u_eq,
                lo=next(box), hi=next(box),
            )  # fmt: skip
        self._work = (*self._small, self._warm)

    def batched_law(self, scenario):
        if not (self.solver == EXACT and self.fallback == "relaxed" and not self.strict):
            raise CdfbenchError(
                f"the batched path runs {self.name} with {EXACT} and the 'relaxed' "
                "fallback (not strict) only"
            )
        return self._law

    def batched_drive(self, scenario):
        from cdfbench.controllers.heading_law import heading_record

        return heading_record(self.heading, scenario)  # its nominal's, filtered by the law

    def reference(self, x):
        return self._reference

    def build_qp(self, t, x):
        p, theta, v = x[:2], x[2], self.v
        e_theta = np.array([math.cos(theta), math.sin(theta)])
        e_perp = np.array([-math.sin(theta), math.cos(theta)])
        rows, rhs = [], []
        self._uncontrolled, self._barrier_min = 0, math.inf
        for ob in self.scenario.grown_obstacles:
            r = p - ob.center[:2]
            d = float(ob.c(x))
            d_dot = 2.0 * v * (r @ e_theta)
            coeff = np.array([2.0 * (r @ e_theta), 2.0 * v * (r @ e_perp)])
            if np.linalg.norm(coeff) < 1e-9:
                self._uncontrolled += 1
            # d'' + (gamma0 + gamma1) d' + gamma0 gamma1 d >= 0
            rows.append(-coeff)
            rhs.append(
                2.0 * v**2 + (self.gamma0 + self.gamma1) * d_dot + self.gamma0 * self.gamma1 * d
            )
            self._barrier_min = min(self._barrier_min, d)
        relaxable = np.arange(len(rows))
        # keep 0 <= v + a dt <= v_max
        rows += [np.array([-1.0, 0.0]), np.array([1.0, 0.0])]
        rhs += [v / self.dt, (self.v_max - v) / self.dt]
        W = np.diag([self.weight_a, self.weight_omega])
        problem = qpsolvers.Problem(
            W, -W @ self._reference, np.array(rows), np.array(rhs), lb=self.u_min, ub=self.u_max
        )
        return problem, relaxable

    def control(self, t, x):
        x = self.check_state(x, 3)
        (v_ref, omega_ref), _ = self.heading.control(t, x)
        self._reference = np.array([self.k_v * (v_ref - self.v), omega_ref])
        if self._law is not None:
            (a, omega), info = self._exact_step(t, x)
        elif self.solver == EXACT and np.linalg.norm(x[:2] - self.target) > self.eta:
            (a, omega), info = self._dense_step(t, x)
        elif np.linalg.norm(x[:2] - self.target) <= self.eta:  # the hand-over: the nominal
            a, omega = self._finish(self._reference)
            info = StepInfo(QPStatus.NO_QP, self.solver, mode="local")
            self._uncontrolled, self._barrier_min = 0, math.inf
        else:
            (a, omega), info = self.solve_step(t, x)
        self.v = float(min(max(self.v + a * self.dt, 0.0), self.v_max))  # as the batched loop
        return np.array([self.v, omega]), replace(
            info,
            uncontrolled_rows=self._uncontrolled,
            barrier_min=self._barrier_min,
            design_u=(float(a), float(omega)),
        )

    def _exact_step(self, t, x):
        """The compiled rows and exact solve (:func:`~baselines.cbf_qp_native_law.native_step`);
        over MAX_SOFT obstacles an infeasible QP's relaxed form goes to qpsolvers
        (:func:`~baselines.clf_cbf_qp.over_max_soft`)."""
        u = np.empty(2)
        start = time.perf_counter_ns()
        status, relaxation, violation, barrier_min, uncontrolled = law.native_step(
            x, self.v, self._reference, self._law, self._work, u
        )
        elapsed = (time.perf_counter_ns() - start) * 1e-9
        self._uncontrolled, self._barrier_min = uncontrolled, barrier_min
        if status in (law.OPTIMAL, law.RELAXED):
            self.last_solution = self._small[4].copy()
        if status == law.LOCAL:
            self._uncontrolled, self._barrier_min = 0, math.inf
            self._previous_u = u
            return u, StepInfo(QPStatus.NO_QP, EXACT, mode="local")
        if status == law.OPTIMAL:
            self._previous_u = u
            return u, StepInfo(QPStatus.OPTIMAL, EXACT, 0.0, elapsed, violation=violation)
        if status == law.UNSOLVED:
            return over_max_soft(self, t, x, {})
        return infeasible_step(self, t, x, u, relaxation, violation, 0.0, elapsed, {})

    def _dense_step(self, t, x):
        """Shapes the compiled rows do not cover: :meth:`build_qp`'s QP, solved by cbf_exact
        (the relaxed QP on the obstacle rows when it has no solution)."""
        H, q, G, h, w = self._small
        start = time.perf_counter_ns()
        problem, relaxable = self.build_qp(t, x)
        dense_rows(problem, H, q, G, h)
        found = solve_small_qp(H, q, G, h, w, self._warm)
        n_soft = len(relaxable)
        relaxation = 0.0 if found else solve_relaxed_qp(H, q, G, h, 0, n_soft, self.relax_weight, w)
        elapsed = (time.perf_counter_ns() - start) * 1e-9
        if relaxation < 0:
            return over_max_soft(self, t, x, {})
        self.last_solution = w.copy()
        violation = row_violation(G, h, w, 0, 0 if found else n_soft)
        if found:
            info = StepInfo(QPStatus.OPTIMAL, EXACT, 0.0, elapsed, violation=violation)
            return self._finish(w.copy()), info
        return infeasible_step(self, t, x, w.copy(), relaxation, violation, 0.0, elapsed, {})

    def _finish(self, u):
        u = np.clip(np.asarray(u, dtype=float), self.u_min, self.u_max)
        self._previous_u = u
        return u


class _Planar:
    """The planar LQR u = -K (p - p_T), clipped to the scenario's bounds (nominal only)."""

    name = "planar_lqr"

    def __init__(self, lqr, scenario):
        self.lqr, self.u_min, self.u_max = lqr, scenario.u_min, scenario.u_max

    def reset(self, scenario):
        pass

    def control(self, t, p):
        u = np.clip(self.lqr(p), self.u_min, self.u_max)
        return u, StepInfo(QPStatus.NO_QP, mode="closed_form")
