"""``python -m cdfbench perf``: the fast path's ratios, measured interleaved in one run.

Times are medians over states of the paper's Dubins path. For each state every way of
solving runs ``inner`` times in a row (warm, as in a rollout) and the ways take turns state
by state, so machine noise hits all of them alike.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import qpsolvers
from numba import njit

from baselines.mpc_cbf_law import mpc_cbf_solve
from cdfbench.controllers import QPCDF, make_controller
from cdfbench.sim.rollout import rollout
from cdfbench.solvers.cdf_exact import CDFQP
from cdfbench.solvers.cdf_step import qp_cdf_control
from cdfbench.studies.perf_casadi import casadi_lines
from cdfbench.studies.perf_controllers import (
    _bare_solves,
    _random_field,
    batched_lines,
    like_with_like_lines,
    size_lines,
)

BARE, COMPILED, PYTHON = (
    "exact solve alone, compiled loop",
    "whole step (rows, build, solve), compiled",
    "control() from Python, cdf_exact",
)


@njit(cache=True)
def _compiled_steps(x, law, work, u, repeat):
    for _ in range(repeat):
        qp_cdf_control(x, law, work, u)


def _dubins_states(count: int):
    from cdfbench.bench.suites.dubins import dubins_scenario

    scenario = dubins_scenario()
    traj = rollout(
        scenario,
        make_controller("qp_cdf", scenario, solver="cdf_exact"),
        scenario.initial_states[0],
    )
    design = scenario.design()
    ctrl = QPCDF("cdf_exact", **design.controllers.get("qp_cdf", {}))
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


def time_dubins_step(count: int = 200, inner: int = 5, compiled_inner: int = 200) -> dict:
    """Median seconds per QP-CDF step for each way: the bare solve and the whole step in
    compiled loops, and ``control()`` from Python with cdf_exact and through qpsolvers."""
    design, states = _dubins_states(count)
    ways = {}
    for solver in ["cdf_exact", "piqp", "clarabel", "daqp", "osqp"]:
        if solver == "cdf_exact" or solver in qpsolvers.available_solvers:
            ctrl = QPCDF(solver, **design.controllers.get("qp_cdf", {}))
            ctrl.reset(design)
            name = PYTHON if solver == "cdf_exact" else f"control() via qpsolvers, {solver}"
            ways[name] = lambda x, c=ctrl: c.control(0.0, x)
    for solver in ("cbf_exact", "piqp"):  # the baseline's step on the same states
        ctrl = make_controller("clf_cbf_qp", design, solver=solver)
        ctrl.reset(design)
        ways[f"clf_cbf_qp control(), {solver}"] = lambda x, c=ctrl: c.control(0.0, x)
    if "daqp" in qpsolvers.available_solvers:
        ctrl = QPCDF("daqp", **design.controllers.get("qp_cdf", {}))
        ctrl.reset(design)
        ways["rows in Python, daqp native"] = lambda x, c=ctrl: _native_daqp(c.build_qp(0.0, x)[0])
    exact = QPCDF("cdf_exact", **design.controllers.get("qp_cdf", {}))
    exact.reset(design)
    law, work, u = exact._law, exact._work, np.empty(exact.n_u)
    prepared = []
    for x in states:
        A, b, active = exact.compute_rows(x)
        R = exact.pull_points(x)
        prepared.append((A, b, active, R))
    U = np.empty_like(prepared[0][0])
    beta_p = exact.beta - exact.s_min

    def bare(i, repeat):
        A, b, active, R = prepared[i]
        qp = CDFQP(A, b, active, exact._C, R, exact.u_min, exact.u_max)
        _bare_solves(qp, beta_p, U, repeat)

    compiled = {
        BARE: lambda i, repeat: bare(i, repeat),
        COMPILED: lambda i, repeat: _compiled_steps(states[i], law, work, u, repeat),
    }
    for way in ways.values():  # warm up: compile, caches
        way(states[0])
    for way in compiled.values():
        way(0, 2)
    samples = {name: [] for name in [*compiled, *ways]}
    for i, x in enumerate(states):
        for name, way in compiled.items():
            way(i, 2)
            start = time.perf_counter_ns()
            way(i, compiled_inner)
            samples[name].append((time.perf_counter_ns() - start) * 1e-9 / compiled_inner)
        for name, way in ways.items():
            way(x)
            start = time.perf_counter_ns()
            for _ in range(inner):
                way(x)
            samples[name].append((time.perf_counter_ns() - start) * 1e-9 / inner)
    return {name: float(np.median(v)) for name, v in samples.items()}


@njit(cache=True)
def _mpc_solves(x, model, work, plan, warm, n_warm, u, repeat):
    """``repeat`` compiled MPC-CBF solves at x, each from the same plan and warm rows."""
    for _ in range(repeat):
        work.plan[:, :] = plan
        work.state[0] = 1.0
        work.solver.warm[: warm.size] = warm
        work.solver.warm_count[0] = n_warm
        mpc_cbf_solve(x, model, work, u)


def mpc_solve_states(system: str = "single_integrator", count: int = 200) -> tuple:
    """The scenario (random field 0) and at most ``count`` MPC-CBF solves of its mpc_exact
    rollouts from every start (evenly spaced; all of them when fewer): (state, plan, warm
    rows) as each solve found them."""
    scenario = _random_field(system)
    records = []
    for x0 in scenario.initial_states:
        ctrl = make_controller("mpc_cbf", scenario, solver="mpc_exact")
        solve = ctrl._exact_step

        def spy(t, x, c=ctrl, solve=solve):
            w = c._work
            if w.state[0] > 0:  # a solve with a plan: a rollout's usual one
                count = int(w.solver.warm_count[0])
                records.append((x.copy(), w.plan.copy(), w.solver.warm[:count].copy()))
            return solve(t, x)

        ctrl._exact_step = spy
        rollout(scenario, ctrl, x0)
    idx = np.linspace(0, len(records) - 1, min(count, len(records))).astype(int)
    return scenario, [records[i] for i in idx]


def time_mpc_solve(system: str = "single_integrator", count: int = 200, inner: int = 5,
                   compiled_inner: int = 50, solves=None) -> dict:  # fmt: skip
    """Median seconds per MPC-CBF solve (N = 8) at the solves of its own rollouts on random
    field 0, each way from the same plan (and, for mpc_exact, the same warm rows): the
    compiled solve (rows and QP) in a compiled loop, warm and cold, ``control()`` from
    Python with mpc_exact and through qpsolvers' backends; the ways take turns per state.
    ``solves``: :func:`mpc_solve_states`' answer, if already drawn."""
    scenario, records = solves or mpc_solve_states(system, count)
    exact = make_controller("mpc_cbf", scenario, solver="mpc_exact")
    exact.reset(scenario)
    model, work, u = exact._model, exact._work, np.empty(exact.n_u)
    none = np.zeros(0, dtype=np.int64)

    def from_python(c, x, plan, warm):
        c._held = None
        if c.solver == "mpc_exact":
            c._work.plan[:] = plan
            c._work.state[0] = 1.0
            c._work.solver.warm[: warm.size] = warm
            c._work.solver.warm_count[0] = warm.size
        c._plan = plan
        c.control(0.0, x)

    ways = {
        "compiled solve, warm": lambda x, plan, warm, r: _mpc_solves(x, model, work, plan, warm,
                                                                    warm.size, u, r),
        "compiled solve, cold": lambda x, plan, warm, r: _mpc_solves(x, model, work, plan, none,
                                                                    0, u, r),
    }  # fmt: skip
    python = {}
    for solver in ("mpc_exact", "daqp", "piqp", "clarabel", "osqp"):
        if solver == "mpc_exact" or solver in qpsolvers.available_solvers:
            c = make_controller("mpc_cbf", scenario, solver=solver)
            c.reset(scenario)
            python[f"control(), {solver}"] = lambda x, plan, warm, c=c: from_python(
                c, x, plan, warm
            )
    for way in ways.values():
        way(*records[0], 2)
    for way in python.values():
        way(*records[0])
    samples = {name: [] for name in [*ways, *python]}
    for x, plan, warm in records:
        for name, way in ways.items():
            start = time.perf_counter_ns()
            way(x, plan, warm, compiled_inner)
            samples[name].append((time.perf_counter_ns() - start) * 1e-9 / compiled_inner)
        for name, way in python.items():
            start = time.perf_counter_ns()
            for _ in range(inner):
                way(x, plan, warm)
            samples[name].append((time.perf_counter_ns() - start) * 1e-9 / inner)
    return {name: float(np.median(v)) for name, v in samples.items()}


def batched_throughput(sizes=(1, 100, 10_000)) -> dict:
    """Controller steps per second of batched QP-CDF rollouts on a 2-D random field."""
    from cdfbench.bench.suites.random_obstacles import START_BOX
    from cdfbench.sim.batch import rollout_batch

    scenario = _random_field()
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


def ring_states(scenario, count: int, rng) -> list[np.ndarray]:
    """``count`` states in the sensing shells of ``scenario``'s spheres (a sphere chosen
    uniformly, a radius uniform between its radius and its sensing radius, a uniform
    direction), outside every obstacle: where the density's constraints are active."""
    spheres, states = list(scenario.obstacles), []
    while len(states) < count:
        ob = spheres[rng.integers(len(spheres))]
        direction = rng.standard_normal(ob.center.size)
        x = ob.center + rng.uniform(ob.radius, ob.sensing_radius) * direction / np.linalg.norm(
            direction
        )
        if all(other.c(x) > 0.01 for other in spheres):
            states.append(x)
    return states


def qp_scaling(dims=(2, 3, 5, 10), count: int = 5, samples: int = 60, inner: int = 5,
               scenes: dict | None = None, params: dict | None = None) -> dict:  # fmt: skip
    """Median seconds per ``control()`` of QP-CDF and CLF-CBF-QP on the n-D single
    integrator, both through qpsolvers' piqp (like for like: the exact CLF-CBF solver
    takes at most 2 inputs), and QP-CDF's own cdf_exact; the three take turns per state.
    QP-CDF's QP has (n + 1) n + 1 variables, CLF-CBF-QP's n + 1. Without ``scenes``
    ({n: scenario}) on ``count`` random spheres at states uniform in their box; with
    them, at states in the scenes' sensing shells (:func:`ring_states`), each controller
    with its ``params`` ({name: parameters})."""
    from cdfbench.model.obstacles import Sphere
    from cdfbench.model.scenario import Scenario
    from cdfbench.model.systems import SingleIntegrator

    params = params or {}
    out = {}
    for n in dims:
        rng = np.random.default_rng(n)
        if scenes is None:
            spheres = [Sphere(rng.uniform(1.0, 5.0, n), 0.3, 0.6) for _ in range(count)]
            scenario = Scenario(name="s", system=SingleIntegrator(n), target=np.full(n, 6.0),
                                initial_states=(np.zeros(n),), obstacles=spheres)  # fmt: skip
            states = [x for x in rng.uniform(0, 6, size=(samples * 3, n))
                      if all(ob.c(x) > 0.01 for ob in spheres)][:samples]  # fmt: skip
        else:
            scenario = scenes[n]
            states = ring_states(scenario, samples, rng)
        ways = {
            f"{name}, {solver}": make_controller(name, scenario, solver=solver,
                                                 **dict(params.get(name, {})))
            for name, solver in (("qp_cdf", "cdf_exact"), ("qp_cdf", "piqp"),
                                 ("clf_cbf_qp", "piqp"))
        }  # fmt: skip
        for controller in ways.values():
            controller.reset(scenario)
        times = {way: [] for way in ways}
        for x in states:
            for way, controller in ways.items():
                controller.control(0.0, x)
                start = time.perf_counter_ns()
                for _ in range(inner):
                    controller.control(0.0, x)
                times[way].append((time.perf_counter_ns() - start) * 1e-9 / inner)
        for way, values in times.items():
            out[(n, way)] = float(np.median(values))
    return out


def write_perf_section(text: str, reports_dir) -> Path:
    """grid.md's performance section (``reports_dir/performance.md``) from ``perf``'s text."""
    from cdfbench.report.sections import write_section

    body = ("Written by `python -m cdfbench perf` (ratios from one run on this machine; "
            f"absolute times vary).\n\n```\n{text.rstrip()}\n```")  # fmt: skip
    return write_section(Path(reports_dir) / "performance.md", body, title="Performance",
                         summary="", place="grid", order=50)  # fmt: skip


def perf_report() -> str:
    """Measure everything and return the text ``python -m cdfbench perf`` prints."""
    import os

    steps = time_dubins_step()
    lines = [
        "QP-CDF step on the paper's Dubins scenario (median over 200 states; per state each "
        "way runs warm,",
        "200 times in a compiled loop or 5 times from Python, the ways taking turns):",
    ]
    fast = steps[PYTHON]
    for name, seconds in sorted(steps.items(), key=lambda kv: kv[1]):
        lines.append(f"  {name:<42} {seconds * 1e6:9.2f} us   {seconds / fast:7.2f} x control()")
    for other in ("piqp", "clarabel"):
        key = f"control() via qpsolvers, {other}"
        if key in steps:
            ratio = steps[key] / fast
            lines.append(f"  ratio control() {other} via qpsolvers / cdf_exact: {ratio:.1f}")
    if "rows in Python, daqp native" in steps:
        ratio = steps["rows in Python, daqp native"] / fast
        lines.append(f"  ratio daqp native (rows in Python) / cdf_exact control(): {ratio:.1f}")
    bare = steps[BARE]
    lines.append(f"  ratio whole compiled step / bare solve: {steps[COMPILED] / bare:.1f}")
    lines.append(f"  ratio control() from Python / bare solve: {fast / bare:.1f}")
    lines.append("")
    solves = mpc_solve_states()
    mpc = time_mpc_solve(solves=solves)
    lines.append(
        "MPC-CBF solve (N = 8, T = 0.2 s) at the solves of its rollouts on random field 0, "
        "single_integrator"
    )
    lines.append(
        f"(median over {len(solves[1])} solves, each way from the same plan; compiled: 50 in a "
        "loop, from Python: 5; the ways taking turns):"
    )
    warm = mpc["compiled solve, warm"]
    for name, seconds in sorted(mpc.items(), key=lambda kv: kv[1]):
        lines.append(f"  {name:<42} {seconds * 1e6:9.2f} us   {seconds / warm:7.2f} x compiled")
    for other in ("piqp", "daqp"):
        if f"control(), {other}" in mpc:
            ratio = mpc[f"control(), {other}"] / mpc["control(), mpc_exact"]
            lines.append(f"  ratio control() {other} via qpsolvers / mpc_exact: {ratio:.1f}")
    lines.append("")
    lines += casadi_lines(*solves, _mpc_solves)
    lines.append("")
    lines.append(
        f"Batched QP-CDF rollouts, 2-D single integrator, random field ({os.cpu_count()} cores):"
    )
    for size, rate in batched_throughput().items():
        lines.append(f"  B = {size:>6}: {rate:12,.0f} controller steps / s")
    lines.append("")
    for system in ("single_integrator", "double_integrator", "dubins"):
        lines += like_with_like_lines(system)
        lines.append("")
    lines += size_lines()
    lines.append("")
    lines += batched_lines()
    lines.append("")
    lines.append(
        "control() [us] on the n-D single integrator with 5 spheres (median over 60 states, "
        "taking turns; QP-CDF's QP has (n + 1) n + 1 variables, CLF-CBF-QP's n + 1):"
    )
    qp = qp_scaling()
    ways = list(dict.fromkeys(way for _, way in qp))
    lines.append("  n      " + "".join(f"{way:>20}" for way in ways) + "   CLF / QP-CDF (piqp)")
    for n in sorted({n for n, _ in qp}):
        ratio = qp[(n, "clf_cbf_qp, piqp")] / qp[(n, "qp_cdf, piqp")]
        cells = "".join(f"{qp[(n, way)] * 1e6:20.2f}" for way in ways)
        lines.append(f"  {n:>5}  {cells}   {ratio:8.2f}")
    return "\n".join(lines)
