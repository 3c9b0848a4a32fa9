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

import time
from collections.abc import Callable

import numpy as np
import qpsolvers

from cdfbench.controllers.base import (
    QPStatus,
    StepInfo,
    bound_step,
    check_number,
    handover_radius,
    is_plain_state,
    move_packed,
)
from cdfbench.controllers.qp_base import NOMINAL_GAIN_RANGE, QPController
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import CdfbenchError, ControllerError, InfeasibleQP, ParameterError
from cdfbench.model.density import Density, compute_cdf_row_terms
from cdfbench.model.obstacles import Sphere
from cdfbench.model.systems import DoubleIntegrator
from cdfbench.model.velocity_aware import VelocityAwareSphere
from cdfbench.solvers import cdf_exact
from cdfbench.solvers.cdf_exact import CDFQP, max_slack, solve_cdf_exact, violation
from cdfbench.solvers.cdf_rows import cdf_rows
from cdfbench.solvers.cdf_step import LOCAL, NONFINITE, QPCDFLaw, qp_cdf_control, work_arrays
from cdfbench.solvers.packed_scene import obstacle_width, sphere_arrays, system_code

OBSTACLE_FUNCTIONS = ("position", "velocity_aware")  # decision V1
NOMINAL_BLOCKS = ("all", "first")  # "all" is the default (docs/decisions.md D8)


def velocity_aware(obstacle, system, gamma_c: float):
    """The velocity-aware form of a sphere on a double integrator's position."""
    if not isinstance(obstacle, Sphere):
        raise ControllerError(
            f"qp_cdf: the velocity-aware obstacle function is defined for circles/spheres, "
            f"not {type(obstacle).__name__}"
        )
    velocity = [d + system.n for d in obstacle.dims]
    return VelocityAwareSphere(obstacle, velocity, gamma_c)


class QPCDF(QPController):
    """The paper's controller.

    Args:
        solver: a name in ``qpsolvers.available_solvers`` (required, no default).
        alpha: density exponent, rho = prod Psi / V^alpha.
        beta: right-hand side of the density rows and bound of the trace coupling.
        eps: finite-difference offset of the points z_j.
        eta: radius of the region around the target where the LQR takes over (default:
            the scenario's ``handover_radius``, the same for every controller).
        nominal: "none" or None (minimum-norm cost, Algorithm 1), "lqr" (u_nom = u_eq -
            K (x - x_T), Remark 1) or a callable x -> u_nom.
        nominal_blocks: which blocks the cost pulls towards u_nom(x): "all" (u^0 .. u^n, so
            that where u_nom satisfies the rows the control is u_nom exactly) or "first"
            (u^0 only, the other blocks towards 0: the earlier form, which bends u_nom
            even in free space; docs/decisions.md D8).
        obstacle_function: "position" (c = ||p - o||^2 - r^2, the paper's) or
            "velocity_aware" (c = h + h'/gamma_c, relative degree one on the double
            integrator: :mod:`cdfbench.model.velocity_aware`); None: velocity-aware on the
            double integrator among circles/spheres (the form is defined for them), position
            elsewhere (decision V1).
        gamma_c: the velocity-aware obstacle functions' gain [1/s] (HOCBF's gamma1 default).
        s_min: lower bound of the margin s.
        u_min, u_max: box bounds on every block (default: the scenario's).
        P: V's matrix; default the CARE solution of the linearisation at x_T.
        Q, R: LQR weights (identity by default).
        nominal_gain: g, the nominal tracked is u_eq - g K (x - x_T) (V keeps the CARE's
            P); tuned over the same range for every LQR-tracking filter (decision V4).
        fallback, relax_weight, strict, solver_settings: see :class:`QPController`;
            the density rows are the relaxable ones.
    """

    name = "qp_cdf"
    spec = ControllerSpec(
        tuning={"alpha": (0.05, 20.0), "beta": (1e-4, 1e-1), "nominal_gain": NOMINAL_GAIN_RANGE},
        system_tuning={"double_integrator": {"gamma_c": (0.1, 10.0)}},  # HOCBF's gamma1's
        colour="#0072B2", dash="-", family="density", in_study=True,
        batched="own solver",
    )  # fmt: skip
    extra_solvers = (cdf_exact.NAME,)

    def __init__(
        self,
        solver: str,
        *,
        alpha: float = 0.2,
        beta: float = 1e-3,
        eps: float = 1e-3,
        eta: float | None = None,
        nominal: str | Callable | None = "lqr",
        nominal_blocks: str = NOMINAL_BLOCKS[0],
        obstacle_function: str | None = None,
        gamma_c: float = 1.0,
        s_min: float = 1e-10,
        u_min=None,
        u_max=None,
        P=None,
        Q=None,
        R=None,
        nominal_gain: float = 1.0,
        **qp_options,
    ):
        super().__init__(solver, **qp_options)
        self.alpha = check_number(self.name, "alpha", alpha)
        self.beta = check_number(self.name, "beta", beta)
        self.eps = check_number(self.name, "eps", eps)
        self._eta = None if eta is None else check_number(self.name, "eta", eta, strict=False)
        self.eta = self._eta  # the scenario's hand-over radius once reset, if None
        self.s_min = check_number(self.name, "s_min", s_min)
        if not self.s_min < self.beta:
            raise ParameterError(f"{self.name}: s_min must be < beta ({self.beta}), got {s_min}")
        if nominal == "none":
            nominal = None
        if nominal not in (None, "lqr") and not callable(nominal):
            raise ParameterError(
                f"{self.name}: nominal must be 'none', 'lqr' or a callable, got {nominal!r}"
            )
        if nominal_blocks not in NOMINAL_BLOCKS:
            raise ParameterError(
                f"{self.name}: nominal_blocks must be one of {NOMINAL_BLOCKS}, "
                f"got {nominal_blocks!r}"
            )
        self.nominal, self.nominal_blocks = nominal, nominal_blocks
        if obstacle_function not in (None, *OBSTACLE_FUNCTIONS):
            raise ParameterError(
                f"{self.name}: obstacle_function must be one of {OBSTACLE_FUNCTIONS}, "
                f"got {obstacle_function!r}"
            )
        self._obstacle_function = obstacle_function
        self.obstacle_function = obstacle_function  # resolved for the system once reset
        self.gamma_c = check_number(self.name, "gamma_c", gamma_c)
        self.set_design(u_min, u_max, P, Q, R, nominal_gain)

    def params(self) -> dict:
        nominal = {None: "none", "lqr": "lqr"}.get(self.nominal, "callable")
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "eps": self.eps,
            "eta": self.eta,
            "nominal": nominal,
            "nominal_blocks": self.nominal_blocks,
            **({"nominal_gain": self.nominal_gain} if self.nominal_gain != 1.0 else {}),
            **(
                {"obstacle_function": self.obstacle_function, "gamma_c": self.gamma_c}
                if self.obstacle_function == "velocity_aware"
                else {}
            ),  # fmt: skip
            "fallback": self.fallback,
            "relax_weight": self.relax_weight,
        }

    def reset(self, scenario) -> None:
        self.eta = handover_radius(self._eta, scenario)
        if self.eps >= self.eta > 0:
            raise ControllerError(f"eps ({self.eps}) must be smaller than eta ({self.eta})")
        self.reset_design(scenario)
        system = self.system
        obstacles = scenario.grown_obstacles
        spheres_only = all(isinstance(ob, Sphere) for ob in obstacles)
        self.obstacle_function = self._obstacle_function or (
            "velocity_aware" if isinstance(system, DoubleIntegrator) and spheres_only
            else "position"
        )  # fmt: skip
        aware = self.obstacle_function == "velocity_aware"
        if aware and not isinstance(system, DoubleIntegrator):
            raise ControllerError(
                f"{self.name}: obstacle_function 'velocity_aware' is defined on the double "
                f"integrator, not {system.name}"
            )
        gamma_c = self.gamma_c if aware else 0.0  # the compiled rows' switch
        velocities = self.obstacle_velocities(scenario)  # the time term's (zero: frozen)
        if aware and np.any(velocities):
            raise ControllerError(
                f"{self.name}: the time term is built on the position obstacle functions; "
                "the velocity-aware ones of a moving obstacle would need its relative velocity"
            )
        self._velocities = velocities if np.any(velocities) else None
        self.density = Density(
            [velocity_aware(ob, system, self.gamma_c) for ob in obstacles] if aware else obstacles,
            self.target,
            self.P_V,
            self.alpha,
        )
        code, spheres = system_code(system), sphere_arrays(obstacles, obstacle_width(system))
        self._C = self.coupling(self.target) if code is not None else None  # g is constant
        self._law = None  # the compiled rows' record, where the system and shapes allow
        self._bound = None  # the compiled step bound to it (controllers.base.bound_step)
        if code is not None and spheres is not None:
            centres, r2, rs2 = spheres
            self._law = QPCDFLaw(
                eps=self.eps, alpha=self.alpha, beta=self.beta, s_min=self.s_min,
                damping=float(getattr(system, "damping", 0.0)),
                inv_w=1.0 / self.relax_weight, eta=self.eta, nominal=self._nominal_code(),
                code=code, gamma_c=float(gamma_c),
                obs=np.hstack([centres, r2[:, None], rs2[:, None]]), target=self.target,
                P=self.density.P, K=np.ascontiguousarray(self.lqr.K),
                u_eq=np.ascontiguousarray(self.lqr.u_eq), C=self._C, lo=self.u_min,
                hi=self.u_max, vel=np.ascontiguousarray(velocities[:, : centres.shape[1]]),
            )  # fmt: skip
            self._work = work_arrays(system.n_x, system.n_u)
        # the whole step compiled: the rows compiled and the nominal None or the LQR
        self._whole_step = self._law is not None and self.nominal in (None, "lqr")

    def follow(self, snapshot) -> None:
        """The obstacles moved (:meth:`Controller.follow`): the compiled rows' circles and
        velocities in place, the density for the general code; else a reset."""
        law = self._law
        velocities = self.obstacle_velocities(snapshot)
        moved = law is not None and self.obstacle_function == "position"
        width = law.vel.shape[1] if moved else 0
        if not (moved and move_packed(law.obs, snapshot, law.vel, velocities[:, :width])):
            self.reset(snapshot)
            return
        self.scenario = snapshot
        self._velocities = velocities if np.any(velocities) else None
        self.density = self.density.moved(snapshot.grown_obstacles)

    def _nominal_code(self) -> float:
        """The compiled step's HAS_NOMINAL: 0 none, 1 the LQR on u^0, 2 on every block."""
        if self.nominal != "lqr":
            return 0.0
        return 2.0 if self.nominal_blocks == "all" else 1.0

    def nominal_control(self, x: np.ndarray) -> np.ndarray | None:
        if self.nominal is None:
            return None
        if self.nominal == "lqr":
            return self.lqr(x)
        return np.asarray(self.nominal(x), dtype=float).reshape(self.system.n_u)

    def pull_points(self, x: np.ndarray) -> np.ndarray:
        """R (n+1, m): the point the cost pulls each block u^j towards, u_nom(x) for the
        blocks ``nominal_blocks`` names and 0 for the others (all 0 without a nominal)."""
        R = np.zeros((self.system.n_x + 1, self.system.n_u))
        u_nom = self.nominal_control(x)
        if u_nom is not None:
            R[: len(R) if self.nominal_blocks == "all" else 1] = u_nom
        return R

    def reference(self, x):
        u_nom = self.nominal_control(x)
        return self.lqr(x) if u_nom is None else u_nom

    def compute_rows(self, x: np.ndarray):
        """The density rows a_j^T u^j >= b_j at z_0 = x and z_j = x + eps e_j.

        Returns:
            (A, b, active): A (n+1, m), b (n+1,), active (n+1,) False where rho(z_j) = 0.
        """
        n, m = self.system.n_x, self.system.n_u
        A, b, active = np.zeros((n + 1, m)), np.zeros(n + 1), np.zeros(n + 1, dtype=bool)
        if self._law is not None:
            cdf_rows(x, self._law, A, b, active, np.empty(2 * n))
            return A, b, active
        for j, z in enumerate(np.vstack([x, x + self.eps * np.eye(n)])):
            d, a, active[j] = compute_cdf_row_terms(self.system, self.density, z,
                                                    self._velocities)  # fmt: skip
            A[j], b[j] = a, self.beta - d
        return A, b, active

    def coupling(self, x: np.ndarray) -> np.ndarray:
        """C (n+1, m): tr(J_u g(x)) = sum_j C_j . u^j, with C_j = g_j(x) / eps, C_0 = -sum."""
        g = self.system.g(x)
        C = np.empty((self.system.n_x + 1, self.system.n_u))
        C[1:] = g / self.eps
        C[0] = -C[1:].sum(axis=0)
        return C

    def build_qp(self, t: float, x: np.ndarray) -> tuple[qpsolvers.Problem, np.ndarray]:
        """The QP of one step, and the indices of its density rows (the relaxable ones)."""
        n, m = self.system.n_x, self.system.n_u
        n_w = m * (n + 1) + 1
        A, b, active = self.compute_rows(x)
        rows, rhs = [], []
        for j in np.flatnonzero(active):  # rho(z) = 0 inside an obstacle: 0 >= 0, dropped
            row = np.zeros(n_w)
            row[j * m : (j + 1) * m] = -A[j]
            rows.append(row)
            rhs.append(-b[j])
        s_col = np.zeros(n_w)
        s_col[-1] = 1.0
        trace = np.concatenate([self.coupling(x).ravel(), [0.0]])
        G = np.vstack(rows + [trace + s_col, -trace + s_col])
        h = np.array(rhs + [self.beta, self.beta])
        lb = np.concatenate([np.tile(self.u_min, n + 1), [self.s_min]])
        ub = np.concatenate([np.tile(self.u_max, n + 1), [self.beta]])
        q = np.zeros(n_w)
        q[: m * (n + 1)] = -2.0 * self.pull_points(x).ravel()
        problem = qpsolvers.Problem(2.0 * np.eye(n_w), q, G, h, lb=lb, ub=ub)
        return problem, np.arange(len(rows))

    def _exact_step(self, t, x):
        """The fast path: the whole step (LQR region, rows, exact solve) in one compiled call,
        which also checks that x is finite."""
        if not is_plain_state(x, self.system.n_x):
            x = np.ascontiguousarray(self.check_state(x, self.system.n_x))
        u = np.empty(self.n_u)
        start = time.perf_counter_ns()
        if self._bound is None:  # the first step after reset binds the compiled step
            self._bound, found = bound_step(qp_cdf_control, (self._law, self._work), x, u)
        else:
            found = self._bound(x, u)
        status, relaxation, viol = found
        elapsed = (time.perf_counter_ns() - start) * 1e-9  # rows and solve: one call
        if status == cdf_exact.OPTIMAL:
            self._previous_u = u
            return u, StepInfo(QPStatus.OPTIMAL, self.solver, 0.0, elapsed, violation=viol)
        if status == LOCAL:
            self._previous_u = u
            return u, StepInfo(QPStatus.NO_QP, self.solver, mode="local")
        if status == NONFINITE:  # the general path's message
            raise ControllerError(f"{self.name} got a state it cannot use: {x}")
        # infeasible: the fallback decides (and "hold" needs the previous control intact)
        work, vec, active = self._work
        U, A, R, b = work[0], work[1], work[2], vec[: self.system.n_x + 1]
        return self._exact_fallback(t, x, U, A, b, active, R, relaxation, 0.0, elapsed)

    def _exact_step_general(self, t, x):
        """Rows from the general density code, then the exact solver."""
        start = time.perf_counter_ns()
        A, b, active = self.compute_rows(x)
        C = self.coupling(x)
        R = self.pull_points(x)
        beta_p = self.beta - self.s_min
        mid = time.perf_counter_ns()
        U, scratch = np.empty_like(A), np.empty(3 * A.shape[1])
        lo, hi = self.u_min, self.u_max
        qp = CDFQP(A, b, active, C, R, lo, hi)
        status, _, _ = solve_cdf_exact(qp, beta_p, 0.0, U, scratch)
        if status != cdf_exact.OPTIMAL:
            inv_w = 1.0 / self.relax_weight
            solve_cdf_exact(qp, beta_p, inv_w, U, scratch)
        end = time.perf_counter_ns()
        build_time, solve_time = (mid - start) * 1e-9, (end - mid) * 1e-9
        if status == cdf_exact.OPTIMAL:
            return self._finish(U[0]), StepInfo(
                QPStatus.OPTIMAL,
                self.solver,
                build_time,
                solve_time,
                violation=violation(A, b, active, C, U, self.u_min, self.u_max, beta_p),
            )
        relaxation = max_slack(A, b, active, U)
        return self._exact_fallback(t, x, U, A, b, active, R, relaxation, build_time, solve_time, C)

    def _exact_fallback(self, t, x, U, A, b, active, R, relaxation, build_time, solve_time, C=None):
        if self.strict:
            C = self.coupling(x) if C is None else C
            problem = cdf_exact.as_qp_problem(
                A, b, active, C, R, self.u_min, self.u_max, self.beta - self.s_min
            )
            raise InfeasibleQP(problem, t, x, f"QP-CDF infeasible (least slack {relaxation:.3g})")
        return self._finish(self.fallback_control(x, U[0])), StepInfo(
            QPStatus.INFEASIBLE,
            self.solver,
            build_time,
            solve_time,
            relaxation=relaxation,
            fallback_used=True,
            message=f"infeasible, least slack {relaxation:.3g}",
        )

    def batched_law(self, scenario):
        if getattr(self, "fallback", None) != "relaxed":
            raise CdfbenchError("the batched path runs QP-CDF with the 'relaxed' fallback only")
        if not self._whole_step:
            raise CdfbenchError("the batched path needs QP-CDF with nominal None or 'lqr'")
        return self._law

    def compiled_law(self):
        if not self._whole_step or self.solver != cdf_exact.NAME:
            return None
        return qp_cdf_control, (self._law, self._work)

    def control(self, t: float, x: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        if self._whole_step and self.solver == cdf_exact.NAME:
            return self._exact_step(t, x)
        x = self.check_state(x, self.system.n_x)
        if np.linalg.norm(x - self.target) <= self.eta:
            return self._finish(self.lqr(x)), StepInfo(QPStatus.NO_QP, self.solver, mode="local")
        if self.solver == cdf_exact.NAME:
            return self._exact_step_general(t, x)
        return self.solve_step(t, x)


class QPCDFPosition(QPCDF):
    """QP-CDF on the double integrator with the position-only obstacle functions (the
    paper's c = ||p - o||^2 - r^2, relative degree two there): the construction the study
    ran before decision V1, kept as a named variant with its own row. Elsewhere it would be
    QP-CDF itself, so it applies to the double integrator only."""

    name = "qp_cdf_position"
    spec = ControllerSpec(
        tuning=QPCDF.spec.tuning,  # QP-CDF's ranges: the same method, another construction
        colour="#0072B2", dash=(0, (1, 2)),  # QP-CDF's blue, dotted: another construction
        family="density", in_study=True, batched="own solver",
        in_grid=False,  # its QP has QP-CDF's shape, whose solver study the grid has
    )  # fmt: skip
    dropped_parameters = ("obstacle_function", "gamma_c")

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, DoubleIntegrator)

    def __init__(self, solver: str, **options):
        for name in self.dropped_parameters:
            if name in options:
                raise ParameterError(f"{self.name} has the position-only obstacle function")
        super().__init__(solver, obstacle_function="position", **options)


class QPCDFTimeTerm(QPCDF):
    """QP-CDF whose density moves with the obstacles: each row is that of
    d rho/dt + div(rho (f + g u)) >= beta rho, with d/dt log rho = -sum_k grad log Psi_k . w_k
    from the obstacles' velocities w_k at the step (decision H23; the time-varying density
    of Narayanan et al., arXiv 2411.12206). On a static scene it is QP-CDF; in a moving one
    it differs from QP-CDF's frozen reading by that term alone (it runs with QP-CDF's tuned
    parameters). Built on the position obstacle functions."""

    name = "qp_cdf_tv"
    time_term = True
    spec = ControllerSpec(
        tuning=QPCDF.spec.tuning, colour="#0072B2", dash=(0, (5, 1, 1, 1)), family="density",
        in_grid=False, batched="own solver", time_term_of="qp_cdf",
    )  # fmt: skip
