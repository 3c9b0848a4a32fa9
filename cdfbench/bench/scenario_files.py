"""Scenario files (TOML, read with the standard library's tomllib), checked once at load.

Every problem in a file is collected and reported together, each naming the file, the key
and the reason; see docs/scenarios.md for the format.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from cdfbench.exceptions import CdfbenchError, ScenarioError, did_you_mean
from cdfbench.model.obstacles import Ellipse, Sphere
from cdfbench.model.perturbation import DISTURBANCE_KINDS, NOISE_KINDS, SCALE_KEY, Perturbation
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SYSTEMS

SCHEMA_VERSION = 1
TOP_KEYS = {
    "schema_version": True,
    "name": True,
    "system": True,
    "target": True,
    "initial_states": True,
    "dt": False,
    "horizon": False,
    "goal_tolerance": False,
    "u_min": False,
    "u_max": False,
    "integrator": False,
    "obstacles": False,
    "controllers": False,
    "heading": False,
    "stall_speed": False,
    "stall_time": False,
    "body_radius": False,
    "handover_radius": False,
    "measurement_noise": False,
    "disturbance": False,
    "model_error": False,
    "control_period": False,
    "control_delay": False,
    "perturbation_seed": False,
    "generator": False,
}
GENERATED = ("target", "initial_states", "obstacles")  # what a [generator] table sets


def constructor_keys(cls, *skip: str) -> set[str]:
    """The keyword parameters of ``cls``'s constructor, read from its signature, with those
    of the parent it passes ``**kwargs`` on to: the file's keys are the model's own, so a
    parameter added to a class needs no edit here (issue 27 item 7)."""
    import inspect

    taken = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    keys: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        parameters = inspect.signature(klass.__init__).parameters.values()
        keys |= {p.name for p in parameters if p.kind in taken and p.name not in ("self", *skip)}
        if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
            break
    return keys


def system_keys(name: str) -> set[str]:
    """The keys of a ``[system]`` table: "name" and the system class's constructor
    parameters (a system added to ``SYSTEMS`` needs no edit here)."""
    return {"name"} | constructor_keys(SYSTEMS[name])


SHAPES = {"circle": Sphere, "ellipse": Ellipse}  # an [[obstacles]] table's shape: its class


def obstacle_keys(shape: str) -> set[str]:
    """The keys of an ``[[obstacles]]`` table of ``shape``: its class's constructor
    parameters but the coordinates it acts on (the position's, set by the system)."""
    return {"shape"} | constructor_keys(SHAPES[shape], "dims")


def heading_keys(system=None) -> set[str]:
    """The keys of a ``[heading]`` table: the parameters of the law that drives ``system``
    (its class's ``drive_law``: the car's heading law, the bicycle's adds its steering's;
    the car's for a system without one), but the planar controller it wraps."""
    from cdfbench.controllers.heading import HeadingLaw
    from cdfbench.controllers.registry import planar_law

    law = planar_law(system) if system is not None else None
    return constructor_keys(law or HeadingLaw, "inner")


GENERATOR_KEYS = {"suite", "seed", "field", "starts"}  # and the suite's own options
MODEL_ERROR_KEYS = {"damping", "input_gain"}


class _Problems:
    """Collects messages; raises them all at once."""

    def __init__(self, source: str):
        self.source, self.messages = source, []

    def add(self, key: str, reason: str) -> None:
        self.messages.append(f"{self.source}: {key} {reason}")

    def unknown(self, where: str, keys, allowed) -> None:
        for key in sorted(set(keys) - set(allowed)):
            self.add(f"{where}{key}", f"is not a known key{did_you_mean(key, allowed)}")

    def raise_if_any(self) -> None:
        if self.messages:
            raise ScenarioError("\n".join(self.messages))


def _number(problems, key, value, *, positive=False):
    if isinstance(value, bool) or not isinstance(value, int | float):
        problems.add(key, f"must be a number, got {value!r}")
        return None
    if not math.isfinite(value):
        problems.add(key, f"must be finite, got {value!r}")
        return None
    if positive and value <= 0:
        problems.add(key, f"must be > 0, got {value!r}")
        return None
    return float(value)


def _vector(problems, key, value, size=None):
    if not isinstance(value, list) or not value:
        problems.add(key, f"must be a non-empty list of numbers, got {value!r}")
        return None
    out = [_number(problems, f"{key}[{i}]", v) for i, v in enumerate(value)]
    if any(v is None for v in out):
        return None
    if size is not None and len(out) != size:
        problems.add(key, f"must have {size} entries, got {len(out)}")
        return None
    return out


def _random_table(problems, data, table: str, kinds) -> tuple[str, list | None]:
    """(kind, scale) of a [measurement_noise] or [disturbance] table ("none", None if
    absent): ``kind`` and the one scale key that kind takes (sigma, bound or bias)."""
    spec = data.get(table)
    if spec is None:
        return "none", None
    if not isinstance(spec, dict):
        problems.add(table, "must be a table")
        return "none", None
    kind = spec.get("kind")
    if kind not in kinds[1:]:
        problems.add(f"{table}.kind", f"must be one of {list(kinds[1:])}, got {kind!r}")
        return "none", None
    key = SCALE_KEY[kind]
    problems.unknown(f"{table}.", spec, {"kind", key})
    if key not in spec:
        problems.add(f"{table}.{key}", f"is missing (a number, or one per state, for {kind!r})")
        return "none", None
    value = spec[key]
    scale = (
        _vector(problems, f"{table}.{key}", value)
        if isinstance(value, list)
        else _number(problems, f"{table}.{key}", value)
    )
    if scale is None:
        return "none", None
    scale = scale if isinstance(scale, list) else [scale]
    if kind != "bias" and any(v < 0 for v in scale):
        problems.add(f"{table}.{key}", f"must be >= 0, got {value!r}")
        return "none", None
    return kind, scale


def _perturbation(problems, data) -> Perturbation | None:
    """The run's perturbation from the scenario's keys (None: a problem was recorded)."""
    before = len(problems.messages)
    noise, noise_scale = _random_table(problems, data, "measurement_noise", NOISE_KINDS)
    kind, scale = _random_table(problems, data, "disturbance", DISTURBANCE_KINDS)
    kwargs: dict = {"noise": noise, "noise_scale": noise_scale or (),
                    "disturbance": kind, "disturbance_scale": scale or ()}  # fmt: skip
    error = data.get("model_error", {})
    if not isinstance(error, dict):
        problems.add("model_error", "must be a table")
        error = {}
    problems.unknown("model_error.", error, MODEL_ERROR_KEYS)
    for key in sorted(MODEL_ERROR_KEYS & set(error)):
        kwargs[key] = _number(problems, f"model_error.{key}", error[key], positive=True)
    for key in ("control_period", "control_delay"):
        if key in data:
            kwargs[key] = _number(problems, key, data[key])
            if kwargs[key] is not None and kwargs[key] < 0:
                problems.add(key, f"must be >= 0, got {data[key]!r}")
    if "perturbation_seed" in data:
        seed = data["perturbation_seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            problems.add("perturbation_seed", f"must be an integer >= 0, got {seed!r}")
        kwargs["seed"] = seed
    if len(problems.messages) > before:
        return None
    return Perturbation(**kwargs)


def _whole(problems, key, value, least: int) -> int | None:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        problems.add(key, f"must be an integer >= {least}, got {value!r}")
        return None
    return value


def _generated(problems, data: dict) -> dict:
    """``data`` with the target, starts and obstacles of the scene its [generator] table
    names (a seeded suite's field ``field``), and that scene's settings wherever the file
    gives none; the file's [system] picks the system of a planar suite."""
    import inspect

    from cdfbench.bench.suites import SEEDED, SUITES, suite_scenarios

    spec = data["generator"]
    before = len(problems.messages)
    if not isinstance(spec, dict):
        problems.add("generator", "must be a table")
        return data
    for key in GENERATED:
        if key in data:
            problems.add(key, "is set by [generator]: give one or the other")
    suites = sorted(SEEDED)
    suite = spec.get("suite")
    if suite not in SEEDED:
        hint = did_you_mean(suite, suites) if isinstance(suite, str) else ""
        problems.add("generator.suite", f"must be one of {suites}, got {suite!r}{hint}")
        return data
    seed = _whole(problems, "generator.seed", spec.get("seed", 0), 0)
    field = _whole(problems, "generator.field", spec.get("field", 0), 0)
    options = {k: v for k, v in spec.items() if k not in GENERATOR_KEYS}
    fixed = ("n_fields", "n_starts", "systems")  # set by the keys above
    parameters = inspect.signature(SUITES[suite]).parameters
    known = {name: p.default for name, p in parameters.items()
             if p.kind is p.KEYWORD_ONLY and name not in fixed}  # fmt: skip
    problems.unknown("generator.", options, known)
    if set(options) - set(known):
        return data
    for key, value in options.items():  # the type of the suite's default
        default = known[key]
        if isinstance(default, bool) and not isinstance(value, bool):
            problems.add(f"generator.{key}", f"must be true or false, got {value!r}")
        elif isinstance(default, int | float) and not isinstance(default, bool):
            _number(problems, f"generator.{key}", value)
        elif isinstance(default, str) and not isinstance(value, str):
            problems.add(f"generator.{key}", f"must be a string, got {value!r}")
    if "starts" in spec:
        options["n_starts"] = _whole(problems, "generator.starts", spec["starts"], 1)
    system = data.get("system", {})
    system = system if isinstance(system, dict) else {}  # not a table: reported below
    name = system.get("name")
    if suite == "random_spheres":  # the n-D single integrator; its n from either table
        if name not in (None, "single_integrator"):
            problems.add(
                "system.name", f"must be 'single_integrator' for random_spheres, got {name!r}"
            )
        if "n" in system and "n" in options and system["n"] != options["n"]:
            problems.add("generator.n", f"differs from system.n ({system['n']!r})")
        elif "n" in system:
            options["n"] = system["n"]
    elif "systems" in parameters:  # one scene per field: the file's system, else the plane's
        options["systems"] = (name or "single_integrator",)
    if len(problems.messages) > before:
        return data
    try:
        scene = suite_scenarios(suite, seed, n_fields=field + 1, **options)[field]
    except (ScenarioError, TypeError, ValueError) as exc:
        problems.add("generator", f"cannot build {suite!r} field {field}: {exc}")
        return data
    made = {
        "system": scene.system.spec(),
        "target": scene.target.tolist(),
        "initial_states": [x0.tolist() for x0 in scene.initial_states],
        "obstacles": [
            {k: v for k, v in ob.spec().items() if k != "dims"} for ob in scene.obstacles
        ],
        "heading": dict(scene.heading),
        "u_min": scene.u_min.tolist(),
        "u_max": scene.u_max.tolist(),
    }
    made |= {k: getattr(scene, k) for k in ("dt", "horizon", "goal_tolerance", "handover_radius")}
    given = {k: v for k, v in data.items() if k != "generator"}
    own = {"name", "n"} if suite == "random_spheres" else {"name"}
    if isinstance(given.get("system"), dict) and set(system) <= own:
        given.pop("system", None)  # the suite's system of that name, with its parameters
    if isinstance(given.get("heading"), dict):  # the file's keys over the suite's
        given["heading"] = made["heading"] | given["heading"]
    return made | given


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    """Build a Scenario from the parsed TOML table, or raise one ScenarioError listing all
    problems."""
    problems = _Problems(source)
    generated = "generator" in data
    if generated:
        data = _generated(problems, data)
    problems.unknown("", data, TOP_KEYS)
    for key, required in TOP_KEYS.items():
        if required and key not in data and not (generated and key in (*GENERATED, "system")):
            problems.add(key, "is missing")
    if "schema_version" in data and data["schema_version"] != SCHEMA_VERSION:
        problems.add("schema_version", f"must be {SCHEMA_VERSION}, got {data['schema_version']!r}")
    name = data.get("name", "")
    if "name" in data and (not isinstance(name, str) or not name):
        problems.add("name", f"must be a non-empty string, got {name!r}")
    spec = data.get("system")
    system = _system(problems, spec)
    n_x = system.n_x if system else None
    target = (_vector(problems, "target", data["target"], len(system.goal_dims) if system
                      else None) if "target" in data else None)  # fmt: skip
    states = _states(problems, data, n_x)
    kwargs = _settings(problems, data)
    # obstacles act on the position: the car's plane, the double integrator's p
    dims = len(system.position_dims) if system is not None else n_x
    obstacles = _obstacles(problems, data.get("obstacles", []), dims)
    controllers = _controllers(problems, data.get("controllers", {}))
    heading = data.get("heading", {})
    if not isinstance(heading, dict):
        problems.add("heading", "must be a table")
        heading = {}
    problems.unknown("heading.", heading, heading_keys(system))
    perturbation = _perturbation(problems, data)
    problems.raise_if_any()
    try:
        return Scenario(
            name=name,
            system=system,
            target=target,
            initial_states=states,
            obstacles=obstacles,
            controllers=controllers,
            heading=heading,
            perturbation=perturbation,
            **kwargs,
        )
    except ScenarioError as exc:  # cross-field checks: a start inside an obstacle, ...
        raise ScenarioError(f"{source}: {str(exc).removeprefix(f'scenario {name!r}: ')}") from None
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{source}: {exc}") from None


def _system(problems: _Problems, spec):
    """The [system] table's system, or None (its problems noted)."""
    if spec is None:
        return None
    if not isinstance(spec, dict) or "name" not in spec:
        problems.add("system", "must be a table with a 'name'")
        return None
    if spec["name"] not in SYSTEMS:
        hint = did_you_mean(spec["name"], SYSTEMS)
        problems.add("system.name", f"must be one of {sorted(SYSTEMS)}, got {spec['name']!r}{hint}")
        return None
    keys = system_keys(spec["name"])
    problems.unknown("system.", spec, keys)
    params = {k: v for k, v in spec.items() if k in keys - {"name"}}
    if "n" in params and (not isinstance(params["n"], int) or params["n"] < 1):
        problems.add("system.n", f"must be an integer >= 1, got {params['n']!r}")
        return None
    if "damping" in params and _number(problems, "system.damping", params["damping"]) is None:
        return None
    try:
        return SYSTEMS[spec["name"]](**params)
    except (TypeError, ValueError) as exc:
        problems.add("system", f"cannot be built: {exc}")
        return None


def _states(problems: _Problems, data: dict, n_x) -> list:
    """The initial states, each of n_x numbers."""
    if "initial_states" not in data:
        return []
    raw = data["initial_states"]
    if not isinstance(raw, list) or not raw or not all(isinstance(s, list) for s in raw):
        problems.add("initial_states", "must be a non-empty list of states (lists of numbers)")
        return []
    return [_vector(problems, f"initial_states[{i}]", s, n_x) for i, s in enumerate(raw)]


def _settings(problems: _Problems, data: dict) -> dict:
    """The simulation settings given (steps, tolerances, radii, the input box, the
    integrator) as Scenario keywords."""
    scalars = {}
    for key in ("dt", "horizon", "goal_tolerance", "stall_speed", "stall_time"):
        if key in data:
            scalars[key] = _number(problems, key, data[key], positive=True)
    for key in ("body_radius", "handover_radius"):
        if key in data:
            value = _number(problems, key, data[key])
            if value is not None and value < 0:
                problems.add(key, f"must be >= 0, got {data[key]!r}")
            scalars[key] = value if value is not None and value >= 0 else None
    if scalars.get("dt") and scalars.get("horizon") and scalars["dt"] > scalars["horizon"]:
        problems.add("dt", f"must not exceed horizon ({scalars['horizon']})")
    bounds = {}
    for key in ("u_min", "u_max"):
        if key in data:
            value = data[key]
            bounds[key] = (
                _vector(problems, key, value)
                if isinstance(value, list)
                else _number(problems, key, value)
            )
    if "integrator" in data and data["integrator"] not in ("euler", "rk4"):
        problems.add("integrator", f"must be 'euler' or 'rk4', got {data['integrator']!r}")
    kwargs = {k: v for k, v in scalars.items() if v is not None}
    kwargs.update({k: v for k, v in bounds.items() if v is not None})
    if "integrator" in data:
        kwargs["integrator"] = data["integrator"]
    return kwargs


def _obstacles(problems: _Problems, raw_obstacles, dims) -> list:
    """The [[obstacles]] tables' circles and ellipses on ``dims`` position coordinates."""
    obstacles = []
    if not isinstance(raw_obstacles, list):
        problems.add("obstacles", "must be an array of tables ([[obstacles]])")
        return obstacles
    for k, ob in enumerate(raw_obstacles):
        where = f"obstacles[{k}]"
        if not isinstance(ob, dict):
            problems.add(where, "must be a table")
            continue
        shape = ob.get("shape")
        if shape not in SHAPES:
            problems.add(f"{where}.shape", f"must be one of {sorted(SHAPES)}, got {shape!r}")
            continue
        problems.unknown(f"{where}.", ob, obstacle_keys(shape) | {"motion"})
        made = _shape(problems, where, ob, dims)
        if made is not None and "motion" in ob:
            made = _moving(problems, f"{where}.motion", made, ob["motion"])
        if made is not None:
            obstacles.append(made)
    return obstacles


def _moving(problems: _Problems, where: str, shape, motion):
    """``shape`` moving by a ``motion = {kind = ..., ...}`` table, or None (its problem
    noted): :func:`cdfbench.model.motion.motion_from_spec` checks every value."""
    from cdfbench.model.moving import Moving

    try:
        return Moving(shape, motion)
    except ScenarioError as exc:
        problems.add(where, str(exc).removeprefix("motion "))
        return None


def _shape(problems: _Problems, where: str, ob: dict, dims):
    """An obstacle table's obstacle, or None (its problems noted): each constructor
    parameter of its shape's class read as given (a list, or a parameter annotated as a
    sequence: a vector on the position's ``dims``; else a number), every number checked
    finite under its key (a NaN angle had hidden the ellipse), the ranges by the class."""
    import inspect

    cls = SHAPES[ob["shape"]]
    before, values = len(problems.messages), {}
    for p in list(inspect.signature(cls.__init__).parameters.values())[1:]:
        key = f"{where}.{p.name}"
        if p.name == "dims" or p.kind is inspect.Parameter.VAR_KEYWORD:
            continue
        if p.name not in ob:
            if p.default is inspect.Parameter.empty:
                problems.add(key, "is missing")
            continue
        if isinstance(ob[p.name], list) or "Sequence" in str(p.annotation):
            values[p.name] = _vector(problems, key, ob[p.name], dims)
        else:
            values[p.name] = _number(problems, key, ob[p.name])
    if len(problems.messages) > before:
        return None
    try:
        return cls(**values)
    except ScenarioError as exc:  # a range the class checks: named by its key
        first, _, rest = str(exc).partition(" ")
        if first in values:
            problems.add(f"{where}.{first}", rest)
        else:
            problems.add(where, str(exc))
        return None


def _controllers(problems: _Problems, controllers) -> dict:
    """The [controllers.<name>] tables, each of a known controller."""
    if not isinstance(controllers, dict) or not all(
        isinstance(v, dict) for v in controllers.values()
    ):
        problems.add("controllers", "must be tables [controllers.<name>]")
        return {}
    from cdfbench.controllers import CONTROLLERS

    for cname in controllers:
        if cname not in CONTROLLERS:
            hint = did_you_mean(cname, CONTROLLERS)
            problems.add(f"controllers.{cname}", f"is not a known controller{hint}")
    return controllers


def load_scenario(path) -> Scenario:
    """Read and check a scenario file; every problem is in the one ScenarioError raised."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, not a scenario file")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{path}: is not UTF-8 text (byte {exc.start}); TOML is UTF-8"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: is not valid TOML ({exc})") from None
    return parse_scenario(data, str(path))


def check_controllers(scenario, source: str) -> None:
    """Build and reset every controller that applies to the scenario (with its [controllers]
    table) and the car's or the bicycle's heading law, so that an unknown or out-of-range
    parameter, or a scenario value a controller refuses (a hand-over radius below QP-CDF's
    eps), is found before any run (ScenarioError naming the file and the table)."""
    from cdfbench.controllers import (
        CONTROLLERS,
        is_applicable,
        make_controller,
        planar_law,
        solver_applies,
    )

    law_class = planar_law(scenario.system)
    if law_class is not None:  # the [heading] table, as every planar controller's
        try:
            law = law_class(CONTROLLERS["grad_rho"](), **dict(scenario.heading))
            law.reset(scenario)
        except (CdfbenchError, TypeError) as exc:
            raise ScenarioError(f"{source}: {exc}") from None  # "heading: ..." already
    for name in list(CONTROLLERS):
        cls = CONTROLLERS[name]
        if not is_applicable(name, scenario):
            continue
        solver = None
        if cls.uses_qp:  # its own solver if it applies here, else piqp (a dependency)
            own = [s for s in cls.extra_solvers if solver_applies(name, s, scenario)]
            solver = (own or ["piqp"])[0]
        try:
            controller = make_controller(name, scenario, solver=solver)
            controller.reset(scenario)
        except CdfbenchError as exc:
            raise ScenarioError(f"{source}: controllers.{name}: {exc}") from None
        except (TypeError, ValueError) as exc:  # a value of the wrong kind or shape (a P of
            # 1 x 2, solver_settings = "x", u_max = "big"): a traceback before
            raise ScenarioError(
                f"{source}: controllers.{name}: a parameter is malformed: {exc}"
            ) from None


def check_files(paths) -> list[tuple[str, str | None]]:
    """(path, None) for a good file, (path, message) for a bad one; every file is checked,
    its controllers built."""
    out = []
    for path in paths:
        try:
            check_controllers(load_scenario(path), str(path))
            out.append((str(path), None))
        except CdfbenchError as exc:
            out.append((str(path), str(exc)))
    return out
