"""Controllers by name: the built-ins, the baselines, and any a user registers."""

from __future__ import annotations

from cdfbench.controllers.base import Controller
from cdfbench.controllers.heading import HeadingLaw
from cdfbench.controllers.qp_cdf import QPCDF
from cdfbench.exceptions import CdfbenchError, UnknownName
from cdfbench.model.systems import DubinsCar

CONTROLLERS: dict[str, type[Controller]] = {"qp_cdf": QPCDF}


def _register_baselines() -> None:
    from baselines.cbf_qp_native import CBFQPNative
    from baselines.clf_cbf_qp import CLFCBFQP
    from baselines.density_gradient import DensityGradient

    for cls in (CLFCBFQP, CBFQPNative, DensityGradient):
        CONTROLLERS[cls.name] = cls


class NotApplicable(CdfbenchError):
    """The controller is not defined for the scenario's system (recorded, not failed)."""


_register_baselines()


def register_controller(name: str, cls: type[Controller]) -> type[Controller]:
    """Make ``cls`` available by ``name`` to :func:`make_controller` and the harness."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise TypeError(f"{cls!r} is not a cdfbench Controller subclass")
    CONTROLLERS[name] = cls
    return cls


def qp_controller_names() -> list[str]:
    """Names of the registered controllers that solve a QP (and so take a solver)."""
    return sorted(name for name, cls in CONTROLLERS.items() if cls.uses_qp)


def controller_class(name: str) -> type[Controller]:
    if name not in CONTROLLERS:
        raise UnknownName("controller", name, CONTROLLERS)
    return CONTROLLERS[name]


def controlled_system(name: str, scenario):
    """The system controller ``name`` computes its control for: the car's planar model when
    the heading law drives the car for it, else the scenario's system."""
    cls = controller_class(name)
    if isinstance(scenario.system, DubinsCar) and not cls.drives_car_directly:
        return scenario.design_system
    return scenario.system


def is_applicable(name: str, scenario) -> bool:
    return controller_class(name).applies_to(controlled_system(name, scenario))


def solver_applies(name: str, solver: str, scenario) -> bool:
    """Whether the grid offers ``solver`` to controller ``name`` on ``scenario``."""
    return controller_class(name).solver_applies(solver, controlled_system(name, scenario))


def make_controller(name: str, scenario, solver: str | None = None, **params) -> Controller:
    """Build controller ``name`` for ``scenario``, with the scenario's overrides applied.

    Args:
        name: a key of :data:`CONTROLLERS`.
        scenario: the scenario; its ``controllers[name]`` table overrides defaults, and
            ``params`` override both.
        solver: QP solver name, required by QP controllers, ignored by the others.

    Raises:
        UnknownName: ``name`` is not registered.
        NotApplicable: the controller is not defined for the scenario's system.
    """
    cls = controller_class(name)
    if not is_applicable(name, scenario):
        raise NotApplicable(f"controller '{name}' does not apply to {scenario.system.name}")
    merged = {**dict(scenario.controllers.get(name, {})), **params}
    if cls.uses_qp:
        if solver is None:
            raise CdfbenchError(f"controller '{name}' solves a QP: give a solver")
        merged["solver"] = solver
    controller = cls(**merged)
    if isinstance(scenario.system, DubinsCar) and not cls.drives_car_directly:
        controller = HeadingLaw(controller, **dict(scenario.heading))
    return controller
