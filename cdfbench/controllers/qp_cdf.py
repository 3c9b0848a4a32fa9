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
J_u[i, j] = (u^j_i - u_i) / eps. Without u_nom the first term is ||u||^2 (Algorithm 1).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import qpsolvers

from cdfbench.controllers.base import QPStatus, StepInfo
from cdfbench.controllers.qp_base import QPController
from cdfbench.density import Density, compute_cdf_row_terms
from cdfbench.exceptions import ControllerError
from cdfbench.lqr import compute_lqr


class QPCDF(QPController):
    """The paper's controller.

    Args:
        solver: a name in ``qpsolvers.available_solvers`` (required, no default).
        alpha: density exponent, rho = prod Psi / V^alpha.
        beta: right-hand side of the density rows and bound of the trace coupling.
        eps: finite-difference offset of the points z_j.
        eta: radius of the region around the target where the LQR takes over.
        nominal: None (minimum-norm cost, Algorithm 1), "lqr" (u_nom = u_eq - K (x - x_T),
            Remark 1) or a callable x -> u_nom.
        s_min: lower bound of the margin s.
        u_min, u_max: box bounds on every block (default: the scenario's).
        P: V's matrix; default the CARE solution of the linearisation at x_T.
        Q, R: LQR weights (identity by default).
        fallback, relax_weight, strict, solver_settings: see :class:`QPController`;
            the density rows are the relaxable ones.
    """

    name = "qp_cdf"

    def __init__(
        self,
        solver: str,
        *,
        alpha: float = 0.2,
        beta: float = 1e-3,
        eps: float = 1e-3,
        eta: float = 0.01,
        nominal: str | Callable | None = None,
        s_min: float = 1e-10,
        u_min=None,
        u_max=None,
        P=None,
        Q=None,
        R=None,
        **qp_options,
    ):
        super().__init__(solver, **qp_options)
        if not (alpha > 0 and beta > 0 and eps > 0 and eta >= 0):
            raise ValueError("alpha, beta and eps must be > 0 and eta >= 0")
        if not 0 < s_min < beta:
            raise ValueError(f"s_min must be in (0, beta), got {s_min}")
        if nominal not in (None, "lqr") and not callable(nominal):
            raise ValueError(f"nominal must be None, 'lqr' or a callable, got {nominal!r}")
        self.alpha, self.beta, self.eps, self.eta = float(alpha), float(beta), float(eps), eta
        self.nominal, self.s_min = nominal, float(s_min)
        self._u_min, self._u_max, self._P, self.Q, self.R = u_min, u_max, P, Q, R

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
        if len(system.goal_dims) != system.n_x:
            raise ControllerError(f"QP-CDF needs a full-state target; {system.name} has none")
        if self.eps >= self.eta > 0:
            raise ControllerError(f"eps ({self.eps}) must be smaller than eta ({self.eta})")
        self.scenario, self.system, self.n_u = scenario, system, system.n_u
        self.target = np.asarray(scenario.target, dtype=float)
        self.lqr = compute_lqr(system, self.target, self.Q, self.R)
        P = self.lqr.P if self._P is None else np.asarray(self._P, dtype=float)
        self.density = Density(scenario.obstacles, self.target, P, self.alpha)
        shape = (system.n_u,)
        self.u_min = np.broadcast_to(
            np.asarray(scenario.u_min if self._u_min is None else self._u_min, float), shape
        )
        self.u_max = np.broadcast_to(
            np.asarray(scenario.u_max if self._u_max is None else self._u_max, float), shape
        )
        self.reset_fallback_state()

    def nominal_control(self, x: np.ndarray) -> np.ndarray | None:
        if self.nominal is None:
            return None
        if self.nominal == "lqr":
            return self.lqr(x)
        return np.asarray(self.nominal(x), dtype=float).reshape(self.system.n_u)

    def reference(self, x):
        u_nom = self.nominal_control(x)
        return self.lqr(x) if u_nom is None else u_nom

    def build_qp(self, t: float, x: np.ndarray) -> tuple[qpsolvers.Problem, np.ndarray]:
        """The QP of one step, and the indices of its density rows (the relaxable ones)."""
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
        # trace coupling: tr(J_u g(x)) = sum_{j,i} (u^j_i - u_i) g_{j i}(x) / eps
        g = self.system.g(x)
        trace = np.zeros(n_w)
        for j in range(n):
            trace[(j + 1) * m : (j + 2) * m] = g[j] / self.eps
            trace[:m] -= g[j] / self.eps
        s_col = np.zeros(n_w)
        s_col[-1] = 1.0
        G = np.vstack(rows + [trace + s_col, -trace + s_col])
        h = np.array(rhs + [self.beta, self.beta])
        lb = np.concatenate([np.tile(self.u_min, n + 1), [self.s_min]])
        ub = np.concatenate([np.tile(self.u_max, n + 1), [self.beta]])
        q = np.zeros(n_w)
        u_nom = self.nominal_control(x)
        if u_nom is not None:
            q[:m] = -2.0 * u_nom
        problem = qpsolvers.Problem(2.0 * np.eye(n_w), q, G, h, lb=lb, ub=ub)
        return problem, np.arange(len(rows))

    def control(self, t: float, x: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        x = self.check_state(x, self.system.n_x)
        if np.linalg.norm(x - self.target) <= self.eta:
            return self._finish(self.lqr(x)), StepInfo(QPStatus.NO_QP, self.solver, mode="local")
        return self.solve_step(t, x)
