"""Solving the controllers' small QPs through qpsolvers, timed, with failures as values."""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import qpsolvers
import scipy.sparse as sp

from cdfbench.exceptions import UnknownName


@dataclass(frozen=True)
class QPResult:
    """x is None unless the solver reported success with a finite answer."""

    x: np.ndarray | None
    solve_time: float
    message: str = ""

    @property
    def found(self) -> bool:
        return self.x is not None


def check_solver(solver: str) -> str:
    """Return ``solver`` if qpsolvers has it installed, else raise with the known ones."""
    if solver not in qpsolvers.available_solvers:
        raise UnknownName("solver", solver, qpsolvers.available_solvers)
    return solver


def _for_solver(problem: qpsolvers.Problem, solver: str) -> qpsolvers.Problem:
    """Sparse-only solvers get CSC matrices (qpsolvers would convert and warn each call)."""
    if solver in qpsolvers.dense_solvers:
        return problem
    csc = sp.csc_matrix
    return qpsolvers.Problem(
        csc(problem.P),
        problem.q,
        None if problem.G is None else csc(problem.G),
        problem.h,
        None if problem.A is None else csc(problem.A),
        problem.b,
        problem.lb,
        problem.ub,
    )


def solve(problem: qpsolvers.Problem, solver: str, **settings) -> QPResult:
    """Solve ``problem``; any solver exception or non-finite answer becomes ``x=None``."""
    problem = _for_solver(problem, solver)
    start = time.perf_counter_ns()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solution = qpsolvers.solve_problem(problem, solver=solver, **settings)
    except Exception as exc:  # solvers raise anything; a failed solve is data here
        elapsed = (time.perf_counter_ns() - start) * 1e-9
        return QPResult(None, elapsed, f"{solver} raised {type(exc).__name__}: {exc}")
    elapsed = (time.perf_counter_ns() - start) * 1e-9
    if not solution.found or solution.x is None:
        return QPResult(None, elapsed, f"{solver} found no solution")
    x = np.asarray(solution.x, dtype=float)
    if not np.all(np.isfinite(x)):
        return QPResult(None, elapsed, f"{solver} returned a non-finite solution")
    return QPResult(x, elapsed)


def constraint_violation(problem: qpsolvers.Problem, x: np.ndarray) -> float:
    """Largest violation of G x <= h, A x = b and lb <= x <= ub at x (0 if all hold)."""
    worst = 0.0
    if problem.G is not None and len(problem.h):
        worst = max(worst, float(np.max(problem.G @ x - problem.h)))
    if problem.A is not None and len(problem.b):
        worst = max(worst, float(np.max(np.abs(problem.A @ x - problem.b))))
    if problem.lb is not None:
        worst = max(worst, float(np.max(problem.lb - x)))
    if problem.ub is not None:
        worst = max(worst, float(np.max(x - problem.ub)))
    return max(worst, 0.0)


def relax_rows(problem: qpsolvers.Problem, rows, weight: float) -> qpsolvers.Problem:
    """Add a slack sigma_r >= 0 to each inequality row r in ``rows``, cost weight * sigma^2.

    Row r of G w <= h becomes G_r w - sigma_r <= h_r. With the box bounds kept hard, the
    relaxed QP of every cdfbench controller is feasible by construction.
    """
    rows = np.asarray(rows, dtype=int)
    k, n = rows.size, problem.P.shape[0]
    G = np.hstack([problem.G, np.zeros((problem.G.shape[0], k))])
    G[rows, n + np.arange(k)] = -1.0
    P = np.zeros((n + k, n + k))
    P[:n, :n] = problem.P
    P[n:, n:] = 2.0 * weight * np.eye(k)
    return qpsolvers.Problem(
        P,
        np.concatenate([problem.q, np.zeros(k)]),
        G,
        problem.h,
        problem.A,
        problem.b,
        None if problem.lb is None else np.concatenate([problem.lb, np.zeros(k)]),
        None if problem.ub is None else np.concatenate([problem.ub, np.full(k, np.inf)]),
    )


# Solver settings presets, after qpbenchmark's: "default" leaves each solver's defaults;
# "high_accuracy" asks for eps_abs 1e-9, eps_rel 0 (or the solver's closest knobs).
SETTINGS_PRESETS: dict[str, dict[str, dict]] = {
    "default": {},
    "high_accuracy": {
        "clarabel": {
            "tol_gap_abs": 1e-9,
            "tol_gap_rel": 0.0,
            "tol_feas": 1e-9,
            "tol_ktratio": 1e-9,
        },
        "osqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "polish": True, "max_iter": 100_000},
        "piqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
        "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
        "scs": {"eps_abs": 1e-9, "eps_rel": 0.0},
    },
}


def preset_settings(preset: str, solver: str) -> dict:
    """The keyword settings ``preset`` gives ``solver`` (empty where it has none)."""
    if preset not in SETTINGS_PRESETS:
        raise UnknownName("settings preset", preset, SETTINGS_PRESETS)
    return dict(SETTINGS_PRESETS[preset].get(solver, {}))
