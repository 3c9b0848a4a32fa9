"""The density-gradient controller of Zheng et al. (RA-L 2023): u = k grad rho."""

from __future__ import annotations

import time

import numpy as np

from cdfbench.controllers.base import (
    Controller,
    QPStatus,
    StepInfo,
    check_number,
    handover_radius,
    move_packed,
)
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import ControllerError
from cdfbench.model.density import Density, bump
from cdfbench.model.lqr import compute_lqr
from cdfbench.model.systems import SingleIntegrator
from cdfbench.solvers.packed_scene import sphere_arrays

from . import density_gradient_law as law


class DensityGradient(Controller):
    """u = k grad rho for x' = u, rescaled so that max_i |u_i| <= bound (direction kept).

    The density is QP-CDF's (same obstacles, P from the same LQR, which is the identity for
    the single integrator, so V = ||x - x_T||^2 as in Zheng et al.). Inside ``goal_radius``
    the LQR takes over, as in the authors' scripts.

    Args:
        k: gain.
        alpha: density exponent.
        goal_radius: radius of the LQR region (default: the scenario's ``handover_radius``,
            as for every controller).
        u_bound: bound on max_i |u_i| (default: the scenario's u_max).
    """

    name = "grad_rho"
    spec = ControllerSpec(
        tuning={"k": (10.0, 20000.0), "alpha": (0.05, 20.0)},
        colour="#009E73", dash="-.", family="density", in_study=True, batched="any solver",
    )  # fmt: skip
    speed_regime = "saturated"

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, SingleIntegrator)

    def __init__(
        self,
        *,
        k: float = 80.0,
        alpha: float = 0.2,
        goal_radius: float | None = None,
        u_bound: float | None = None,
    ):
        self.k = check_number(self.name, "k", k)
        self.alpha = check_number(self.name, "alpha", alpha)
        self._goal_radius = goal_radius
        if goal_radius is not None:
            self._goal_radius = check_number(self.name, "goal_radius", goal_radius, strict=False)
        self.goal_radius = self._goal_radius  # the scenario's hand-over radius once reset
        self._u_bound = None if u_bound is None else check_number(self.name, "u_bound", u_bound)

    def params(self) -> dict:
        return {"k": self.k, "alpha": self.alpha, "goal_radius": self.goal_radius}

    def reset(self, scenario) -> None:
        if not self.applies_to(scenario.system):
            raise ControllerError("grad_rho is defined for single integrators only")
        self.goal_radius = handover_radius(self._goal_radius, scenario)
        self.system = scenario.system
        self.target = np.asarray(scenario.target, dtype=float)
        self.lqr = compute_lqr(self.system, self.target)
        self.density = Density(scenario.grown_obstacles, self.target, self.lqr.P, self.alpha)
        self.u_bound = float(np.min(scenario.u_max) if self._u_bound is None else self._u_bound)
        spheres = sphere_arrays(scenario.grown_obstacles, self.system.n_x)
        self._velocities = self.obstacle_velocities(scenario)  # zero unless the time term
        self._compiled = None  # the compiled step's arguments after x (circles only)
        if spheres is not None:
            self._compiled = (self._record(spheres),)

    def follow(self, snapshot) -> None:
        """The obstacles moved (:meth:`Controller.follow`): the compiled law's circles and
        velocities in place, the density for the general step; else a reset."""
        velocities = self.obstacle_velocities(snapshot)
        law = self._compiled[0] if self._compiled is not None else None
        if law is None or not move_packed(law.obs, snapshot, law.vel, velocities):
            self.reset(snapshot)
            return
        self._velocities = velocities
        self.density = self.density.moved(snapshot.grown_obstacles)

    def _record(self, spheres):
        centres, r2, rs2 = spheres
        obs = np.hstack([centres, r2[:, None], rs2[:, None]])
        return law.grad_rho_law(self.k, self.alpha, self.goal_radius, self.u_bound, obs,
                                self.target, self.density.P, self.lqr.K, self.lqr.u_eq,
                                self._velocities)  # fmt: skip

    def batched_law(self, scenario):
        from cdfbench.solvers.packed_scene import sphere_arrays

        return self._record(sphere_arrays(scenario.grown_obstacles, self.system.n_x))

    def compiled_law(self):
        return None if self._compiled is None else (law.grad_rho_step, self._compiled)

    def control(self, t, x):
        n = self.system.n_x
        if self._compiled is None:
            return self._general_step(x)
        if type(x) is not np.ndarray or x.dtype != np.float64 or x.shape != (n,):
            x = np.asarray(x, dtype=float)
            if x.shape != (n,):
                raise ControllerError(f"grad_rho got a state it cannot use: {x}")
        u = np.empty(n)
        start = time.perf_counter_ns()
        mode = law.grad_rho_step(x, *self._compiled, u)  # also checks that x is finite
        elapsed = (time.perf_counter_ns() - start) * 1e-9
        if mode == law.NONFINITE:
            raise ControllerError(f"grad_rho got a state it cannot use: {x}")
        return u, StepInfo(QPStatus.NO_QP, None, build_time=elapsed, mode=law.MODES[mode])

    def _general_step(self, x):
        """Obstacles other than circles: the density's own gradient, in numpy."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.system.n_x,) or not np.all(np.isfinite(x)):
            raise ControllerError(f"grad_rho got a state it cannot use: {x}")
        start = time.perf_counter_ns()
        if np.linalg.norm(x - self.target) <= self.goal_radius:
            u, mode = self.lqr(x), "local"
        else:
            u, mode = self.k * self.density.grad_rho(x), "closed_form"
        u = self._rescaled(u)
        if mode == "closed_form" and np.any(self._velocities):
            for ob, w in zip(self.density.obstacles, self._velocities, strict=True):
                u = u + (1.0 - bump(ob, x)) * w  # the time term's (add_feed_forward's)
            u = self._rescaled(u)
        elapsed = (time.perf_counter_ns() - start) * 1e-9
        return u, StepInfo(QPStatus.NO_QP, None, build_time=elapsed, mode=mode)

    def _rescaled(self, u):
        largest = np.max(np.abs(u))
        return u * (self.u_bound / largest) if largest > self.u_bound else u

    def control_many(self, X) -> np.ndarray:
        """The controls of :meth:`control` at every row of X at once (the diagnosis maps
        the law over a grid; ``tests/test_diagnose.py`` checks it row by row)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if self._compiled is not None:
            U = np.empty_like(X)
            for i, x in enumerate(X):
                if law.grad_rho_step(x, *self._compiled, U[i]) == law.NONFINITE:
                    U[i] = np.nan
            return U
        U = self.k * self.density.grad_rho(X)
        local = np.linalg.norm(X - self.target, axis=1) <= self.goal_radius
        for i in np.flatnonzero(local):
            U[i] = self.lqr(X[i])
        largest = np.max(np.abs(U), axis=1)
        scale = np.where(largest > self.u_bound, self.u_bound / np.maximum(largest, 1e-300), 1.0)
        return U * scale[:, None]


class DensityGradientTimeTerm(DensityGradient):
    """grad rho with the obstacles' motion fed forward: u = S(S(k grad rho(x, t)) +
    sum_k (1 - Psi_k(x, t)) w_k), S grad rho's rescaling to the bound (decision H23).
    Relative to an obstacle, near its boundary, the motion is then grad rho's static flow
    while the sum is within the bound. Our construction:
    the authors' time-varying controller (Narayanan et al., arXiv 2411.12206, and their
    code) is u = k grad rho(x, t), which is grad rho's frozen reading. It runs with grad
    rho's tuned parameters."""

    name = "grad_rho_tv"
    time_term = True
    spec = ControllerSpec(
        tuning=DensityGradient.spec.tuning, colour="#009E73", dash=(0, (5, 1, 1, 1)),
        family="density", in_grid=False, batched="any solver", time_term_of="grad_rho",
    )  # fmt: skip
