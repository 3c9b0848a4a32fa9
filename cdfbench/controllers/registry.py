"""Controllers by name: the built-ins, the baselines, and any a user registers."""

from __future__ import annotations

import importlib
from collections.abc import Iterator, MutableMapping

from cdfbench.controllers.base import Controller
from cdfbench.controllers.heading import HeadingLaw
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import (
    CdfbenchError,
    NotApplicable,
    ParameterError,
    UnknownName,
    did_you_mean,
)

# the built-ins as "module:Class", imported on first use: the registry imports no baseline
# (the one import that went up a layer), and this order is the grid's and the study's
BUILTINS = {
    "qp_cdf": "cdfbench.controllers.qp_cdf:QPCDF",
    "qp_cdf_position": "cdfbench.controllers.qp_cdf:QPCDFPosition",
    "clf_cbf_qp": "baselines.clf_cbf_qp:CLFCBFQP",
    "clf_cbf_qp_rotated": "baselines.rotated_clf_cbf_qp:RotatedCLFCBFQP",
    "hocbf": "baselines.hocbf:HOCBF",
    "mpc_cbf": "baselines.mpc_cbf:MPCCBF",
    "cbf_qp_native": "baselines.cbf_qp_native:CBFQPNative",
    "grad_rho": "baselines.density_gradient:DensityGradient",
    "apf": "baselines.potential_field:PotentialField",
    "nav_fn": "baselines.navigation_function:NavigationFunction",
    "nominal": "baselines.nominal:Nominal",
    "planner": "baselines.visibility_planner:VisibilityPlanner",
    # with the time term of moving obstacles (issue 33)
    "qp_cdf_tv": "cdfbench.controllers.qp_cdf:QPCDFTimeTerm",
    "clf_cbf_qp_tv": "baselines.clf_cbf_qp:CLFCBFQPTimeTerm",
    "hocbf_tv": "baselines.hocbf:HOCBFTimeTerm",
    "mpc_cbf_tv": "baselines.mpc_cbf:MPCCBFTimeTerm",
    "grad_rho_tv": "baselines.density_gradient:DensityGradientTimeTerm",
    "social_force": "baselines.social_force:SocialForce",  # reads the motion by its own law
}


def load_class(target: str) -> type:
    """The class a ``"module:Class"`` string names."""
    module, _, attribute = target.partition(":")
    return getattr(importlib.import_module(module), attribute)


class ControllerRegistry(MutableMapping):
    """name -> controller class; an entry given as ``"module:Class"`` is imported when it is
    first read, so listing names imports nothing."""

    def __init__(self, entries: dict[str, type | str]):
        self._entries = dict(entries)

    def __getitem__(self, name: str) -> type[Controller]:
        entry = self._entries[name]
        if isinstance(entry, str):
            entry = self._entries[name] = load_class(entry)
        return entry

    def __setitem__(self, name: str, cls) -> None:
        self._entries[name] = cls

    def __delitem__(self, name: str) -> None:
        del self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"ControllerRegistry({sorted(self._entries)})"


CONTROLLERS = ControllerRegistry(BUILTINS)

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
        except (Exception, SystemExit) as exc:  # the plugin's own error, even sys.exit
            raise CdfbenchError(
                f"entry point '{point.name} = {point.value}' ({ENTRY_POINT_GROUP}) cannot be "
                f"loaded: {type(exc).__name__}: {exc}"
            ) from None
        names.append(point.name)
    return names


def load_plugin(module: str) -> None:
    """Import ``module`` (its ``register_controller`` calls register its controllers). A
    plugin that calls ``sys.exit`` is an error: exit 0 would claim a run that never ran."""
    try:
        importlib.import_module(module)
    except (Exception, SystemExit) as exc:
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
    "obstacle_function": "velocity_aware on the double integrator among circles, else position",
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


def spec_of(name: str) -> ControllerSpec:
    """The spec controller ``name`` declares; the default (no tuning, no style, in no
    study) for one that declares none, or a name no longer registered (old results)."""
    cls = CONTROLLERS.get(name)
    return vars(cls).get("spec", ControllerSpec()) if cls is not None else ControllerSpec()


def names_where(**wanted) -> list[str]:
    """The registered names, in registry order, whose spec has every ``field=value``."""
    return [n for n in CONTROLLERS if all(getattr(spec_of(n), k) == v for k, v in wanted.items())]


def definition_problems(cls) -> list[str]:
    """What keeps ``cls`` from being a controller the harness can run, found without running
    it (see :func:`check_controller`)."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        return [f"{cls!r} is not a subclass of cdfbench.Controller"]
    found = [
        f"{cls.__name__} does not override {method}()"
        for method in ("reset", "control")
        if getattr(cls, method) is getattr(Controller, method)
    ]
    spec = vars(cls).get("spec", ControllerSpec())
    if not isinstance(spec, ControllerSpec):
        return [*found, f"{cls.__name__}.spec must be a ControllerSpec, got {type(spec).__name__}"]
    if cls.speed_regime not in ("nominal", "saturated", "unstated"):
        found.append(
            f"{cls.__name__}.speed_regime must be 'nominal', 'saturated' or 'unstated', "
            f"got {cls.speed_regime!r}"
        )
    if spec.batched is not None and not _has_a_batched_law(cls):
        found.append(
            f"{cls.__name__}.spec.batched is {spec.batched!r}, but {cls.__name__} has no "
            "batched_law() of its own beside its control(): give it one "
            "(docs/extending.md) or leave spec.batched None"
        )
    try:
        parameters = controller_defaults(cls)
    except (TypeError, ValueError) as exc:
        return [*found, f"{cls.__name__}'s signature cannot be read: {exc}"]
    return found + spec.problems(parameters)


def _has_a_batched_law(cls) -> bool:
    """Whether the class that gives ``cls`` its batched_law() also gives it its control()
    or comes after it (a subclass that replaces control() under its parent's batched law
    would be batched as its parent, silently wrong)."""
    mro = cls.__mro__

    def owner(method):
        return next(k for k in mro if method in vars(k))

    law_owner, control_owner = owner("batched_law"), owner("control")
    return law_owner is not Controller and mro.index(law_owner) <= mro.index(control_owner)


def check_controller(cls, scenario=None) -> None:
    """Tell a controller's author what is wrong with it, all at once (as Gymnasium's
    ``check_env`` does): its definition (see :func:`definition_problems`), then one
    ``reset`` and ``control`` on ``scenario`` (default: a single integrator beside one
    circle), whose control must be finite, of the system's input size, with a StepInfo.

    Raises:
        CdfbenchError: listing every problem found.
    """
    import numpy as np

    from cdfbench.controllers.base import StepInfo

    problems = definition_problems(cls)
    scenario = scenario or _check_scene()
    if not problems and not cls.applies_to(scenario.system):
        problems.append(f"it does not apply to {scenario.system.name}: give a scenario it does")
    if not problems:
        try:
            controller = cls(solver="piqp") if cls.uses_qp else cls()
            controller.reset(scenario)
            u, info = controller.control(0.0, np.asarray(scenario.initial_states[0], float))
        except Exception as exc:  # the author's own error, whatever it is
            problems.append(f"building and running it failed: {type(exc).__name__}: {exc}")
        else:
            n_u = scenario.system.n_u
            if np.shape(u) != (n_u,) or not np.all(np.isfinite(u)):
                problems.append(f"control() must return {n_u} finite numbers, got {u!r}")
            if not isinstance(info, StepInfo):
                problems.append(f"control() must return (u, StepInfo), got {type(info).__name__}")
    if problems:
        name = getattr(cls, "__name__", repr(cls))
        raise CdfbenchError(f"controller {name}: " + "; ".join(problems))


def _check_scene():
    from cdfbench.model.obstacles import Circle
    from cdfbench.model.scenario import Scenario
    from cdfbench.model.systems import SingleIntegrator

    circle = Circle([0.0, 0.0], 1.0, 1.5)
    return Scenario(name="check", system=SingleIntegrator(2), target=[4.0, 0.0],
                    initial_states=[[-4.0, 0.5]], obstacles=[circle])  # fmt: skip


def register_controller(name: str, cls: type[Controller]) -> type[Controller]:
    """Make ``cls`` available by ``name`` to :func:`make_controller` and the harness.

    Raises:
        TypeError: ``cls`` is not a Controller subclass.
        CdfbenchError: ``name`` is taken by another class (results would carry a built-in's
            name for another method), or ``cls`` is malformed (:func:`definition_problems`).
    """
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise TypeError(f"{cls!r} is not a cdfbench Controller subclass")
    if not (isinstance(name, str) and name.isidentifier()):
        raise CdfbenchError(f"a controller's name must be an identifier, got {name!r}")
    if name in CONTROLLERS and CONTROLLERS[name] is not cls:
        raise CdfbenchError(
            f"controller '{name}' is already registered ({CONTROLLERS[name].__module__}."
            f"{CONTROLLERS[name].__name__}); register {cls.__name__} under another name"
        )
    problems = definition_problems(cls)
    if problems:
        raise CdfbenchError(f"controller '{name}' ({cls.__name__}): " + "; ".join(problems))
    CONTROLLERS[name] = cls
    return cls


def registered_plugins() -> dict[str, type[Controller]]:
    """The controllers registered beyond the built-ins (plugins, entry points, the API), to
    register again in a worker process."""
    return {name: CONTROLLERS[name] for name in CONTROLLERS if name not in BUILTINS}


def qp_controller_names() -> list[str]:
    """Names of the registered controllers that solve a QP (and so take a solver)."""
    return sorted(name for name, cls in CONTROLLERS.items() if cls.uses_qp)


def controller_class(name: str) -> type[Controller]:
    if name not in CONTROLLERS:
        raise UnknownName("controller", name, CONTROLLERS)
    return CONTROLLERS[name]


def planar_law(system) -> type[HeadingLaw] | None:
    """The law that drives ``system`` from a controller of its planar model (the car's
    heading law, the bicycle's law: its class's ``drive_law``), or None when controllers
    act on it directly."""
    where = getattr(system, "drive_law", None)
    if where is None or getattr(system, "planar_model", None) is None:
        return None
    module, _, name = where.partition(":")
    return getattr(importlib.import_module(module), name)


def controlled_system(name: str, scenario):
    """The system controller ``name`` computes its control for: the car's planar model when
    the heading law drives the car for it, else the scenario's system."""
    cls = controller_class(name)
    if planar_law(scenario.system) and not cls.drives_car_directly:
        return scenario.design_system
    return scenario.system


def is_applicable(name: str, scenario) -> bool:
    """Whether controller ``name`` runs on ``scenario``: its system, and its obstacles as
    the controller is given them (moving ones where they are at each step, H22)."""
    cls, system = controller_class(name), controlled_system(name, scenario)
    seen = scenario.at(0.0) if scenario.moving else scenario
    return cls.applies_to(system) and cls.applies_to_obstacles(seen.grown_obstacles, system)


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
    # a controller with the time term takes its frozen parent's overrides, then its own
    inherited = dict(scenario.controllers.get(cls.spec.time_term_of or name, {}))
    merged = {**inherited, **dict(scenario.controllers.get(name, {})), **params}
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
