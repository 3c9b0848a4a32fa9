"""Every controller timed like with like (``python -m cdfbench perf``): per controller the
compiled step, the bare solve where there is one and ``control()`` from Python, measured in
one interleaved run; the compiled step against the state dimension n and the obstacle count
K; and batched steps per second on every study system.

Each controller runs with its main solver (the study's). The compiled step is the law its
``compiled_law()`` names (the batched loop's), timed in a compiled loop; the bare solve is
the QP solver alone on the rows of the same state. Per state the controllers and ways take
turns, so machine noise hits all of them alike; the numbers are medians over the states.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from baselines.cbf_qp_law import OPTIMAL
from cdfbench.controllers import CONTROLLERS, QPCDF, is_applicable, make_controller
from cdfbench.solvers.cbf_exact import solve_small_qp
from cdfbench.solvers.cdf_exact import CDFQP, solve_cdf_exact
from cdfbench.studies.defaults import default_solver

WAYS = ("compiled step", "bare solve", "control()")
DIMS, COUNTS = (2, 3, 5, 10), (1, 5, 20)
BATCHED_SYSTEMS = ("single_integrator", "dubins", "bicycle", "double_integrator")


@njit  # not cached: numba's cache cannot key a function argument (it never hits, and an
def _steps(step, x, args, u, repeat):  # index entry from another process fails to load)
    """``repeat`` compiled calls of a controller's law at x."""
    for _ in range(repeat):
        step(x, *args, u)


@njit(cache=True)
def _bare_solves(qp, beta_p, U, repeat):
    scratch = np.empty(3 * qp.A.shape[1])
    for _ in range(repeat):
        solve_cdf_exact(qp, beta_p, 0.0, U, scratch)


@njit(cache=True)
def _small_solves(H, q, G, h, w, warm, repeat):
    for _ in range(repeat):
        solve_small_qp(H, q, G, h, w, warm)


def _bare_solve(controller, x):
    """A function of ``repeat`` running the controller's QP solver alone on its rows at x
    (None for a law without a QP, or a state where the step solves none)."""
    if isinstance(controller, QPCDF):
        if np.linalg.norm(x - controller.target) <= controller.eta:
            return None
        A, b, active = controller.compute_rows(x)
        R = controller.pull_points(x)
        U = np.empty_like(A)
        beta_p = controller.beta - controller.s_min
        lo, hi, C = controller.u_min, controller.u_max, controller._C
        qp = CDFQP(A, b, active, C, R, lo, hi)
        return lambda repeat: _bare_solves(qp, beta_p, U, repeat)
    found = controller.compiled_law()
    if found is None or not hasattr(controller, "_small"):  # no small QP: a closed form
        return None
    step, args = found
    u = np.empty(controller.n_u)
    outcome = step(x, *args, u)  # cbf_qp_step: fills the rows at x
    if outcome[0] != OPTIMAL:  # the hand-over, or a relaxed step: not the plain solve
        return None
    H, q, G, h, w = (a.copy() for a in controller._small)
    warm = controller._warm.copy()
    return lambda repeat: _small_solves(H, q, G, h, w, warm, repeat)


def _random_field(system: str = "single_integrator"):
    from cdfbench.bench.suites.random_obstacles import random_scenarios

    return random_scenarios(0, n_fields=1, systems=(system,))[0]


def batched_rates(size: int = 1000, system: str = "single_integrator") -> dict:
    """Controller steps per second of batched rollouts of every controller with a batched
    path, the same ``size`` starts (at rest) on random field 0 of ``system`` (all cores)."""
    from cdfbench.bench.suites.random_obstacles import START_BOX
    from cdfbench.controllers import CONTROLLERS, is_applicable
    from cdfbench.sim.batch import rollout_batch
    from cdfbench.studies.defaults import default_solver, runs_batched

    scenario = _random_field(system)
    rng = np.random.default_rng(2)
    x0s = rng.uniform(
        [START_BOX[0][0], START_BOX[1][0]], [START_BOX[0][1], START_BOX[1][1]], size=(size, 2)
    )
    x0s = np.hstack([x0s, np.zeros((size, scenario.system.n_x - 2))])
    out = {}
    for name in CONTROLLERS:
        solver = default_solver(name, True, scenario) if is_applicable(name, scenario) else None
        if not (is_applicable(name, scenario) and runs_batched(name, solver, scenario)):
            continue
        ctrl = make_controller(name, scenario, solver=solver)
        rollout_batch(scenario, x0s[:2], ctrl)  # compile
        result = rollout_batch(scenario, x0s, ctrl)
        out[name] = float(result["n_steps"].sum() / result["wall_time_s"])
    return out


def free_states(scenario, count: int, seed: int = 1) -> list[np.ndarray]:
    """``count`` states uniform over the field's box, outside every obstacle (the double
    integrator's with velocities uniform in [-1, 1])."""
    rng = np.random.default_rng(seed)
    n_x = scenario.system.n_x
    planes = rng.uniform(-1.0, 11.0, size=(count * 4, 2))
    speeds = rng.uniform(-1.0, 1.0, size=(count * 4, n_x - 2))
    states = np.hstack([planes, speeds])
    return [x for x in states if all(ob.c(x) > 0.01 for ob in scenario.obstacles)][:count]


def _study_controllers(scenario) -> dict:
    out = {}
    for name in CONTROLLERS:
        if is_applicable(name, scenario):
            controller = make_controller(
                name, scenario, solver=default_solver(name, True, scenario)
            )
            controller.reset(scenario)
            out[name] = controller
    return out


def like_with_like(scenario, count: int = 200, inner: int = 20, compiled_inner: int = 200):
    """{controller: {way: median seconds}} over ``count`` free states of ``scenario``, the
    ways of :data:`WAYS` (a way a controller does not have is absent). ``control()`` calls
    are 10 s apart, so a sampled controller (MPC-CBF) solves at each."""
    controllers = _study_controllers(scenario)
    laws = {name: c.compiled_law() for name, c in controllers.items()}
    samples = {name: {way: [] for way in WAYS} for name in controllers}
    clock = 0.0
    for x in free_states(scenario, count):
        for name, controller in controllers.items():
            if laws[name] is not None:
                step, args = laws[name]
                u = np.empty(scenario.system.n_u)
                _steps(step, x, args, u, 2)
                start = time.perf_counter_ns()
                _steps(step, x, args, u, compiled_inner)
                elapsed = (time.perf_counter_ns() - start) * 1e-9 / compiled_inner
                samples[name]["compiled step"].append(elapsed)
            bare = _bare_solve(controller, x)
            if bare is not None:
                bare(2)
                start = time.perf_counter_ns()
                bare(compiled_inner)
                elapsed = (time.perf_counter_ns() - start) * 1e-9 / compiled_inner
                samples[name]["bare solve"].append(elapsed)
            clock += 10.0
            controller.control(clock, x)
            start = time.perf_counter_ns()
            for _ in range(inner):
                clock += 10.0
                controller.control(clock, x)
            samples[name]["control()"].append((time.perf_counter_ns() - start) * 1e-9 / inner)
    return {
        name: {way: float(np.median(v)) for way, v in ways.items() if v}
        for name, ways in samples.items()
    }


def sphere_scene(n: int, k: int, spheres=None):
    """The n-D single integrator to the target (6, ..., 6) among the first k of ``spheres``
    (default: 20 seeded spheres of radius 0.3, sensing 0.6, centres in [1, 5]^n)."""
    from cdfbench.model.obstacles import Sphere
    from cdfbench.model.scenario import Scenario
    from cdfbench.model.systems import SingleIntegrator

    if spheres is None:
        rng = np.random.default_rng(n)
        spheres = [Sphere(rng.uniform(1.0, 5.0, n), 0.3, 0.6) for _ in range(max(COUNTS))]
    return Scenario(name=f"spheres_{n}d_{k}", system=SingleIntegrator(n), target=np.full(n, 6.0),
                    initial_states=(np.zeros(n),), obstacles=spheres[:k])  # fmt: skip


def step_by_size(dims=DIMS, counts=COUNTS, samples: int = 100, repeat: int = 50) -> dict:
    """{(controller, n, K): (median seconds, whether through ``control()``)} of the compiled
    step on the n-D single integrator among K spheres, for every controller that applies
    there; one without a compiled law there (MPC-CBF; CLF-CBF-QP beyond 2 inputs, through a
    qpsolvers backend) is timed through ``control()``, 10 s apart so that MPC-CBF solves at
    each call. The same states for every K (nested obstacle sets), the controllers taking
    turns."""
    out = {}
    for n in dims:
        rng = np.random.default_rng(n)
        first = sphere_scene(n, max(counts))
        spheres = list(first.obstacles)
        states = [x for x in rng.uniform(0, 6, size=(samples * 3, n))
                  if all(ob.c(x) > 0.01 for ob in spheres)][:samples]  # fmt: skip
        for k in counts:
            scenario = sphere_scene(n, k, spheres)
            laws, calls = {}, {}
            for name, controller in _study_controllers(scenario).items():
                found = controller.compiled_law()
                if found is not None:
                    laws[name] = (*found, np.empty(n))
                else:
                    calls[name] = controller
            times = {name: [] for name in [*laws, *calls]}
            clock = 0.0
            for x in states:
                for name, (step, args, u) in laws.items():
                    _steps(step, x, args, u, 2)
                    start = time.perf_counter_ns()
                    _steps(step, x, args, u, repeat)
                    times[name].append((time.perf_counter_ns() - start) * 1e-9 / repeat)
                for name, controller in calls.items():
                    clock += 10.0
                    controller.control(clock, x)
                    start = time.perf_counter_ns()
                    for _ in range(5):
                        clock += 10.0
                        controller.control(clock, x)
                    times[name].append((time.perf_counter_ns() - start) * 1e-9 / 5)
            for name, values in times.items():
                out[(name, n, k)] = (float(np.median(values)), name in calls)
    return out


def batched_by_system(systems=BATCHED_SYSTEMS, size: int = 1000) -> dict:
    """{(controller, system): batched controller steps per second} on random field 0."""
    return {(name, system): rate for system in systems
            for name, rate in batched_rates(size, system).items()}  # fmt: skip


def like_with_like_lines(system: str = "single_integrator") -> list[str]:
    scenario = _random_field(system)
    table = like_with_like(scenario)
    lines = [
        f"Every controller on random field 0, {system}, like with like (median us over 200 "
        "free states; per state each controller: its compiled step 200 times in a compiled "
        "loop, its QP solver alone on the same rows, control() from Python 20 times, 10 s "
        "apart; the controllers taking turns):",
        f"  {'controller':<22}" + "".join(f"{way:>16}" for way in WAYS) + "   control() / step",
    ]
    order = sorted(table, key=lambda name: table[name]["control()"])
    for name in order:
        row = table[name]
        cells = "".join(f"{row[way] * 1e6:16.2f}" if way in row else f"{'-':>16}" for way in WAYS)
        ratio = row["control()"] / row["compiled step"] if "compiled step" in row else np.nan
        lines.append(f"  {name:<22}{cells}   {ratio:8.1f}")
    lines.append(
        "  (-: none. MPC-CBF's compiled solve and its QP alone are timed at its rollouts' "
        "solves in its own section above; a closed form solves no QP; on the car the planar "
        "laws' compiled steps are the batched loop's, inside its heading law, and the native "
        "CBF-QP's step carries its speed: both are timed from Python only.)"
    )
    return lines


def size_lines() -> list[str]:
    table = step_by_size()
    names = list(dict.fromkeys(name for name, _, _ in table))
    lines = [
        "Per-step cost [us] of every controller, n-D single integrator among K spheres "
        "(median over 100 states, the controllers taking turns): the compiled step, or, "
        "marked *, control() from Python where there is none (MPC-CBF, whose step carries "
        "its plan, solving at each call; CLF-CBF-QP beyond 2 inputs, through its qpsolvers "
        "backend):",
        "  controller              n" + "".join(f"{f'K = {k}':>10}" for k in COUNTS),
    ]
    for name in names:
        for n in DIMS:
            if (name, n, COUNTS[0]) in table:
                cells = "".join(f"{table[(name, n, k)][0] * 1e6:10.2f}" for k in COUNTS)
                mark = " *" if table[(name, n, COUNTS[0])][1] else ""
                lines.append(f"  {name:<22}{n:>3}{cells}{mark}")
    return lines


def batched_lines() -> list[str]:
    import os

    rates = batched_by_system()
    names = list(dict.fromkeys(name for name, _ in rates))
    systems = list(dict.fromkeys(system for _, system in rates))
    lines = [
        "Batched rollouts: controller steps per second, the same 1,000 starts (at rest) on "
        f"random field 0 for every controller of each system ({os.cpu_count()} cores):",
        f"  {'controller':<22}" + "".join(f"{system:>20}" for system in systems),
    ]
    for name in names:
        cells = "".join(
            f"{rates[(name, s)]:20,.0f}" if (name, s) in rates else f"{'-':>20}" for s in systems
        )
        lines.append(f"  {name:<22}{cells}")
    slowest = min(rates.values())
    lines.append(f"  slowest: {slowest:,.0f} steps / s")
    return lines
