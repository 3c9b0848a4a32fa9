"""Compile, in a second process, the kernels the default run needs besides the batched loop,
while the first process compiles that loop: on a fresh clone numba compiles everything once
(about 100 s for the batched loop alone on the 2-core machine, during which one core is
idle), and the compiled code is cached on disk for every later process.

The warmer only fills numba's cache: it writes nothing else, and whatever it does not get to
is compiled where it is first needed, as without it (decision P6).
"""

from __future__ import annotations

import multiprocessing


def _warm() -> None:
    """One short run of each compiled one-at-a-time law and the failure-cause search."""
    try:
        import numpy as np

        from cdfbench.bench.suites.random_obstacles import random_scenarios
        from cdfbench.controllers import is_applicable, make_controller
        from cdfbench.model.critical_points import ascent_ends, traps
        from cdfbench.sim.rollout import rollout
        from cdfbench.studies.defaults import default_solver
        from cdfbench.studies.study import default_controllers

        for system in ("single_integrator", "double_integrator", "dubins"):
            scene = random_scenarios(0, n_fields=1, n_starts=1, systems=(system,))[0]
            for name in default_controllers():
                if is_applicable(name, scene):
                    solver = default_solver(name, True, scene)
                    controller = make_controller(name, scene, solver=solver)
                    rollout(scene, controller, scene.initial_states[0], max_wall_time=5.0)
            if system == "single_integrator":
                qp = make_controller("qp_cdf", scene, solver="cdf_exact")
                qp.reset(scene)
                ascent_ends(qp.density, np.array([[0.0, 0.0], [10.0, 0.0]]))
                traps(qp.density)
    except Exception:  # a warmer that fails costs only the time it saves
        return


def _warm_batched_loop(laws=None, analysis: bool = False) -> None:
    """One batched rollout of each built-in law (numba compiles a loop per law: decision
    P12), each into numba's cache under its lock; the car-native CBF-QP on the car.
    ``laws``: those of :data:`BATCHED_LAWS` named (default: all); ``analysis``: first the
    study's compiled statistics and path lengths (meanwhile the grid compiles and caches
    the one-at-a-time parts the loop shares with it, which the loop then loads)."""
    if analysis:
        _warm_analysis()
    _warm_loops(laws)


def _warm_analysis() -> None:
    """The compiled parts of the study's analysis: the clustered Hodges-Lehmann interval,
    the visibility graph's path lengths and the trap search (about 10 s cold)."""
    try:
        import numpy as np

        from cdfbench.bench.suites.random_obstacles import random_scenarios
        from cdfbench.controllers import make_controller
        from cdfbench.model.critical_points import ascent_ends, traps
        from cdfbench.model.shortest_paths import shortest_path_lengths
        from cdfbench.report.paired import cluster_bootstrap, hodges_lehmann

        values = np.linspace(-1.0, 1.0, 12)
        cluster_bootstrap(np.repeat(np.arange(4), 3), values, hodges_lehmann, n_resamples=20)
        centres, radii = np.array([[2.0, 0.5]]), np.array([0.5])
        shortest_path_lengths(np.zeros((1, 2)), centres, radii, np.array([4.0, 0.0]))
        scene = random_scenarios(0, n_fields=1, n_starts=1)[0]
        qp = make_controller("qp_cdf", scene, solver="cdf_exact")
        qp.reset(scene)
        ascent_ends(qp.density, np.array([[0.0, 0.0], [10.0, 0.0]]))
        traps(qp.density)
    except Exception:  # as the other warmers: a failure costs only the time it saves
        return


def _warm_loops(laws) -> None:
    try:
        import numpy as np

        from cdfbench.bench.suites.random_obstacles import random_scenarios
        from cdfbench.controllers import make_controller
        from cdfbench.sim.batch import rollout_batch
        from cdfbench.studies.defaults import default_solver

        for system, name in [(s, n) for s, n in BATCHED_LAWS if laws is None or n in laws]:
            scene = random_scenarios(0, n_fields=1, n_starts=1, systems=(system,))[0]
            solver = default_solver(name, True, scene)
            controller = make_controller(name, scene, solver=solver)
            rollout_batch(scene, np.asarray(scene.initial_states[:1], dtype=float), controller)
    except Exception:  # a warmer that fails costs only the time it saves
        return


# one controller of each built-in law record, the most used first
BATCHED_LAWS = (
    ("single_integrator", "qp_cdf"),
    ("single_integrator", "clf_cbf_qp"),
    ("single_integrator", "nominal"),  # the closed-form laws' record: apf's too
    ("single_integrator", "grad_rho"),
    ("single_integrator", "mpc_cbf"),
    ("dubins", "cbf_qp_native"),
)


def _spawn(target, args):
    """``target(*args)`` in a spawned daemon process; None if it cannot start."""
    try:
        process = multiprocessing.get_context("spawn").Process(target=target, args=args,
                                                               daemon=True)  # fmt: skip
        process.start()
    except OSError:
        return None
    return process


def start_warming(*, batched_loop: bool = False, laws=None):
    """Start the warmer (a spawned daemon process) and return it; None if it cannot start.
    ``batched_loop``: warm the batched loops instead (the test suite's first tests run none,
    so their compile overlaps them; a batched test then waits on its law's compile lock of
    :func:`cdfbench.sim.batch._first_compile` and loads it), ``laws`` of them (default all)."""
    return _spawn(*((_warm_batched_loop, (laws,)) if batched_loop else (_warm, ())))


def start_quick_warmers(laws) -> list:
    """``run --quick``'s warmers: a process per batched law (the longest compile is one
    law's loop, about 35 s cold for CLF-CBF-QP's), the first law's then warming the
    analysis first, so both cores compile while the grid runs in the command's process."""
    started = [_spawn(_warm_batched_loop, ((law,), i == 0)) for i, law in enumerate(laws)]
    return [process for process in started if process is not None]


__all__ = ["start_quick_warmers", "start_warming"]
