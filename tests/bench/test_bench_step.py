"""Per-step controller time, one group per system, parametrised by controller and solver.

Run: pytest tests/bench --benchmark-only --benchmark-autosave (not part of the default run).
"""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from cdfbench import Scenario, SingleIntegrator, Sphere, make_controller
from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.bench.suites.duffing import duffing_scenario

SOLVERS = [s for s in ("piqp", "osqp", "clarabel", "daqp") if s in qpsolvers.available_solvers]


def integrator_scenario(n, k):
    rng = np.random.default_rng(10 * n + k)
    obstacles = [Sphere(rng.uniform(1.0, 5.0, n), 0.3, 0.6) for _ in range(k)]
    return Scenario(
        name=f"si{n}_k{k}",
        system=SingleIntegrator(n),
        target=np.full(n, 6.0),
        initial_states=(np.zeros(n),),
        obstacles=obstacles,
        controllers={"qp_cdf": {"nominal": "lqr", "eta": 0.05}},
    )


SYSTEMS = {"duffing": duffing_scenario, "dubins": dubins_scenario}
SYSTEMS.update(
    {
        f"si_n{n}_k{k}": (lambda n=n, k=k: integrator_scenario(n, k))
        for n in (2, 5, 10)
        for k in (1, 5, 20)
    }
)
CELLS = (
    [("qp_cdf", s) for s in ["cdf_exact", *SOLVERS]]
    + [("clf_cbf_qp", s) for s in ["cbf_exact", *SOLVERS]]
    + [("mpc_cbf", s) for s in ["mpc_exact", *SOLVERS]]
    + [("grad_rho", None)]
)


def states(scenario, count=50):
    rng = np.random.default_rng(0)
    n = len(scenario.system.goal_dims)
    lo = np.minimum(scenario.target, 0) - 2
    hi = np.maximum(scenario.target, 0) + 2
    out = []
    while len(out) < count:
        p = rng.uniform(lo, hi)
        if all(
            ob.c(np.concatenate([p, [0.0] * (scenario.system.n_x - n)])) > 0.05
            for ob in scenario.obstacles
        ):
            out.append(np.concatenate([p, [0.0] * (scenario.system.n_x - n)]))
    return out


@pytest.mark.parametrize("system", SYSTEMS)
@pytest.mark.parametrize("controller, solver", CELLS)
def test_step(benchmark, system, controller, solver):
    scenario = SYSTEMS[system]()
    from cdfbench.controllers import is_applicable, solver_applies

    if not is_applicable(controller, scenario):
        pytest.skip(f"{controller} does not apply to {system}")
    if not solver_applies(controller, solver, scenario):
        pytest.skip(f"{solver} does not solve {controller}'s QP on {system}")
    ctrl = make_controller(controller, scenario, solver=solver)
    ctrl.reset(scenario)
    xs = states(scenario)
    ctrl.control(0.0, xs[0])
    benchmark.group = f"step-{system}"
    counter = iter(range(1, 10**9))

    def step():  # 10 s apart: a sampled controller (MPC-CBF) solves at every call
        i = next(counter)
        ctrl.control(10.0 * i, xs[i % len(xs)])

    benchmark(step)
