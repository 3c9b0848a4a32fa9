"""How far each solver's QP-CDF control is from a high-accuracy reference, state by state.

The reference is quadprog (an exact active-set method) where installed, else clarabel at
the high-accuracy preset. States are drawn, with a fixed seed, outside the obstacles and
the LQR region of the paper's two scenarios and a random field; only states where the
reference finds the QP feasible count.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import qpsolvers

from cdfbench.controllers import QPCDF, QPStatus
from cdfbench.solvers.qp import SETTINGS_PRESETS, preset_settings


def _scenarios():
    from cdfbench.bench.suites.dubins import dubins_scenario
    from cdfbench.bench.suites.duffing import duffing_scenario
    from cdfbench.bench.suites.random_obstacles import random_scenarios

    field = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    return [
        (duffing_scenario(), np.array([-2.0, -2.0]), np.array([2.0, 2.0])),
        (dubins_scenario().design(), np.array([-1.0, -3.5]), np.array([11.0, 3.5])),
        (field, np.array([0.0, -4.0]), np.array([10.0, 4.0])),
    ]


def _states(controller, scenario, lo, hi, rng, count):
    out = []
    while len(out) < count:
        x = rng.uniform(lo, hi)
        if any(ob.c(x) <= 0.01 for ob in scenario.obstacles):
            continue
        if np.linalg.norm(x - controller.target) <= controller.eta + 2 * controller.eps:
            continue
        out.append(x)
    return out


def measure_accuracy(solvers=None, states_per_scenario: int = 100, seed: int = 0) -> pd.DataFrame:
    """One row per (solver, preset): states compared, max and median |u - u_ref|, and how
    often the solver's status differs from the reference's."""
    reference = "quadprog" if "quadprog" in qpsolvers.available_solvers else "clarabel"
    if solvers is None:
        solvers = [
            s
            for s in ("piqp", "osqp", "clarabel", "daqp", "proxqp")
            if s in qpsolvers.available_solvers
        ] + ["cdf_exact"]
    rng = np.random.default_rng(seed)
    samples = []
    for scenario, lo, hi in _scenarios():
        params = dict(scenario.controllers.get("qp_cdf", {}))
        ref = QPCDF(
            reference, solver_settings=preset_settings("high_accuracy", reference), **params
        )
        ref.reset(scenario)
        for x in _states(ref, scenario, lo, hi, rng, states_per_scenario):
            u, info = ref.control(0.0, x)
            samples.append((scenario, params, x, u, info.qp_status))
    rows = []
    for solver in solvers:
        presets = ["exact"] if solver == "cdf_exact" else list(SETTINGS_PRESETS)
        for preset in presets:
            settings = {} if preset == "exact" else preset_settings(preset, solver)
            deviations, mismatched = [], 0
            controllers = {}
            for scenario, params, x, u_ref, status_ref in samples:
                key = id(scenario)
                if key not in controllers:
                    controllers[key] = QPCDF(solver, solver_settings=settings, **params)
                    controllers[key].reset(scenario)
                u, info = controllers[key].control(0.0, x)
                if (info.qp_status is QPStatus.OPTIMAL) != (status_ref is QPStatus.OPTIMAL):
                    mismatched += 1
                elif status_ref is QPStatus.OPTIMAL:
                    deviations.append(float(np.max(np.abs(u - u_ref))))
            rows.append(
                {
                    "solver": solver,
                    "settings": preset,
                    "states": len(deviations),
                    "max_deviation": max(deviations, default=np.nan),
                    "median_deviation": float(np.median(deviations)) if deviations else np.nan,
                    "status_mismatches": mismatched,
                    "reference": f"{reference} (high_accuracy)",
                }
            )
    return pd.DataFrame(rows)
