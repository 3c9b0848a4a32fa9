"""``python -m cdfbench perf``: the fast path's ratios, measured interleaved in one run.

Times are medians over states of the paper's Dubins path, each way of solving timed on the
same state in turn (A B C A B C ...), so machine noise hits all of them alike.
"""

from __future__ import annotations

import time

import numpy as np
import qpsolvers
from numba import njit

from cdfbench.controllers import QPCDF, make_controller
from cdfbench.exact_qp import solve_cdf_exact
from cdfbench.simulate import rollout


@njit(cache=True)
def _bare_solves(A, b, active, C, R, lo, hi, beta_p, U, repeat):
    for _ in range(repeat):
        solve_cdf_exact(A, b, active, C, R, lo, hi, beta_p, 0.0, U)


def _dubins_states(count: int):
    from cdfbench.suites.dubins import dubins_scenario

    scenario = dubins_scenario()
    traj = rollout(
        scenario,
        make_controller("qp_cdf", scenario, solver="cdf_exact"),
        scenario.initial_states[0],
    )
    design = scenario.design()
    ctrl = QPCDF("cdf_exact", **design.controllers["qp_cdf"])
    ctrl.reset(design)
    xs = [x[:2] for x in traj.x if np.linalg.norm(x[:2] - ctrl.target) > ctrl.eta + 1e-3]
    idx = np.linspace(0, len(xs) - 1, count).astype(int)
    return design, [xs[i] for i in idx]


def _native_daqp(problem):
    import daqp

    bupper = np.concatenate([problem.ub, problem.h])
    blower = np.concatenate([problem.lb, np.full(len(problem.h), -1e30)])
    sense = np.zeros(len(bupper), dtype=np.int32)
    x, _, exitflag, _ = daqp.solve(problem.P, problem.q, problem.G, bupper, blower, sense)
    return x if exitflag == 1 else None


def time_dubins_step(count: int = 200, repeat: int = 5) -> dict:
    """Median seconds per whole QP-CDF step (rows, build, solve) for each way."""
    design, states = _dubins_states(count)
    ways = {}
    for solver in ["cdf_exact", "piqp", "clarabel", "daqp", "osqp"]:
        if solver == "cdf_exact" or solver in qpsolvers.available_solvers:
            ctrl = QPCDF(solver, **design.controllers["qp_cdf"])
            ctrl.reset(design)
            ways[f"qp_cdf step, {solver}" + ("" if solver == "cdf_exact" else " via qpsolvers")] = (
                lambda x, c=ctrl: c.control(0.0, x)
            )
    if "daqp" in qpsolvers.available_solvers:
        ctrl = QPCDF("daqp", **design.controllers["qp_cdf"])
        ctrl.reset(design)
        ways["qp_cdf step, daqp native"] = lambda x, c=ctrl: _native_daqp(c.build_qp(0.0, x)[0])
    exact = QPCDF("cdf_exact", **design.controllers["qp_cdf"])
    exact.reset(design)
    prepared = []
    for x in states:
        A, b, active = exact.compute_rows(x)
        R = np.zeros_like(A)
        R[0] = exact.nominal_control(x)
        prepared.append((A, b, active, R))
    U = np.empty_like(prepared[0][0])
    beta_p = exact.beta - exact.s_min

    def bare(i, inner=1000):
        A, b, active, R = prepared[i]
        start = time.perf_counter_ns()
        _bare_solves(A, b, active, exact._C, R, exact.u_min, exact.u_max, beta_p, U, inner)
        return (time.perf_counter_ns() - start) * 1e-9 / inner

    for way in ways.values():  # warm up: compile, caches
        way(states[0])
    bare(0, 10)
    samples = {name: [] for name in ways}
    samples["exact solve, bare compiled loop"] = []
    for _ in range(repeat):
        for i, x in enumerate(states):
            for name, way in ways.items():
                start = time.perf_counter_ns()
                way(x)
                samples[name].append((time.perf_counter_ns() - start) * 1e-9)
            samples["exact solve, bare compiled loop"].append(bare(i, 50))
    return {name: float(np.median(v)) for name, v in samples.items()}


def batched_throughput(sizes=(1, 100, 10_000)) -> dict:
    """Controller steps per second of batched QP-CDF rollouts on a 2-D random field."""
    from cdfbench.batch import rollout_batch
    from cdfbench.suites.random_obstacles import START_BOX, random_scenarios

    scenario = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    ctrl = make_controller("qp_cdf", scenario, solver="cdf_exact")
    rng = np.random.default_rng(0)
    rollout_batch(scenario, scenario.initial_states, ctrl)  # compile
    out = {}
    for size in sizes:
        x0s = rng.uniform(
            [START_BOX[0][0], START_BOX[1][0]], [START_BOX[0][1], START_BOX[1][1]], size=(size, 2)
        )
        result = rollout_batch(scenario, x0s, ctrl)
        out[size] = float(result["n_steps"].sum() / result["wall_time_s"])
    return out


def step_scaling(dims=(2, 5, 10), counts=(1, 5, 20), samples: int = 300) -> dict:
    """Median seconds per cdf_exact step for the n-D single integrator with K spheres."""
    from cdfbench.obstacles import Sphere
    from cdfbench.scenarios import Scenario
    from cdfbench.systems import SingleIntegrator

    out = {}
    for n in dims:
        for k in counts:
            rng = np.random.default_rng(n * 100 + k)
            target = np.full(n, 6.0)
            obstacles = [Sphere(rng.uniform(1.0, 5.0, n), 0.3, 0.6) for _ in range(k)]
            scenario = Scenario(
                name="s",
                system=SingleIntegrator(n),
                target=target,
                initial_states=(np.zeros(n),),
                obstacles=obstacles,
            )
            ctrl = QPCDF("cdf_exact", nominal="lqr", eta=0.05)
            ctrl.reset(scenario)
            states = [
                x
                for x in rng.uniform(0, 6, size=(samples * 3, n))
                if all(ob.c(x) > 0.01 for ob in obstacles)
            ][:samples]
            ctrl.control(0.0, states[0])
            times = []
            for x in states:
                start = time.perf_counter_ns()
                ctrl.control(0.0, x)
                times.append((time.perf_counter_ns() - start) * 1e-9)
            out[(n, k)] = float(np.median(times))
    return out


def perf_report() -> str:
    """Measure everything and return the text ``python -m cdfbench perf`` prints."""
    import os

    steps = time_dubins_step()
    lines = [
        "QP-CDF step on the paper's Dubins scenario (rows, build and solve; median over "
        "200 states x 5, interleaved):"
    ]
    fast = steps["qp_cdf step, cdf_exact"]
    bare = steps["exact solve, bare compiled loop"]
    for name, seconds in sorted(steps.items(), key=lambda kv: kv[1]):
        lines.append(f"  {name:<38} {seconds * 1e6:9.2f} us   {seconds / fast:7.1f} x cdf_exact")
    for other in ("piqp", "clarabel"):
        key = f"qp_cdf step, {other} via qpsolvers"
        if key in steps:
            ratio = steps[key] / fast
            lines.append(f"  ratio {other} via qpsolvers / cdf_exact step: {ratio:.1f}")
    if "qp_cdf step, daqp native" in steps:
        lines.append(
            f"  ratio daqp native / cdf_exact step: {steps['qp_cdf step, daqp native'] / fast:.1f}"
        )
    lines.append(f"  ratio cdf_exact step / bare compiled solve: {fast / bare:.1f}")
    lines.append("")
    lines.append(
        f"Batched QP-CDF rollouts, 2-D single integrator, random field ({os.cpu_count()} cores):"
    )
    for size, rate in batched_throughput().items():
        lines.append(f"  B = {size:>6}: {rate:12,.0f} controller steps / s")
    lines.append("")
    lines.append("cdf_exact step time [us] by state dimension n (rows) and obstacles K (columns):")
    scaling = step_scaling()
    counts = sorted({k for _, k in scaling})
    lines.append("  n \\ K " + "".join(f"{k:>9}" for k in counts))
    for n in sorted({n for n, _ in scaling}):
        lines.append(f"  {n:>5} " + "".join(f"{scaling[(n, k)] * 1e6:9.1f}" for k in counts))
    return "\n".join(lines)
