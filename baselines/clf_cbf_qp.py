r"""CLF-CBF-QP (Ames et al., IEEE TAC 2017) on the planar design system.

.. math::

    \min_{u, \delta}\; \tfrac12 \|u - u_{ref}\|^2 + \tfrac12 p\, \delta^2 \quad\text{s.t.}\quad
    L_f V + L_g V u + c V \le \delta,\quad
    L_f h_k + L_g h_k u + \gamma h_k \ge 0 \;\forall k,\quad
    u_{min} \le u \le u_{max},\; \delta \ge 0,

with V = (x - x_T)^T P (x - x_T), h_k = c_k (the obstacle functions QP-CDF uses) and
u_ref = u_eq - K (x - x_T) from the same LQR as QP-CDF, so both track the same nominal.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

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
from cdfbench.exceptions import CdfbenchError, ControllerError, InfeasibleQP
from cdfbench.model.systems import DoubleIntegrator
from cdfbench.solvers.cbf_exact import (
    MAX_SOFT,
    UNCONTROLLED,
    cold_start,
    row_violation,
    solve_relaxed_qp,
    solve_small_qp,
)

from . import cbf_qp_law as law

EXACT = "cbf_exact"  # the exact active-set solver of cdfbench.solvers.cbf_exact (at most 2 inputs)
MAX_INPUTS = 2  # cbf_exact enumerates active sets of at most MAX_INPUTS + 1 variables
EXACT_FALLBACK = "piqp"  # the relaxed QP when cbf_exact cannot (over MAX_SOFT obstacles)


class CLFCBFQP(QPController):
    """The CLF-CBF-QP safety filter; the CBF rows are hard, the CLF is relaxed by delta.

    Args:
        solver: a name in ``qpsolvers.available_solvers``.
        c: CLF decay rate.
        p: weight of the CLF relaxation delta.
        gamma: linear class-K gain of the CBF rows.
        eta: radius around the target where the LQR is applied directly (default: the
            scenario's ``handover_radius``, as for QP-CDF; 0 turns it off).
        u_min, u_max: input bounds (default: the scenario's).
        P, Q, R, nominal_gain: as for QP-CDF (P defaults to the CARE solution; the
            nominal tracked is u_eq - g K (x - x_T), decision V4).
        fallback, relax_weight, strict, solver_settings: see ``QPController``; the CBF rows
            are the relaxable ones (the CLF row already has its delta).
    """

    name = "clf_cbf_qp"
    spec = ControllerSpec(
        tuning={"c": (0.01, 2.0), "gamma": (0.1, 10.0), "p": (1.0, 1000.0),
                "nominal_gain": NOMINAL_GAIN_RANGE},
        colour="#D55E00", dash="--", family="barrier", in_study=True,
        batched="any solver", batched_max_inputs=2,  # the compiled 2-input exact solve
    )  # fmt: skip
    extra_solvers = (EXACT,)

    @classmethod
    def applies_to(cls, system) -> bool:
        """Relative degree one: on the double integrator L_g h = 0 for a position barrier, so
        every CBF row would be uncontrolled (the HOCBF is its row there)."""
        return not isinstance(system, DoubleIntegrator)

    @classmethod
    def solver_applies(cls, solver: str, system) -> bool:
        return solver != EXACT or system.n_u <= MAX_INPUTS

    def __init__(
        self,
        solver: str,
        *,
        c: float = 0.5,
        p: float = 100.0,
        gamma: float = 0.5,
        eta: float | None = None,
        u_min=None,
        u_max=None,
        P=None,
        Q=None,
        R=None,
        nominal_gain: float = 1.0,
        **qp_options,
    ):
        super().__init__(solver, **qp_options)
        self.c = check_number(self.name, "c", c)
        self.p = check_number(self.name, "p", p)
        self.gamma = check_number(self.name, "gamma", gamma)
        self._eta = None if eta is None else check_number(self.name, "eta", eta, strict=False)
        self.eta = self._eta  # the scenario's hand-over radius once reset, if None
        self.set_design(u_min, u_max, P, Q, R, nominal_gain)

    def params(self) -> dict:
        return {
            "c": self.c,
            "p": self.p,
            "gamma": self.gamma,
            "eta": self.eta,
            **({"nominal_gain": self.nominal_gain} if self.nominal_gain != 1.0 else {}),
            "fallback": self.fallback,
            "relax_weight": self.relax_weight,
        }

    def reset(self, scenario) -> None:
        self.eta = handover_radius(self._eta, scenario)
        self.reset_design(scenario)
        self.P = self.P_V
        if self.solver == EXACT:
            self._reset_exact(scenario)

    def follow(self, snapshot) -> None:
        """The obstacles moved (:meth:`Controller.follow`): ``build_qp`` reads them from the
        scenario, the compiled step from its law's rows, moved in place; else a reset."""
        law = self._law if self.solver == EXACT else None
        if law is not None:
            velocities = self.obstacle_velocities(snapshot, law.vel.shape[1])
            if not move_packed(law.obs, snapshot, law.vel, velocities):
                self.reset(snapshot)
                return
        self.scenario = snapshot

    def law_parameters(self) -> dict:
        """The parameters of :data:`baselines.cbf_qp_law.CBFQPLaw` (a variant changes its
        kind, or theta)."""
        return {"kind": law.CLF_CBF, "c_rate": self.c, "p_weight": self.p, "gamma": self.gamma,
                "gamma2": 0.0, "eta": self.eta, "relax_weight": self.relax_weight,
                "theta": 0.0}  # fmt: skip

    def law_record(self, scenario):
        """The :data:`baselines.cbf_qp_law.CBFQPLaw` on ``scenario`` (reset on it), or None
        where the compiled rows do not serve (a system without a code, shapes not spheres)."""
        from cdfbench.solvers.packed_scene import obstacle_width, sphere_arrays, system_code

        code = system_code(self.system)
        spheres = sphere_arrays(scenario.grown_obstacles, obstacle_width(self.system))
        if code is None or spheres is None:
            return None
        centres, r2, rs2 = spheres
        obs = np.ascontiguousarray(np.hstack([centres, r2[:, None], rs2[:, None]]))
        return law.CBFQPLaw(**self.law_parameters(), obs=obs, target=self.target, P=self.P,
                            K=np.ascontiguousarray(self.lqr.K), u_eq=self.lqr.u_eq,
                            lo=self.u_min, hi=self.u_max, code=code,
                            damping=float(getattr(self.system, "damping", 0.0)),
                            vel=self.obstacle_velocities(scenario, centres.shape[1]))  # fmt: skip

    def _reset_exact(self, scenario) -> None:
        """Work arrays for cbf_exact, and the compiled step if the system and shapes allow."""
        m, n_obs = self.n_u, len(scenario.grown_obstacles)
        if not self.solver_applies(EXACT, self.system):
            raise ControllerError(
                f"{EXACT} solves CLF-CBF QPs with at most {MAX_INPUTS} inputs; "
                f"{self.system.name} has {m}: choose a qpsolvers solver"
            )
        rows = 1 + n_obs + 2 * m + 1  # CLF, CBFs, the box, delta >= 0
        self._small = (
            np.empty(m + 1),
            np.empty(m + 1),
            np.empty((rows, m + 1)),
            np.empty(rows),
            np.empty(m + 1),
        )
        self._warm = cold_start()  # the last optimum's active set, tried first
        self._law = self.law_record(scenario)  # the compiled step's, where it serves
        self._bound = None  # the compiled step bound to it (controllers.base.bound_step)
        self._work = (*self._small, self._warm)

    def reference(self, x):
        return self.lqr(x)

    def batched_law(self, scenario):
        if self.system.n_u > 2:
            raise CdfbenchError(f"the batched {self.name} handles at most 2 inputs")
        if self.fallback != "relaxed" or self.strict:
            raise CdfbenchError(
                f"the batched path runs {self.name} with the 'relaxed' fallback (not strict) only"
            )
        return self.law_record(scenario)

    def compiled_law(self):
        if self.solver != EXACT or self._law is None:
            return None
        return law.cbf_qp_step, (self._law, self._work)

    def build_qp(self, t, x):
        """Variables [u, delta]; rows: the CLF, then one CBF row per obstacle."""
        m = self.n_u
        f, g = self.system.f(x), self.system.g(x)
        e = x - self.target
        V = e @ self.P @ e
        grad_V = 2.0 * self.P @ e
        rows = [np.concatenate([grad_V @ g, [-1.0]])]
        rhs = [-(grad_V @ f) - self.c * V]
        self._uncontrolled, self._barrier_min = 0, math.inf
        velocities = self.obstacle_velocities(self.scenario)  # dh/dt = -grad h . w (H23)
        for ob, w in zip(self.scenario.grown_obstacles, velocities, strict=True):
            h = float(ob.c(x))
            grad_h = ob.grad_c(x)
            Lg_h = grad_h @ g
            if np.linalg.norm(Lg_h) < UNCONTROLLED:
                self._uncontrolled += 1
            rows.append(np.concatenate([-Lg_h, [0.0]]))
            rhs.append(grad_h @ f - grad_h @ w + self.gamma * h)
            self._barrier_min = min(self._barrier_min, h)
        P = np.diag(np.concatenate([np.ones(m), [self.p]]))
        q = np.concatenate([-self.lqr(x), [0.0]])
        lb = np.concatenate([self.u_min, [0.0]])
        ub = np.concatenate([self.u_max, [np.inf]])
        problem = qpsolvers.Problem(P, q, np.array(rows), np.array(rhs), lb=lb, ub=ub)
        return problem, np.arange(1, len(rows))

    def control(self, t, x):
        if self.solver == EXACT and self._law is not None:
            return self._compiled_step(t, x)
        x = self.check_state(x, self.system.n_x)
        if self.eta > 0 and np.linalg.norm(x - self.target) <= self.eta:
            return self._finish(self.lqr(x)), StepInfo(QPStatus.NO_QP, self.solver, mode="local")
        if self.solver == EXACT:
            return self._exact_step(t, x)
        u, info = self.solve_step(t, x)
        return u, replace(info, uncontrolled_rows=self._uncontrolled, barrier_min=self._barrier_min)

    def _compiled_step(self, t, x):
        """The fast path: hand-over, rows, exact solve (and the relaxed QP) in one compiled
        call, the batched loop's (:func:`baselines.cbf_qp_law.cbf_qp_step`)."""
        if not is_plain_state(x, self.system.n_x):
            x = np.ascontiguousarray(self.check_state(x, self.system.n_x))
        u = np.empty(self.n_u)
        start = time.perf_counter_ns()
        if self._bound is None:  # the first step after reset binds the compiled step
            self._bound, found = bound_step(law.cbf_qp_step, (self._law, self._work), x, u)
        else:
            found = self._bound(x, u)
        status, relaxation, violation, barrier_min, uncontrolled = found
        elapsed = (time.perf_counter_ns() - start) * 1e-9  # rows and solve: one call
        record = {"uncontrolled_rows": uncontrolled, "barrier_min": barrier_min}
        if status in (law.OPTIMAL, law.RELAXED):
            self.last_solution = self._small[4].copy()
        if status == law.OPTIMAL:
            self._previous_u = u
            info = StepInfo(QPStatus.OPTIMAL, EXACT, 0.0, elapsed, violation=violation, **record)
            return u, info
        if status == law.LOCAL:
            self._previous_u = u
            return u, StepInfo(QPStatus.NO_QP, EXACT, mode="local")
        if status == law.NONFINITE:  # the general path's message
            raise ControllerError(f"{self.name} got a state it cannot use: {x}")
        if status == law.UNSOLVED:
            return over_max_soft(self, t, x, record)
        return infeasible_step(self, t, x, u, relaxation, violation, 0.0, elapsed, record)

    def _exact_step(self, t, x):
        """The QP from :meth:`build_qp` (shapes the compiled rows do not cover) as dense
        (diag H, q, G, h) with the box as rows, solved exactly, and the relaxed QP exactly
        too when it has no solution (with more than MAX_SOFT obstacles, through qpsolvers
        with EXACT_FALLBACK)."""
        H, q, G, h, w = self._small
        n_obs = len(self.scenario.grown_obstacles)
        start = time.perf_counter_ns()
        problem, _ = self.build_qp(t, x)
        dense_rows(problem, H, q, G, h)
        mid = time.perf_counter_ns()
        found = solve_small_qp(H, q, G, h, w, self._warm)
        relaxation = 0.0 if found else solve_relaxed_qp(H, q, G, h, 1, n_obs, self.relax_weight, w)
        end = time.perf_counter_ns()
        build, solve = (mid - start) * 1e-9, (end - mid) * 1e-9
        record = {"uncontrolled_rows": self._uncontrolled, "barrier_min": self._barrier_min}
        if relaxation < 0:
            return over_max_soft(self, t, x, record)
        self.last_solution = w.copy()
        # the relaxed rows hold by their slacks
        violation = row_violation(G, h, w, 1, 0 if found else n_obs)
        if found:
            info = StepInfo(QPStatus.OPTIMAL, EXACT, build, solve, violation=violation, **record)
            return self._finish(w[: self.n_u]), info
        return infeasible_step(self, t, x, w[:self.n_u].copy(), relaxation, violation, build,
                               solve, record)  # fmt: skip


class CLFCBFQPTimeTerm(CLFCBFQP):
    """CLF-CBF-QP with the time derivative of a moving barrier in each row: for obstacle k
    translating at w_k, h_k(x, t) = c_k(x - o_k(t)) and the row is
    L_f h + L_g h u - grad h . w_k + gamma h >= 0 (decision H23). On a static scene it is
    CLF-CBF-QP; in a moving one it differs from CLF-CBF-QP's frozen reading by the term
    alone (it runs with CLF-CBF-QP's tuned parameters)."""

    name = "clf_cbf_qp_tv"
    time_term = True
    spec = ControllerSpec(
        tuning=CLFCBFQP.spec.tuning, colour="#D55E00", dash=(0, (5, 1, 1, 1)),
        family="barrier variant", in_grid=False, batched="any solver", batched_max_inputs=2,
        time_term_of="clf_cbf_qp",
    )  # fmt: skip


def over_max_soft(controller, t, x, record):
    """An infeasible QP with more than MAX_SOFT CBF rows, whose relaxed QP cbf_exact does
    not solve: qpsolvers' EXACT_FALLBACK solves it (the step still recorded as cbf_exact's).
    ``controller``: CLF-CBF-QP (and its variants) or the car-native CBF-QP."""
    u, info = controller.solve_step(t, x, solver=EXACT_FALLBACK)
    message = f"{EXACT}: no solution, over {MAX_SOFT} CBF rows; {EXACT_FALLBACK}: "
    return u, replace(info, solver=EXACT, message=message + info.message, **record)


def infeasible_step(controller, t, x, relaxed_u, relaxation, violation, build, solve, record):
    """cbf_exact found no solution and solved the relaxed QP: strict raises (with the QP of
    ``build_qp``), else the controller's fallback policy acts."""
    if controller.strict:
        problem, _ = controller.build_qp(t, x)
        message = f"{controller.name} QP infeasible (least slack {relaxation:.3g})"
        raise InfeasibleQP(problem, t, x, message)
    u = controller.fallback_control(x, relaxed_u)
    return controller._finish(u), StepInfo(
        QPStatus.INFEASIBLE,
        EXACT,
        build,
        solve,
        relaxation=relaxation,
        fallback_used=True,
        violation=violation,
        message=f"infeasible, least slack {relaxation:.3g}",
        **record,
    )


def dense_rows(problem, H, q, G, h) -> None:
    """Fill the cbf_exact arrays from a ``qpsolvers.Problem`` with a diagonal P: the rows
    G w <= h, then each finite bound as a row."""
    n_w = problem.P.shape[0]
    H[:] = np.diag(problem.P)
    q[:] = problem.q
    k = len(problem.h)
    G[:k], h[:k] = problem.G, problem.h
    G[k:] = 0.0
    for i in range(n_w):
        for side, bound in ((1.0, problem.ub[i]), (-1.0, problem.lb[i])):
            if np.isfinite(bound):
                G[k, i], h[k] = side, side * bound
                k += 1
    G[k:], h[k:] = 0.0, 1.0  # unused rows: 0 <= 1
