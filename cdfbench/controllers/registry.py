"""Controllers by name: the built-ins, the baselines, and any a user registers."""

from __future__ import annotations

from cdfbench.controllers.base import Controller
from cdfbench.controllers.heading import HeadingLaw
from cdfbench.controllers.qp_cdf import QPCDF
from cdfbench.exceptions import (
    CdfbenchError,
    NotApplicable,
    ParameterError,
    UnknownName,
    did_you_mean,
)
from cdfbench.model.systems import DubinsCar, KinematicBicycle

CONTROLLERS: dict[str, type[Controller]] = {"qp_cdf": QPCDF}


def _register_baselines() -> None:
    from baselines.cbf_qp_native import CBFQPNative
    from baselines.clf_cbf_qp import CLFCBFQP
    from baselines.density_gradient import DensityGradient
    from baselines.hocbf import HOCBF
    from baselines.mpc_cbf import MPCCBF
    from baselines.navigation_function import NavigationFunction
    from baselines.nominal import Nominal
    from baselines.potential_field import PotentialField
    from baselines.rotated_clf_cbf_qp import RotatedCLFCBFQP

    baselines = (CLFCBFQP, RotatedCLFCBFQP, HOCBF, MPCCBF, CBFQPNative, DensityGradient,
                 PotentialField, NavigationFunction, Nominal)  # fmt: skip
    for cls in baselines:
        CONTROLLERS[cls.name] = cls


_register_baselines()

ENTRY_POINT_GROUP = "cdfbench.controllers"  # a package ships controllers: name = "module:Class"


def load_entry_points() -> list[str]:
    """Register the controllers installed packages declare in the ``cdfbench.controllers``
    entry-point group; returns their names. A broken entry point raises a CdfbenchError
    naming it (never skipped silently)."""
    from importlib.metadata import entry_points

    names = []
    for point in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = point.load()
            register_controller(point.name, cls)
        except Exception as exc:  # the plugin's own error, whatever it is
            raise CdfbenchError(
                f"entry point '{point.name} = {point.value}' ({ENTRY_POINT_GROUP}) cannot be "
                f"loaded: {type(exc).__name__}: {exc}"
            ) from None
        names.append(point.name)
    return names


def load_plugin(module: str) -> None:
    """Import ``module`` (its ``register_controller`` calls register its controllers)."""
    import importlib

    try:
        importlib.import_module(module)
    except Exception as exc:
        raise CdfbenchError(
            f"cannot import plugin '{module}': {type(exc).__name__}: {exc}"
        ) from None


class Derived(str):
    """A default that is computed (from the scenario or other parameters), not a value."""


# what a parameter left at None becomes (a controller's docstring says the same)
DERIVED_DEFAULTS = {
    "eta": "the scenario's handover_radius",
    "goal_radius": "the scenario's handover_radius",
    "u_min": "the scenario's u_min",
    "u_max": "the scenario's u_max",
    "u_bound": "the scenario's u_max",
    "P": "the CARE solution at the target",
    "Q": "the identity",
    "R": "the identity",
    "weight_a": "1 / a_max^2",
    "weight_omega": "1 / omega_max^2",
    "solver_settings": "the solver's own",
    "k": "the scenario's heading k",
    "omega_max": "the scenario's heading omega_max",
    "v_max": "the scenario's heading v_max",
    "influence": "each obstacle's sensing-ring width",
    "conic_radius": "none (quadratic everywhere)",
}


def controller_defaults(cls: type) -> dict[str, object]:
    """Every keyword parameter of ``cls`` (a controller or the heading law) and its default,
    the QP base's included; a None default is replaced by what it becomes
    (:data:`DERIVED_DEFAULTS`). The same defaults hold for suites and scenario files."""
    import inspect

    # the class and every base that adds keywords (a variant passes its own on: **options)
    classes = [k for k in cls.__mro__ if "__init__" in vars(k) and k not in (Controller, object)]
    dropped = getattr(cls, "dropped_parameters", ())  # a base's keyword the variant refuses
    found: dict[str, object] = {}
    for klass in classes:
        for name, p in inspect.signature(klass.__init__).parameters.items():
            if p.kind is not p.KEYWORD_ONLY and not (klass is HeadingLaw and name != "inner"):
                continue
            if p.default is p.empty or name in found or name in dropped:
                continue
            derived = Derived(DERIVED_DEFAULTS.get(name, "None"))
            found[name] = derived if p.default is None else p.default
    return found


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


def planar_law(system) -> type[HeadingLaw] | None:
    """The law that drives ``system`` from a controller of its planar model (the car's
    heading law, the bicycle's law), or None when controllers act on it directly."""
    from cdfbench.controllers.bicycle import BicycleLaw

    if isinstance(system, KinematicBicycle):
        return BicycleLaw
    return HeadingLaw if isinstance(system, DubinsCar) else None


def controlled_system(name: str, scenario):
    """The system controller ``name`` computes its control for: the car's planar model when
    the heading law drives the car for it, else the scenario's system."""
    cls = controller_class(name)
    if planar_law(scenario.system) and not cls.drives_car_directly:
        return scenario.design_system
    return scenario.system


def is_applicable(name: str, scenario) -> bool:
    cls, system = controller_class(name), controlled_system(name, scenario)
    return cls.applies_to(system) and cls.applies_to_obstacles(scenario.grown_obstacles, system)


def solver_applies(name: str, solver: str, scenario) -> bool:
    """Whether ``solver`` can solve controller ``name``'s QP on ``scenario``."""
    return controller_class(name).solver_applies(solver, controlled_system(name, scenario))


def why_not_applicable(name: str, scenario, solver: str | None = None) -> str:
    """Why controller ``name`` (with ``solver``) cannot run on ``scenario``; "" if it can."""
    system = controlled_system(name, scenario)
    if not controller_class(name).applies_to(system):
        return f"controller '{name}' does not apply to {scenario.system.name}"
    if not is_applicable(name, scenario):
        return f"controller '{name}' does not apply among these obstacles (circles/spheres only)"
    if solver not in (None, "none") and not solver_applies(name, solver, scenario):
        return (
            f"solver '{solver}' does not solve {name}'s QP on {system.name} ({system.n_u} inputs)"
        )
    return ""


def make_controller(name: str, scenario, solver: str | None = None, **params) -> Controller:
    """Build controller ``name`` for ``scenario``, with the scenario's overrides applied.

    Args:
        name: a key of :data:`CONTROLLERS`.
        scenario: the scenario; its ``controllers[name]`` table overrides defaults, and
            ``params`` override both.
        solver: QP solver name, required by QP controllers, ignored by the others.

    Raises:
        UnknownName: ``name`` is not registered.
        NotApplicable: the controller, or ``solver`` for it, is not defined for the
            scenario's system.
    """
    cls = controller_class(name)
    reason = why_not_applicable(name, scenario, solver)
    if reason:
        raise NotApplicable(reason)
    merged = {**dict(scenario.controllers.get(name, {})), **params}
    if cls.uses_qp:
        if solver is None:
            raise CdfbenchError(f"controller '{name}' solves a QP: give a solver")
        merged["solver"] = solver
    known = controller_defaults(cls)
    unknown = sorted(set(merged) - set(known) - {"solver"})
    if unknown:
        raise ParameterError(
            f"{name}: unknown parameter '{unknown[0]}'{did_you_mean(unknown[0], known)}; its "
            f"parameters: {', '.join(known) or 'none'}"
        )
    controller = cls(**merged)
    law = planar_law(scenario.system)
    if law and not cls.drives_car_directly:
        controller = law(controller, **dict(scenario.heading))
    return controller
