r"""MPC with discrete-time CBF constraints (after Zeng, Zhang and Sreenath 2021, the
HybridRobotics MPC-CBF double-integrator example), one QP per sampling period.

Over a horizon of N steps of the exact zero-order-hold discretisation x_{k+1} = A x_k + B u_k
(period T, the controller's own), it minimises

.. math::

    \sum_{k=1}^{N-1} e_k^\top Q e_k + e_N^\top Q_N e_N + \sum_{k=0}^{N-1} u_k^\top R u_k,
    \quad e_k = x_k - x_T,

subject to the input box and, for every obstacle and k, h(x_{k+1}) >= (1 - gamma) h(x_k).
The barrier h_o = c_o (||p - c||^2 - r^2 for a circle) is linearised at the previous
solution's predicted states (shifted by one period; the LQR's rollout at the first solve;
a predicted state inside the obstacle moved to the surface point facing the state),
which makes the constraints linear in the inputs: one QP in the N m inputs (the states
eliminated), solved through qpsolvers (piqp by default). h is convex, so its tangent
under-estimates it and a sample that satisfies the linear row is outside the obstacle; the
right side, (1 - gamma) times the tangent at x_k, is linearised too, so the decay enforced is
that of the tangents.
Between samples the input is held; the closed loop is checked at every integration step
like every other controller's, so a collision between samples counts.
"""

from __future__ import annotations

import math
import time

import numpy as np
import qpsolvers
import scipy.linalg

from baselines.mpc_cbf_law import (
    FAILED,
    INFEASIBLE,
    SOLVED,
    handle_solve_rows,
    handle_step,
    make_model,
    make_work,
    new_handle,
)
from cdfbench.controllers.base import (
    QPStatus,
    StepInfo,
    check_number,
    handover_radius,
    moved_centres,
)
from cdfbench.controllers.qp_base import QPController
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import CdfbenchError, ControllerError, InfeasibleQP, ParameterError
from cdfbench.model.obstacles import Ellipse, Sphere
from cdfbench.model.systems import DoubleIntegrator, SingleIntegrator


def discretise(A: np.ndarray, B: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact zero-order-hold pair (A_d, B_d) of x' = A x + B u over ``period``."""
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    full = scipy.linalg.expm(block * period)
    return full[:n, :n], full[:n, n:]


def _outside(ob, points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The linearisation points of obstacle ``ob``: each predicted state, but one inside the
    obstacle moved to the surface point facing the current state x (a sphere; else to x),
    where the tangent is the supporting half-space on x's side (the tangent at a point
    inside excludes nearly everything, and a radial projection past the centre lands on
    the far side). With a moving obstacle ``points`` are in its frame at each step and x
    in its frame now: the face is the one towards the robot's position relative to it now
    (a direction that does not flip as the predicted centre passes the robot)."""
    at = points.copy()
    inside = ob.c(points) <= 0.0
    inside[0] = False  # x_0 is the measured state: exact
    if not inside.any():
        return at
    if isinstance(ob, Sphere):  # the surface point facing the current state
        dims = list(ob.dims)
        ray = x[dims] - ob.center
        for k in np.flatnonzero(inside):
            at[k, dims] = ob.center + ob.radius * ray / np.linalg.norm(ray)
    else:
        at[inside] = x
    return at


MAX_HORIZON = 200  # steps: the condensed QP's matrices grow as N^2
EXACT = "mpc_exact"  # the compiled build and dual active-set solve of baselines.mpc_cbf_law


class MPCCBF(QPController):
    """MPC-CBF on a linear system (the single and double integrators), module docstring.

    Args:
        solver: a qpsolvers backend (default in the studies: piqp).
        horizon: N, the prediction steps.
        period: T [s], the sampling period: one QP every T, the input held between.
        gamma: the discrete CBF decay, in (0, 1].
        q, terminal, r: Q = q I, Q_N = terminal I, R = r I.
        eta: the hand-over radius (default: the scenario's), as every controller.
        u_min, u_max, fallback, relax_weight, strict, solver_settings: as the other QP
            controllers; the CBF rows are the relaxable ones.
    """

    name = "mpc_cbf"
    # compiled and batched with mpc_exact (issue 31): on every system it applies to (P2)
    spec = ControllerSpec(
        tuning={"gamma": (0.05, 1.0), "q": (1.0, 100.0), "terminal": (10.0, 1000.0)},
        colour="#332288", dash=(0, (4, 1, 1, 1)),  # indigo: grad_rho's teal is too close
        family="barrier", in_study=True, batched="own solver",
    )  # fmt: skip
    extra_solvers = (EXACT,)  # the studies' default (decision P1)
    preferred_solver = "piqp"  # the qpsolvers backend when mpc_exact is not asked for

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, SingleIntegrator | DoubleIntegrator)

    @classmethod
    def applies_to_obstacles(cls, obstacles, system) -> bool:
        """Circles and ellipses: their c is convex, so a tangent row under-estimates it."""
        return all(isinstance(ob, Sphere | Ellipse) for ob in obstacles)

    def __init__(
        self,
        solver: str,
        *,
        horizon: int = 8,
        period: float = 0.2,
        gamma: float = 0.3,
        q: float = 10.0,
        terminal: float = 100.0,
        r: float = 1.0,
        eta: float | None = None,
        u_min=None,
        u_max=None,
        **qp_options,
    ):
        super().__init__(solver, **qp_options)
        steps = check_number(self.name, "horizon", horizon)
        if steps != int(steps) or steps > MAX_HORIZON:
            raise ParameterError(
                f"{self.name}: horizon must be an integer <= {MAX_HORIZON}, got {horizon!r}"
            )
        self.horizon = int(steps)
        self.period = check_number(self.name, "period", period)
        self.gamma = check_number(self.name, "gamma", gamma)
        if self.gamma > 1.0:
            raise ParameterError(f"{self.name}: gamma must be in (0, 1], got {gamma}")
        self.q = check_number(self.name, "q", q)
        self.terminal = check_number(self.name, "terminal", terminal)
        self.r = check_number(self.name, "r", r)
        self._eta = None if eta is None else check_number(self.name, "eta", eta, strict=False)
        self.eta = self._eta
        self.set_design(u_min, u_max)

    def params(self) -> dict:
        return {
            "horizon": self.horizon,
            "period": self.period,
            "gamma": self.gamma,
            "q": self.q,
            "terminal": self.terminal,
            "r": self.r,
            "eta": self.eta,
            "fallback": self.fallback,
        }

    def reset(self, scenario) -> None:
        ratio = self.period / scenario.dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise ControllerError(
                f"{self.name}: period {self.period:g} s is not a multiple of the scenario's "
                f"dt = {scenario.dt:g} s (the input is held over whole steps)"
            )
        self.eta = handover_radius(self._eta, scenario)
        self.reset_design(scenario)
        n, m, N = self.system.n_x, self.n_u, self.horizon
        A, B = self.system.jacobians(self.target, self.lqr.u_eq)
        self.A, self.B = discretise(A, B, self.period)
        # X = Phi x0 + Gamma U, X = [x_1 .. x_N], U = [u_0 .. u_{N-1}]
        self.Phi = np.vstack([np.linalg.matrix_power(self.A, k) for k in range(1, N + 1)])
        self.Gamma = np.zeros((N * n, N * m))
        for k in range(1, N + 1):
            for j in range(k):
                block = np.linalg.matrix_power(self.A, k - 1 - j) @ self.B
                self.Gamma[(k - 1) * n : k * n, j * m : (j + 1) * m] = block
        weights = np.concatenate([np.full((N - 1) * n, self.q), np.full(n, self.terminal)])
        self.Qbar = np.diag(weights)
        self.H = 2.0 * (self.Gamma.T @ self.Qbar @ self.Gamma + self.r * np.eye(N * m))
        self.X_T = np.tile(self.target, N)
        self.lb, self.ub = np.tile(self.u_min, N), np.tile(self.u_max, N)
        self._plan = None  # the last solution's inputs (N, m)
        self._next_solve, self._held = -math.inf, None
        if self.solver == EXACT:
            self._reset_exact(scenario)

    def _reset_exact(self, scenario) -> None:
        """The compiled law's model and work records; spheres on the position get the
        compiled rows, other shapes have theirs built by :meth:`build_qp`."""
        from cdfbench.solvers.packed_scene import obstacle_width, sphere_arrays

        width = obstacle_width(self.system)
        obstacles = self.scenario.grown_obstacles
        spheres = sphere_arrays(obstacles, width)
        self._compiled_rows = spheres is not None
        centres, r2 = spheres[:2] if spheres else (np.zeros((len(obstacles), width)),
                                                   np.zeros(len(obstacles)))  # fmt: skip
        self._model = make_model(self.A, self.B, self.Phi, self.Gamma, self.Qbar, self.H,
                                 self.X_T, self.lb, self.ub, self.target, self.lqr.K,
                                 self.lqr.u_eq, centres, r2, self.gamma, self.relax_weight,
                                 self._steps(scenario, width))  # fmt: skip
        self._work = make_work(self._model)
        self._handle = new_handle(self._model, self._work)

    def _steps(self, scenario, width: int) -> np.ndarray:
        """Each obstacle's predicted move over a period (zero: the frozen reading)."""
        return self.obstacle_velocities(scenario, width) * self.period

    def follow(self, snapshot) -> None:
        """The obstacles moved (:meth:`Controller.follow`): the compiled rows' centres (and
        predicted steps) in place, the scenario the Python rows read; the plan and the
        hold of the input over a period are kept. Else a reset."""
        if self.solver == EXACT and self._compiled_rows:
            model = self._model
            width = model.centres.shape[1]
            centres = moved_centres(snapshot, width, model.r2)
            if centres is None:
                self.reset(snapshot)
                return
            model.centres[:] = centres
            model.step[:] = self._steps(snapshot, width)
        self.scenario = snapshot

    def batched_law(self, scenario):
        from baselines.mpc_cbf_law import MPCCBFLaw

        runs = self.solver == EXACT and self.fallback == "relaxed" and not self.strict
        if not (runs and self._compiled_rows):
            raise CdfbenchError(
                f"the batched path runs MPC-CBF with {EXACT}, the 'relaxed' fallback (not "
                "strict) and circle obstacles only"
            )
        return MPCCBFLaw(*self._model, float(self.eta), float(self.period), self.u_min,
                         self.u_max)  # fmt: skip

    def reference(self, x):
        return self.lqr(x)

    def _guess(self, x: np.ndarray) -> np.ndarray:
        """The predicted states x_0 .. x_N the barriers are linearised at: the last plan
        shifted by a period (its last input repeated), or the LQR's rollout."""
        n, N = self.system.n_x, self.horizon
        if self._plan is None:
            states, xk = [x], x
            for _ in range(N):
                xk = self.A @ xk + self.B @ np.clip(self.lqr(xk), self.u_min, self.u_max)
                states.append(xk)
            return np.array(states)
        U = np.vstack([self._plan[1:], self._plan[-1:]]).reshape(-1)
        X = (self.Phi @ x + self.Gamma @ U).reshape(N, n)
        return np.vstack([x, X])

    def build_qp(self, t, x):
        """Variables: the N m inputs; rows: one discrete CBF row per obstacle and step."""
        n, N = self.system.n_x, self.horizon
        free = self.Phi @ x  # the states' part that does not depend on U
        q = 2.0 * self.Gamma.T @ self.Qbar @ (free - self.X_T)
        points = self._guess(x)  # x_0 = x, then the predicted x_1 .. x_N
        offsets = np.vstack([x, free.reshape(N, n)])  # x_k's U-free part, k = 0..N
        blocks = np.vstack([np.zeros((1, n, N * self.n_u)), self.Gamma.reshape(N, n, -1)])
        keep = 1.0 - self.gamma
        rows, rhs = [], []
        self._barrier_min = math.inf
        ahead = self.period * np.arange(N + 1)[:, None]  # the prediction's times, from now
        velocities = self.obstacle_velocities(self.scenario)  # zero unless the time term
        for ob, w in zip(self.scenario.grown_obstacles, velocities, strict=True):
            shift = ahead * w  # (N + 1, n): the obstacle's predicted move at each step
            at = _outside(ob, points - shift, x)  # in the obstacle's frame
            a = ob.grad_c(at)  # (N + 1, n): the tangent of h at each linearisation point
            # h_lin(x_k) = h(at_k) + a_k (x_k - shift_k - at_k): the tangent there
            lin = (np.einsum("kn,kn->k", a, offsets) + ob.c(at) - np.einsum("kn,kn->k", a, at)
                   - np.einsum("kn,kn->k", a, shift))  # fmt: skip
            a_gamma = np.einsum("kn,knj->kj", a, blocks)  # h_lin(x_k) = a_gamma_k U + lin_k
            rows.append(-(a_gamma[1:] - keep * a_gamma[:-1]))  # h(x_{k+1}) >= keep h(x_k)
            rhs.append(lin[1:] - keep * lin[:-1])
            self._barrier_min = min(self._barrier_min, float(ob.c(x)))
        G = np.vstack(rows) if rows else np.zeros((0, N * self.n_u))  # no obstacle: no row
        h = np.concatenate(rhs) if rhs else np.zeros(0)
        problem = qpsolvers.Problem(self.H, q, G, h, lb=self.lb, ub=self.ub)
        return problem, np.arange(len(h))

    def control(self, t, x):
        x = self.check_state(x, self.system.n_x)
        e = x - self.target
        if self.eta > 0 and math.sqrt(e @ e) <= self.eta:  # np.linalg.norm's arithmetic
            return self._finish(self.lqr(x)), StepInfo(QPStatus.NO_QP, self.solver, mode="local")
        if self._held is not None and t < self._next_solve - 1e-9:
            start = time.perf_counter_ns()
            u = self._held
            info = StepInfo(
                QPStatus.NO_QP,
                self.solver,
                build_time=(time.perf_counter_ns() - start) * 1e-9,
                mode="hold",
            )
            return u, info
        if self.solver == EXACT:
            u, info = self._exact_step(t, x)
            self._held = u
            self._next_solve = t + self.period
            return u, info
        barrier_min = min(
            (float(ob.c(x)) for ob in self.scenario.grown_obstacles), default=math.nan
        )
        u, info = self.solve_step(t, x, barrier_min=barrier_min)
        solution = self.last_solution
        if solution is not None and np.all(np.isfinite(solution[: self.horizon * self.n_u])):
            self._plan = np.asarray(solution[: self.horizon * self.n_u]).reshape(
                self.horizon, self.n_u
            )
        self._held = u
        self._next_solve = t + self.period
        return u, info

    def _exact_step(self, t, x):
        """One solve of the compiled law (module docstring of baselines.mpc_cbf_law)."""
        work = self._work
        u = np.empty(self.n_u)
        start = time.perf_counter_ns()
        if self._compiled_rows:
            outcome, slack, barrier_min, violation = handle_step(x, self._handle, u)
            build = 0.0  # one compiled call: its time is the solve's
        else:
            problem, _ = self.build_qp(t, x)
            barrier_min = self._barrier_min
            _dense_rows(problem, work)
            mid = time.perf_counter_ns()
            build, start = (mid - start) * 1e-9, mid
            outcome, slack, violation = handle_solve_rows(self._handle, u)
        solve = (time.perf_counter_ns() - start) * 1e-9
        plan_before, has_plan = self._plan, work.state[0] > 0
        self._plan = work.plan.copy() if has_plan else None
        self.last_solution = None if outcome == FAILED else self._plan.reshape(-1)
        record = {"barrier_min": barrier_min if self.scenario.grown_obstacles else math.nan}
        if outcome == SOLVED:
            info = StepInfo(QPStatus.OPTIMAL, EXACT, build, solve, violation=violation, **record)
            return self._finish(u), info
        infeasible = outcome == INFEASIBLE
        if self.strict and infeasible:  # the QP that was solved: linearised along the old plan
            self._plan = plan_before
            problem, _ = self.build_qp(t, x)
            message = f"{self.name} QP infeasible (least slack {slack:.3g})"
            raise InfeasibleQP(problem, t, x, message)
        if outcome == FAILED:
            message, relaxed_u = f"{EXACT}: neither the QP nor the relaxed QP solved, u = 0", None
        elif infeasible:
            message, relaxed_u = f"infeasible, least slack {slack:.3g}", u
        else:
            message = (
                f"{EXACT}: no solution (the iteration limit, or infeasible with a least "
                f"slack of {slack:.3g}: a failure on a feasible QP); the relaxed QP's"
            )
            relaxed_u = u
        u = self.fallback_control(x, relaxed_u)
        status = QPStatus.INFEASIBLE if infeasible else QPStatus.SOLVER_ERROR
        return self._finish(u), StepInfo(status, EXACT, build, solve, relaxation=slack,
                                         fallback_used=True, violation=violation, message=message,
                                         **record)  # fmt: skip


def _dense_rows(problem, work) -> None:
    """work's QP (q, C, d) from a qpsolvers problem of :meth:`MPCCBF.build_qp` (its box is
    the model's bounds already)."""
    work.qp.q[:] = problem.q
    work.qp.C[:], work.qp.d[:] = problem.G, problem.h


class MPCCBFTimeTerm(MPCCBF):
    """MPC-CBF predicting the obstacles over its horizon: obstacle k is where its velocity
    at the step takes it, o_k + w_k (t_j - t), at each predicted state x_j (constant
    velocity; decision H23). On a static scene it is MPC-CBF; it runs with MPC-CBF's
    tuned parameters."""

    name = "mpc_cbf_tv"
    time_term = True
    spec = ControllerSpec(
        tuning=MPCCBF.spec.tuning, colour="#332288", dash=(0, (5, 1, 1, 1)),
        family="barrier variant", in_grid=False, batched="own solver", time_term_of="mpc_cbf",
    )  # fmt: skip
