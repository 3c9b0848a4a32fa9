r"""QP-CDF: the control density function QP of Moyalan et al. (ACC 2024), Algorithm 1.

Decision vector w = [u, u^1, ..., u^n, s]: u at x, u^j at z_j = x + eps e_j, and the margin
s that turns the paper's strict inequalities into solvable ones. Every density row is
divided by rho (> 0 outside the obstacles), which leaves the feasible set unchanged and
keeps the rows well scaled where rho spans decades:

.. math::

    \min_w\; \|u - u_{nom}\|^2 + \sum_j \|u^j\|^2 + s^2 \quad \text{s.t.}\quad
    d(z_j) + a(z_j)^\top u^j \ge \beta \;(j = 0..n,\ z_0 = x),\quad
    |\mathrm{tr}(J_u\, g(x))| \le \beta - s,\quad
    u_{min} \le u, u^j \le u_{max},\; s_{min} \le s \le \beta,

with d = div f + f . grad log rho, a_i = div g_i + g_i . grad log rho and
J_u[i, j] = (u^j_i - u_i) / eps.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import qpsolvers

from cdfbench.controllers.base import Controller, QPStatus, StepInfo
from cdfbench.density import Density, compute_cdf_row_terms
from cdfbench.exceptions import ControllerError, InfeasibleQP
from cdfbench.lqr import compute_lqr
from cdfbench.qp import check_solver, constraint_violation, solve

FALLBACKS = ("relaxed", "zero", "nominal", "hold")


class QPCDF(Controller):
    """The paper's controller.

    Args:
        solver: a name in ``qpsolvers.available_solvers`` (required, no default).
        alpha: density exponent, rho = prod Psi / V^alpha.
        beta: right-hand side of the density rows and bound of the trace coupling.
        eps: finite-difference offset of the points z_j.
        eta: radius of the region around the target where the LQR takes over.
        nominal: None (minimum-norm cost, Algorithm 1), "lqr" (u_nom = -K (x - x_T),
            Remark 1) or a callable x -> u_nom.
        fallback: what to do when the QP is infeasible or the solver fails:
            "relaxed" (default: slack on the density rows, weight ``relax_weight``, the
            least violation kept), "zero", "nominal" (u_nom or the LQR, clipped) or
            "hold" (the previous control). See docs/decisions.md for the comparison.
        relax_weight: penalty on the squared slacks of the relaxed QP.
        s_min: lower bound of the margin s.
        u_min, u_max: box bounds on every block (default: the scenario's).
        P: V's matrix; default the CARE solution of the linearisation at x_T.
        Q, R: LQR weights (identity by default).
        strict: raise :class:`InfeasibleQP` instead of falling back.
        solver_settings: keyword arguments passed to the solver.
    """

    name = "qp_cdf"
    uses_qp = True

    def __init__(
        self,
        solver: str,
        *,
        alpha: float = 0.2,
        beta: float = 1e-3,
        eps: float = 1e-3,
        eta: float = 0.01,
        nominal: str | Callable | None = None,
        fallback: str = "relaxed",
        relax_weight: float = 1e6,
        s_min: float = 1e-10,
        u_min=None,
        u_max=None,
        P=None,
        Q=None,
        R=None,
        strict: bool = False,
        solver_settings: dict | None = None,
    ):
        self.solver = check_solver(solver)
        if fallback not in FALLBACKS:
            raise ValueError(f"fallback must be one of {FALLBACKS}, got {fallback!r}")
        if not (alpha > 0 and beta > 0 and eps > 0 and eta >= 0):
            raise ValueError("alpha, beta and eps must be > 0 and eta >= 0")
        if not 0 < s_min < beta:
            raise ValueError(f"s_min must be in (0, beta), got {s_min}")
        if nominal not in (None, "lqr") and not callable(nominal):
            raise ValueError(f"nominal must be None, 'lqr' or a callable, got {nominal!r}")
        self.alpha, self.beta, self.eps, self.eta = float(alpha), float(beta), float(eps), eta
        self.nominal, self.fallback = nominal, fallback
        self.relax_weight, self.s_min = float(relax_weight), float(s_min)
        self._u_min, self._u_max, self._P, self.Q, self.R = u_min, u_max, P, Q, R
        self.strict = strict
        self.solver_settings = dict(solver_settings or {})
        self.scenario = None

    def params(self) -> dict:
        nominal = self.nominal if self.nominal in (None, "lqr") else "callable"
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "eps": self.eps,
            "eta": self.eta,
            "nominal": nominal,
            "fallback": self.fallback,
            "relax_weight": self.relax_weight,
        }

    def reset(self, scenario) -> None:
        system = scenario.system
        self.scenario, self.system = scenario, system
        self.target = np.zeros(system.n_x)
        self.target[list(system.goal_dims)] = scenario.target
        if len(system.goal_dims) != system.n_x:
            raise ControllerError(f"QP-CDF needs a full-state target; {system.name} has none")
        self.lqr = compute_lqr(system, self.target, self.Q, self.R)
        P = self.lqr.P if self._P is None else np.asarray(self._P, dtype=float)
        self.density = Density(scenario.obstacles, self.target, P, self.alpha)
        n_u = system.n_u
        self.u_min = np.broadcast_to(
            np.asarray(scenario.u_min if self._u_min is None else self._u_min, float), (n_u,)
        )
        self.u_max = np.broadcast_to(
            np.asarray(scenario.u_max if self._u_max is None else self._u_max, float), (n_u,)
        )
        if self.eps >= self.eta > 0:
            raise ControllerError(f"eps ({self.eps}) must be smaller than eta ({self.eta})")
        self._previous_u = np.zeros(n_u)

    # -- the QP ----------------------------------------------------------------------
    def nominal_control(self, x: np.ndarray) -> np.ndarray | None:
        if self.nominal is None:
            return None
        if self.nominal == "lqr":
            return self.lqr(x)
        return np.asarray(self.nominal(x), dtype=float).reshape(self.system.n_u)

    def build_qp(self, t: float, x: np.ndarray, *, relaxed: bool = False) -> qpsolvers.Problem:
        """The QP of one step (``relaxed`` adds a penalised slack to every density row).

        Variables: [u, u^1, ..., u^n, s] and, when relaxed, one slack per active row.
        """
        n, m = self.system.n_x, self.system.n_u
        n_w = m * (n + 1) + 1
        points = np.vstack([x, x + self.eps * np.eye(n)])
        rows, rhs = [], []
        for j, z in enumerate(points):
            d, a, active = compute_cdf_row_terms(self.system, self.density, z)
            if not active:  # rho(z) = 0 inside an obstacle: the row reads 0 >= 0
                continue
            row = np.zeros(n_w)
            row[j * m : (j + 1) * m] = -a
            rows.append(row)
            rhs.append(d - self.beta)
        n_rows = len(rows)
        # trace coupling: tr(J_u g(x)) = sum_{j,i} (u^j_i - u_i) g_{j i}(x) / eps
        g = self.system.g(x)
        trace = np.zeros(n_w)
        for j in range(n):
            trace[(j + 1) * m : (j + 2) * m] = g[j] / self.eps
            trace[:m] -= g[j] / self.eps
        s_col = np.zeros(n_w)
        s_col[-1] = 1.0
        G = np.vstack(rows + [trace + s_col, -trace + s_col]) if rows else None
        h = np.array(rhs + [self.beta, self.beta])
        if G is None:
            G = np.vstack([trace + s_col, -trace + s_col])
        lb = np.concatenate([np.tile(self.u_min, n + 1), [self.s_min]])
        ub = np.concatenate([np.tile(self.u_max, n + 1), [self.beta]])
        P = 2.0 * np.eye(n_w)
        q = np.zeros(n_w)
        u_nom = self.nominal_control(x)
        if u_nom is not None:
            q[:m] = -2.0 * u_nom
        if relaxed:
            k = n_rows
            G = np.hstack([G, np.zeros((G.shape[0], k))])
            G[np.arange(k), n_w + np.arange(k)] = -1.0  # -a u^j - sigma_j <= d - beta
            P = np.block(
                [
                    [P, np.zeros((n_w, k))],
                    [np.zeros((k, n_w)), 2.0 * self.relax_weight * np.eye(k)],
                ]
            )
            q = np.concatenate([q, np.zeros(k)])
            lb = np.concatenate([lb, np.zeros(k)])
            ub = np.concatenate([ub, np.full(k, np.inf)])
        return qpsolvers.Problem(P, q, G, h, lb=lb, ub=ub)

    def _clip(self, u):
        return np.clip(u, self.u_min, self.u_max)

    # -- one step --------------------------------------------------------------------
    def control(self, t: float, x: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.system.n_x,) or not np.all(np.isfinite(x)):
            raise ControllerError(f"QP-CDF got a state it cannot use: {x}")
        m = self.system.n_u
        if np.linalg.norm(x - self.target) <= self.eta:
            u = self._clip(self.lqr(x))
            self._previous_u = u
            return u, StepInfo(QPStatus.NO_QP, self.solver, mode="local")

        start = time.perf_counter_ns()
        problem = self.build_qp(t, x)
        build_time = (time.perf_counter_ns() - start) * 1e-9
        result = solve(problem, self.solver, **self.solver_settings)
        if result.found:
            u = self._clip(result.x[:m])
            self._previous_u = u
            info = StepInfo(
                QPStatus.OPTIMAL,
                self.solver,
                build_time,
                result.solve_time,
                violation=constraint_violation(problem, result.x),
            )
            return u, info
        return self._fall_back(t, x, problem, build_time, result)

    def _fall_back(self, t, x, problem, build_time, result):
        m = self.system.n_u
        start = time.perf_counter_ns()
        relaxed = self.build_qp(t, x, relaxed=True)
        build_time += (time.perf_counter_ns() - start) * 1e-9
        relaxed_result = solve(relaxed, self.solver, **self.solver_settings)
        solve_time = result.solve_time + relaxed_result.solve_time
        n_w = problem.P.shape[0]
        if relaxed_result.found:
            slack = relaxed_result.x[n_w:]
            relaxation = float(np.max(slack, initial=0.0))
            violation = constraint_violation(relaxed, relaxed_result.x)
        else:
            relaxation, violation = np.nan, np.nan
        # a feasible original (slack ~ 0) means the solver failed, not the problem
        tol = 1e-7 * (1.0 + float(np.max(np.abs(problem.h))))
        infeasible = relaxed_result.found and relaxation > tol
        status = QPStatus.INFEASIBLE if infeasible else QPStatus.SOLVER_ERROR
        if self.strict and infeasible:
            raise InfeasibleQP(problem, t, x, f"QP-CDF infeasible (least slack {relaxation:.3g})")
        message = (
            f"infeasible, least slack {relaxation:.3g}" if infeasible else result.message
        )
        policy = self.fallback
        if policy == "relaxed" and relaxed_result.found:
            u = relaxed_result.x[:m]
        elif policy == "nominal":
            u_nom = self.nominal_control(x)
            u = self.lqr(x) if u_nom is None else u_nom
        elif policy == "hold":
            u = self._previous_u
        else:  # "zero", or the relaxed QP failed too
            if policy == "relaxed":
                message += "; relaxed QP failed too, u = 0"
            u = np.zeros(m)
        u = self._clip(u)
        self._previous_u = u
        info = StepInfo(
            status,
            self.solver,
            build_time,
            solve_time,
            relaxation=relaxation,
            fallback_used=True,
            violation=violation,
            message=message,
        )
        return u, info
