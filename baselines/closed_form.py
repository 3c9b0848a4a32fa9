"""What the closed-form baselines share: the hand-over, the bound, the packed scene, and
one compiled kernel per law (:mod:`baselines.closed_form_laws`) for both paths."""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np

from cdfbench.controllers.base import (
    Controller,
    QPStatus,
    StepInfo,
    bound_step,
    check_number,
    handover_radius,
    is_plain_state,
)
from cdfbench.exceptions import ControllerError
from cdfbench.model.lqr import compute_lqr
from cdfbench.model.systems import SingleIntegrator
from cdfbench.solvers.packed_scene import sphere_arrays

from .closed_form_laws import MODES, NONFINITE, closed_form_control, closed_form_law


class ClosedFormStep:
    """``control()`` and ``compiled_law()`` of a controller whose law is a
    :func:`~baselines.closed_form_laws.closed_form_control` kind, once its ``reset`` has set
    ``obs``, ``target``, ``K``, ``lqr``, ``lo``, ``hi`` and ``system`` and called
    :meth:`pack`."""

    def pack(self, kind: int, **fields) -> None:
        """The law's record (:data:`~baselines.closed_form_laws.ClosedFormLaw`), once
        ``reset`` has set what it reads; ``fields``: the kind's named parameters."""
        self.law = closed_form_law(kind, self.obs, self.target, K=self.K, u_eq=self.lqr.u_eq,
                                   lo=self.lo, hi=self.hi, **fields)  # fmt: skip
        self._bound = None  # the compiled step bound to it (controllers.base.bound_step)

    def compiled_law(self):
        return closed_form_control, (self.law,)

    def batched_law(self, scenario):
        return self.law

    def control(self, t, x):
        n = self.system.n_x
        if not is_plain_state(x, n):
            x = np.ascontiguousarray(x, dtype=float)
            if x.shape != (n,):
                raise ControllerError(f"{self.name} got a state it cannot use: {x}")
        u = np.empty(self.system.n_u)
        start = time.perf_counter_ns()
        if self._bound is None:  # the first step after reset binds the compiled step
            self._bound, mode = bound_step(closed_form_control, (self.law,), x, u)
        else:
            mode = self._bound(x, u)
        elapsed = (time.perf_counter_ns() - start) * 1e-9
        if mode == NONFINITE:
            raise ControllerError(f"{self.name} got a state it cannot use: {x}")
        return u, StepInfo(QPStatus.NO_QP, None, build_time=elapsed, mode=MODES[mode])


class ClosedFormController(ClosedFormStep, Controller):
    """Base of the closed-form laws on a single integrator among sphere obstacles.

    Within ``goal_radius`` of the target the LQR takes over (the scenario's
    ``handover_radius`` by default, as for every controller); elsewhere the law's velocity is
    rescaled so that max_i |u_i| <= ``u_bound`` with its direction kept (as grad rho does;
    by default the largest symmetric box inside the scenario's).
    Subclasses give the law's kind and parameters (:meth:`law_parameters`).
    """

    kind: ClassVar[int]
    speed_regime = "saturated"  # the law's tuned gain, rescaled to the input bound

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, SingleIntegrator)

    @classmethod
    def applies_to_obstacles(cls, obstacles, system) -> bool:
        return sphere_arrays(obstacles, system.n_x) is not None

    def __init__(self, *, goal_radius: float | None = None, u_bound: float | None = None):
        self._goal_radius = None
        if goal_radius is not None:
            self._goal_radius = check_number(self.name, "goal_radius", goal_radius, strict=False)
        self.goal_radius = self._goal_radius  # the scenario's hand-over radius once reset
        self._u_bound = None if u_bound is None else check_number(self.name, "u_bound", u_bound)

    def law_parameters(self, scenario) -> dict:
        """The law's named parameters (fields of
        :data:`~baselines.closed_form_laws.ClosedFormLaw`) beyond the hand-over and bound."""
        raise NotImplementedError

    def reset(self, scenario) -> None:
        if not self.applies_to(scenario.system):
            raise ControllerError(f"{self.name} is defined for single integrators only")
        spheres = sphere_arrays(scenario.grown_obstacles, scenario.system.n_x)
        if spheres is None:
            raise ControllerError(f"{self.name} is defined among circle/sphere obstacles only")
        centres, r2, rs2 = spheres
        self.obs = np.ascontiguousarray(np.hstack([centres, r2[:, None], rs2[:, None]]))
        self.system = scenario.system
        self.target = np.asarray(scenario.target, dtype=float)
        self.lqr = compute_lqr(self.system, self.target)
        self.K = np.ascontiguousarray(self.lqr.K)
        self.goal_radius = handover_radius(self._goal_radius, scenario)
        box = min(np.min(scenario.u_max), np.min(-np.asarray(scenario.u_min)))  # symmetric inside
        self.u_bound = float(box if self._u_bound is None else self._u_bound)
        self.lo, self.hi = np.asarray(scenario.u_min, float), np.asarray(scenario.u_max, float)
        self.pack(self.kind, radius=self.goal_radius, bound=self.u_bound,
                  **self.law_parameters(scenario))  # fmt: skip

    def control_many(self, X) -> np.ndarray:
        """:meth:`control` at every row of X (the diagnosis maps the law over a grid)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        U = np.empty((X.shape[0], self.system.n_u))
        for i, x in enumerate(X):
            mode = closed_form_control(x, self.law, U[i])
            if mode == NONFINITE:
                U[i] = np.nan
        return U
