"""What the studies run by default: the region around a scene, each controller's main
solver, and whether a controller and solver have the batched compiled path."""

from __future__ import annotations

import numpy as np


def default_region(scenario, margin: float = 1.0):
    """A box around the obstacles, the target and the scenario's starts (plane coordinates)."""
    dims = list(scenario.system.position_dims)[:2]
    points = [scenario.target[:2]] + [x0[dims] for x0 in scenario.initial_states]
    for ob in scenario.at(0.0).obstacles:  # moving ones where they start
        c = ob.center[:2]
        r = getattr(ob, "sensing_radius", None) or float(np.max(ob.sensing_axes))
        points += [c - r, c + r]
    points = np.array(points)
    return (
        (float(points[:, 0].min() - margin), float(points[:, 0].max() + margin)),
        (float(points[:, 1].min() - margin), float(points[:, 1].max() + margin)),
    )


def default_solver(controller: str, fast: bool = True, scenario=None) -> str | None:
    """The controller's own exact solver if ``fast`` (QP-CDF's cdf_exact, CLF-CBF-QP's
    cbf_exact) and it applies to ``scenario``, else the controller's ``preferred_solver``
    if installed (MPC-CBF: piqp, as its issue asks), else the fastest installed backend."""
    import qpsolvers

    from cdfbench.controllers import CONTROLLERS, solver_applies

    cls = CONTROLLERS[controller]
    if not cls.uses_qp:
        return None
    own = cls.extra_solvers[0] if cls.extra_solvers else None
    if fast and own and (scenario is None or solver_applies(controller, own, scenario)):
        return own
    preferred = getattr(cls, "preferred_solver", None)
    if preferred in qpsolvers.available_solvers:
        return preferred
    return next(
        s
        for s in ("daqp", "piqp", "quadprog", "clarabel", "osqp")
        if s in qpsolvers.available_solvers
    )


def runs_batched(controller: str, solver: str | None, scenario) -> bool:
    """Whether :func:`basin_map` runs this controller and solver in the batched path (its
    ``spec.batched``: with any solver, or only with its own exact one)."""
    from cdfbench.controllers.registry import controller_class, spec_of
    from cdfbench.sim.batch import supports

    spec = spec_of(controller)
    own = getattr(controller_class(controller), "extra_solvers", ())
    batchable = spec.batched == "any solver" or (spec.batched == "own solver" and solver in own)
    widest = spec.batched_max_inputs
    if widest is not None and scenario.design_system.n_u > widest:
        return False  # e.g. the compiled small-QP solve takes at most 2 inputs
    return batchable and supports(scenario)


def applicable_planar(controllers, probe, what: str, log) -> list[str]:
    """The ``controllers`` defined on ``probe`` (a planar single-integrator scene of the
    study ``what``); the others are named in the log, and none at all is an error."""
    from cdfbench.controllers import is_applicable

    skipped = [c for c in controllers if not is_applicable(c, probe)]
    kept = [c for c in controllers if c not in skipped]
    if not kept:
        from cdfbench.exceptions import CdfbenchError

        raise CdfbenchError(f"none of {', '.join(skipped)} applies to the {what} "
                            "(single-integrator scenes)")  # fmt: skip
    if skipped:
        log(f"{what}: {', '.join(skipped)} not applicable to single-integrator scenes")
    return kept
