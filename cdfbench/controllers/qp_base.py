"""What every QP controller shares: solve, classify a failure, fall back, and record it."""

from __future__ import annotations

import math
import time

import numpy as np

from cdfbench.controllers.base import Controller, QPStatus, StepInfo, check_number
from cdfbench.exceptions import ControllerError, InfeasibleQP, ParameterError
from cdfbench.solvers.qp import check_solver, constraint_violation, relax_rows, solve

FALLBACKS = ("relaxed", "zero", "nominal", "hold")
# the nominal's gain g in every LQR-tracking filter's search space, the same for all: from
# half the LQR's (its guaranteed gain margin) to where the LQR meets the box bound from
# 0.05 away, as fast as the saturating laws run (decision V4)
NOMINAL_GAIN_RANGE = (0.5, 20.0)


class QPController(Controller):
    """Base of QP controllers. Subclasses implement :meth:`build_qp` and :meth:`reference`.

    When the QP has no solution, the relaxed QP (a slack on each of the rows
    ``build_qp`` marks as relaxable, weight ``relax_weight``) is solved: its least slack
    tells an infeasible QP (slack > 0) from a solver failure on a feasible one (slack ~ 0).
    Then the ``fallback`` policy picks the control:

    - "relaxed": the relaxed QP's solution (least violation; the default);
    - "zero": u = 0;
    - "nominal": the controller's reference control (its nominal or LQR), clipped;
    - "hold": the previous control.

    Args:
        solver: a name in ``qpsolvers.available_solvers``.
        fallback: one of :data:`FALLBACKS`.
        relax_weight: penalty on the squared slacks.
        strict: raise :class:`InfeasibleQP` instead of falling back.
        solver_settings: keyword arguments for the solver.
    """

    uses_qp = True
    speed_regime = "nominal"  # every QP filter here tracks the LQR (or its own) nominal
    extra_solvers: tuple[str, ...] = ()  # solvers of this controller's own, beside qpsolvers'

    def __init__(
        self,
        solver: str,
        *,
        fallback: str = "relaxed",
        relax_weight: float = 1e6,
        strict: bool = False,
        solver_settings: dict | None = None,
    ):
        self.solver = solver if solver in self.extra_solvers else check_solver(solver)
        if fallback not in FALLBACKS:
            raise ParameterError(
                f"{self.name}: fallback must be one of {FALLBACKS}, got {fallback!r}"
            )
        self.relax_weight = check_number(self.name, "relax_weight", relax_weight)
        self.fallback, self.strict = fallback, strict
        self.solver_settings = dict(solver_settings or {})

    # subclasses ------------------------------------------------------------------------
    n_u: int
    u_min: np.ndarray
    u_max: np.ndarray

    def build_qp(self, t: float, x: np.ndarray):
        """Return (problem, relaxable_rows); the control is the first n_u variables."""
        raise NotImplementedError

    def reference(self, x: np.ndarray) -> np.ndarray:
        """The control the "nominal" fallback applies."""
        raise NotImplementedError

    # shared ------------------------------------------------------------------------------
    def set_design(self, u_min=None, u_max=None, P=None, Q=None, R=None,
                   nominal_gain: float = 1.0) -> None:  # fmt: skip
        """Keep the bounds (default: the scenario's), V's matrix P (default: the CARE's),
        the LQR weights Q, R (default: identity) and the nominal's gain g (the LQR tracked
        is u_eq - g K (x - x_T); decision V4) until :meth:`reset_design`."""
        self._u_min, self._u_max, self._P, self.Q, self.R = u_min, u_max, P, Q, R
        self.nominal_gain = check_number(self.name, "nominal_gain", nominal_gain)

    def reset_design(self, scenario) -> None:
        """What every state-feedback QP controller derives from a scenario: the target, the
        LQR at it, V's matrix ``self.P_V``, contiguous bounds, a fresh fallback state."""
        from dataclasses import replace

        from cdfbench.model.lqr import canonical, compute_lqr

        system = scenario.system
        if len(system.goal_dims) != system.n_x:
            raise ControllerError(f"{self.name} needs a full-state target; {system.name} has none")
        self.scenario, self.system, self.n_u = scenario, system, system.n_u
        self.target = np.asarray(scenario.target, dtype=float)
        self.lqr = compute_lqr(system, self.target, self.Q, self.R)
        if self.nominal_gain != 1.0:  # a faster or slower nominal; V's P stays the CARE's
            self.lqr = replace(self.lqr, K=canonical(self.nominal_gain * self.lqr.K))
        self.P_V = self.lqr.P if self._P is None else np.asarray(self._P, dtype=float)
        shape = (system.n_u,)
        bounds = []
        for given, default in ((self._u_min, scenario.u_min), (self._u_max, scenario.u_max)):
            value = np.asarray(default if given is None else given, dtype=float)
            bounds.append(np.broadcast_to(value, shape).copy())  # contiguous, for numba
        self.u_min, self.u_max = bounds
        if not (np.all(np.isfinite(bounds[0])) and np.all(np.isfinite(bounds[1]))):
            got = [b.tolist() for b in bounds]
            raise ParameterError(f"{self.name}: u_min and u_max must be finite, got {got}")
        if np.any(self.u_min > self.u_max):
            raise ParameterError(
                f"{self.name}: u_min must be <= u_max, got {self.u_min.tolist()} and "
                f"{self.u_max.tolist()}"
            )
        self.reset_fallback_state()

    def reset_fallback_state(self) -> None:
        self._previous_u = np.zeros(self.n_u)
        self.last_solution: np.ndarray | None = None  # w of the last solve (for tests)

    def check_state(self, x: np.ndarray, n_x: int) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (n_x,) or not math.isfinite(x.sum()):  # sum: one pass, NaN or inf
            raise ControllerError(f"{self.name} got a state it cannot use: {x}")
        return x

    def solve_step(
        self, t: float, x: np.ndarray, solver: str | None = None, **record
    ) -> tuple[np.ndarray, StepInfo]:
        """Build, solve, fall back if needed, with ``solver`` (default ``self.solver``);
        ``record`` goes into the StepInfo."""
        solver = solver or self.solver
        start = time.perf_counter_ns()
        problem, relaxable = self.build_qp(t, x)
        build_time = (time.perf_counter_ns() - start) * 1e-9
        result = solve(problem, solver, **self.solver_settings)
        self.last_solution = result.x
        if result.found:
            u = self._finish(result.x[: self.n_u])
            return u, StepInfo(
                QPStatus.OPTIMAL,
                self.solver,
                build_time,
                result.solve_time,
                violation=constraint_violation(problem, result.x),
                **record,
            )

        start = time.perf_counter_ns()
        relaxed = relax_rows(problem, relaxable, self.relax_weight)
        build_time += (time.perf_counter_ns() - start) * 1e-9
        relaxed_result = solve(relaxed, solver, **self.solver_settings)
        solve_time = result.solve_time + relaxed_result.solve_time
        n_w = problem.P.shape[0]
        self.last_solution = relaxed_result.x
        if relaxed_result.found:
            relaxation = float(np.max(relaxed_result.x[n_w:], initial=0.0))
            violation = constraint_violation(relaxed, relaxed_result.x)
        else:
            relaxation = violation = float("nan")
        tol = 1e-7 * (1.0 + float(np.max(np.abs(problem.h), initial=0.0)))
        infeasible = relaxed_result.found and relaxation > tol
        if self.strict and infeasible:
            raise InfeasibleQP(
                problem, t, x, f"{self.name} QP infeasible (least slack {relaxation:.3g})"
            )
        message = f"infeasible, least slack {relaxation:.3g}" if infeasible else result.message
        relaxed_u = relaxed_result.x[: self.n_u] if relaxed_result.found else None
        if self.fallback == "relaxed" and relaxed_u is None:
            message += f"; the relaxed QP failed too ({relaxed_result.message}), u = 0"
        u = self.fallback_control(x, relaxed_u)
        status = QPStatus.INFEASIBLE if infeasible else QPStatus.SOLVER_ERROR
        return self._finish(u), StepInfo(
            status,
            self.solver,
            build_time,
            solve_time,
            relaxation=relaxation,
            fallback_used=True,
            violation=violation,
            message=message,
            **record,
        )

    def fallback_control(self, x, relaxed_u) -> np.ndarray:
        """The control the ``fallback`` policy applies; u = 0 if the relaxed QP has none."""
        if self.fallback == "relaxed" and relaxed_u is not None:
            return relaxed_u
        if self.fallback == "nominal":
            return self.reference(x)
        if self.fallback == "hold":
            return self._previous_u
        return np.zeros(self.n_u)

    def _finish(self, u) -> np.ndarray:
        # np.clip's values, at a third of its cost on a 2-vector
        u = np.minimum(np.maximum(np.asarray(u, dtype=float), self.u_min), self.u_max)
        self._previous_u = u
        return u
