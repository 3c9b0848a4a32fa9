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


def _warm_batched_loop(laws=None) -> None:
    """One batched rollout of each built-in law (numba compiles a loop per law: decision
    P12), each into numba's cache under its lock; the car-native CBF-QP on the car.
    ``laws``: those of :data:`BATCHED_LAWS` named (default: all)."""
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


def start_warming(*, batched_loop: bool = False, laws=None):
    """Start the warmer (a spawned daemon process) and return it; None if it cannot start.
    ``batched_loop``: warm the batched loops instead (the test suite's first tests run none,
    so their compile overlaps them; a batched test then waits on its law's compile lock of
    :func:`cdfbench.sim.batch._first_compile` and loads it), ``laws`` of them (default all)."""
    target, args = (_warm_batched_loop, (laws,)) if batched_loop else (_warm, ())
    try:
        process = multiprocessing.get_context("spawn").Process(target=target, args=args,
                                                               daemon=True)  # fmt: skip
        process.start()
    except OSError:
        return None
    return process


__all__ = ["start_warming"]
