"""The Scenario: a system, a target, obstacles, initial states and the simulation settings."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from cdfbench.exceptions import ScenarioError
from cdfbench.model.moving import Moving, at_time
from cdfbench.model.obstacles import Obstacle
from cdfbench.model.perturbation import NOMINAL, Perturbation
from cdfbench.model.systems import ControlAffineSystem

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@+-]{0,99}")  # a scenario's name: files are named by it
# horizon / dt beyond this is refused: a one-at-a-time run keeps every step, about 570 bytes
# each (measured, the nominal's 3e5-step run), so a run stays near 1 GB (decision H21)
MAX_STEPS = 2_000_000
# a moving obstacle's sinusoid turns at most this much phase in a step: its centre is then
# within a (0.1)^2 / 8 = 0.13% of its amplitude of the straight line the collision test uses
MAX_PHASE_PER_STEP = 0.1


@dataclass(frozen=True, eq=False)
class Scenario:
    """One navigation problem.

    Attributes:
        name: identifier used in results.
        system: the simulated system.
        target: the goal in the goal coordinates ``system.goal_dims`` (the plane for the car).
        initial_states: full states of ``system``.
        obstacles: act on ``system`` states (the plane coordinates for the car).
        dt: control and integration step, seconds.
        horizon: simulated time limit, seconds.
        goal_tolerance: distance to the target (goal coordinates) that counts as reached.
        u_min, u_max: box bounds of the controllers' input, in the design model's input
            (for the car, the planar velocity that the heading law maps to (v, omega)).
        integrator: "euler" (the paper's scheme: control held over the step) or "rk4".
        controllers: per-controller parameter overrides, ``{name: {param: value}}``.
        heading: parameters of the car's heading law (k, omega_max, v_max).
        stall_speed: speed (goal coordinates, units/s) below which the state counts as
            stopped.
        stall_time: seconds stopped away from the goal after which the run ends "stalled".
        body_radius: radius of the robot's body (0: a point, the paper's model). Collisions
            and clearance use the body; controllers avoid the obstacles grown by it
            (:attr:`grown_obstacles`). Only for systems whose goal coordinates are
            positions (not the Duffing oscillator's phase plane).
        handover_radius: within this distance of the target every controller applies the
            LQR u = u_eq - K (x - x_T) (the paper's eta-ball); 0 disables the hand-over.
        perturbation: measurement noise, disturbance, model error, control period and
            delay (:class:`~cdfbench.model.perturbation.Perturbation`; default none).
    """

    name: str
    system: ControlAffineSystem
    target: np.ndarray
    initial_states: tuple[np.ndarray, ...]
    obstacles: tuple[Obstacle, ...] = ()
    dt: float = 0.01
    horizon: float = 50.0
    goal_tolerance: float = 0.05
    u_min: np.ndarray | float = -2.0
    u_max: np.ndarray | float = 2.0
    integrator: str = "euler"
    controllers: Mapping[str, Mapping] = field(default_factory=dict)
    heading: Mapping = field(default_factory=dict)
    stall_speed: float = 1e-3
    stall_time: float = 2.0
    body_radius: float = 0.0
    handover_radius: float = 0.05
    perturbation: Perturbation = NOMINAL

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "target", np.asarray(self.target, dtype=float).reshape(-1))
        set_(self, "obstacles", tuple(self.obstacles))
        states = tuple(np.asarray(x0, dtype=float).reshape(-1) for x0 in self.initial_states)
        set_(self, "initial_states", states)
        n_u = self.design_system.n_u
        set_(self, "u_min", np.broadcast_to(np.asarray(self.u_min, float), (n_u,)).copy())
        set_(self, "u_max", np.broadcast_to(np.asarray(self.u_max, float), (n_u,)).copy())
        self.validate()

    @property
    def design_system(self) -> ControlAffineSystem:
        """The model controllers are designed on: the plane for the car, else the system."""
        return self.system.planar_model or self.system

    def design(self) -> Scenario:
        """The scenario a single-integrator controller sees for a car or a bicycle (itself
        otherwise)."""
        if self.system.planar_model is None:
            return self
        plane = self.perturbation  # per-component scales: the plane's components
        plane = dataclasses.replace(plane, **{key: getattr(plane, key)[:2] for key in
                                              ("noise_scale", "disturbance_scale")})  # fmt: skip
        return dataclasses.replace(
            self,
            system=self.system.planar_model,
            initial_states=tuple(x0[:2] for x0 in self.initial_states),
            perturbation=plane,
        )

    def spec(self) -> dict:
        """Everything that defines the scenario, in scenario-file form (JSON-able)."""
        return {
            "name": self.name,
            "system": self.system.spec(),
            "target": self.target.tolist(),
            "initial_states": [x0.tolist() for x0 in self.initial_states],
            "obstacles": [ob.spec() for ob in self.obstacles],
            "dt": self.dt,
            "horizon": self.horizon,
            "goal_tolerance": self.goal_tolerance,
            "u_min": self.u_min.tolist(),
            "u_max": self.u_max.tolist(),
            "integrator": self.integrator,
            "controllers": {k: dict(v) for k, v in self.controllers.items()},
            "heading": dict(self.heading),
            "stall_speed": self.stall_speed,
            "stall_time": self.stall_time,
            "body_radius": self.body_radius,
            "handover_radius": self.handover_radius,
        } | self.perturbation.spec()  # nothing for a nominal run: its fingerprint is kept

    def fingerprint(self) -> str:
        """A short hash of :meth:`spec`: a changed scenario never matches an old result."""
        text = json.dumps(self.spec(), sort_keys=True, default=repr)
        return hashlib.sha1(text.encode()).hexdigest()[:12]

    @property
    def control_step(self) -> float:
        """Seconds between control updates: ``dt`` unless a control period is set."""
        return self.dt * self.perturbation.period_steps(self.dt)

    def as_modelled(self) -> Scenario:
        """The scenario the controllers are designed on: the system with the model error
        of :attr:`perturbation` (the damping; the input gain acts in the plant only)."""
        scale = self.perturbation.damping
        if scale == 1.0:
            return self
        system = type(self.system)(damping=self.system.damping * scale)
        return dataclasses.replace(self, system=system)

    @property
    def moving(self) -> bool:
        """Whether an obstacle moves (:class:`~cdfbench.model.moving.Moving`)."""
        return any(isinstance(ob, Moving) for ob in self.obstacles)

    # on a snapshot (``at``): each obstacle's velocity there, (n_obstacles, n_x); None
    # on a scenario as written (a plain class attribute, not a field)
    obstacle_velocities = None

    def at(self, t: float) -> Scenario:
        """The scenario with every obstacle where it is at ``t``, static: what a controller
        that knows no motion is given at each step (the "frozen" reading). The snapshot
        also carries :attr:`obstacle_velocities` at ``t``, which a controller with the time
        term reads (decision H23). Not checked again: an obstacle may cover a start by then."""
        return self.snapshot([at_time(ob, t) for ob in self.obstacles], self.velocities_at(t))

    def snapshot(self, obstacles, velocities) -> Scenario:
        """This scenario with ``obstacles`` (its own, moved) moving at ``velocities``
        (n_obstacles, n_x), not checked again: what a controller follows at one step
        (:meth:`at`, the multi-agent swap)."""
        found = copy.copy(self)
        object.__setattr__(found, "obstacles", tuple(obstacles))
        object.__setattr__(found, "obstacle_velocities", np.asarray(velocities, dtype=float))
        return found

    def velocities_at(self, t: float) -> np.ndarray:
        """(n_obstacles, n_x): each obstacle's velocity at ``t`` in the state's coordinates
        (its own coordinates; zero elsewhere, and for a static obstacle)."""
        found = np.zeros((len(self.obstacles), self.system.n_x))
        for k, ob in enumerate(self.obstacles):
            if isinstance(ob, Moving):
                found[k, list(ob.dims)] = ob.motion.velocity(t)
        return found

    def _check_motion(self, where: str) -> None:
        """What the moving obstacles support so far (decision H22): the snapshots a car's
        heading law or a model error designs on would be checked again, and a snapshot's
        obstacle may cover a start by then; and a sinusoid slow enough over one step that
        the centre's linear interpolation, on which the collision test is exact, holds."""
        if self.system.planar_model is not None or self.perturbation.damping != 1.0:
            raise ScenarioError(
                f"{where}: moving obstacles run on systems without a heading law and without "
                "a model error (damping) so far"
            )
        for k, ob in enumerate(self.obstacles):
            omega = getattr(ob.motion, "omega", 0.0) if isinstance(ob, Moving) else 0.0
            if omega * self.dt > MAX_PHASE_PER_STEP:
                raise ScenarioError(
                    f"{where}: obstacles[{k}] turns {omega * self.dt:.3g} rad of its sinusoid "
                    f"in a step (at most {MAX_PHASE_PER_STEP}: a smaller dt or omega)"
                )

    @property
    def grown_obstacles(self) -> tuple[Obstacle, ...]:
        """The obstacles grown by the body radius: what a point controller must avoid so
        that the body does (the obstacles themselves when the body is a point)."""
        if self.body_radius == 0.0:
            return self.obstacles
        return tuple(ob.grown(self.body_radius) for ob in self.obstacles)

    @property
    def n_steps(self) -> int:
        return int(round(self.horizon / self.dt))

    @property
    def target_position(self) -> np.ndarray:
        """The target's position coordinates (``system.position_dims``): the target itself
        unless it also fixes a velocity (the double integrator's rest)."""
        goal = list(self.system.goal_dims)
        return self.target[[goal.index(d) for d in self.system.position_dims]]

    def distance_to_goal(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return np.linalg.norm(x[..., list(self.system.goal_dims)] - self.target, axis=-1)

    def validate(self) -> None:
        """Check dimensions, finiteness and that no start or target is inside an obstacle."""
        sys_ = self.system
        if not (isinstance(self.name, str) and NAME.fullmatch(self.name)) or ".." in self.name:
            raise ScenarioError(
                f"a scenario's name must be 1-100 letters, digits and _ . @ + -, starting with a "
                f"letter or digit, with no '..' (results, paths and figures are named by it), "
                f"got {str(self.name)[:60]!r}{'...' if len(str(self.name)) > 60 else ''}"
            )
        where = f"scenario '{self.name}'"
        if self.target.size != len(sys_.goal_dims):
            raise ScenarioError(
                f"{where}: target has {self.target.size} entries, {sys_.name} goals have "
                f"{len(sys_.goal_dims)}"
            )
        if not np.all(np.isfinite(self.target)):
            raise ScenarioError(f"{where}: target must be finite, got {self.target.tolist()}")
        if not self.initial_states:
            raise ScenarioError(f"{where}: initial_states is empty")
        for i, x0 in enumerate(self.initial_states):
            if x0.size != sys_.n_x:
                raise ScenarioError(
                    f"{where}: initial_states[{i}] has {x0.size} entries, {sys_.name} has "
                    f"{sys_.n_x}"
                )
            if not np.all(np.isfinite(x0)):
                raise ScenarioError(f"{where}: initial_states[{i}] is not finite")
            if problem := sys_.state_problem(x0):
                raise ScenarioError(f"{where}: initial_states[{i}]: {problem}")
        for name in ("dt", "horizon", "goal_tolerance", "stall_speed", "stall_time"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ScenarioError(f"{where}: {name} must be a finite number > 0, got {value}")
        for name in ("body_radius", "handover_radius"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ScenarioError(f"{where}: {name} must be a finite number >= 0, got {value}")
        if self.body_radius > 0 and not sys_.goal_is_position:
            raise ScenarioError(
                f"{where}: body_radius applies to robots in the plane or space; the goal "
                f"coordinates of {sys_.name} are not positions"
            )
        if self.horizon / self.dt > MAX_STEPS:
            raise ScenarioError(
                f"{where}: horizon / dt = {self.horizon / self.dt:.3g} steps is over the "
                f"per-run limit of {MAX_STEPS:.0e} (a larger dt or a shorter horizon)"
            )
        if np.any(np.isnan(self.u_min)) or np.any(np.isnan(self.u_max)):
            raise ScenarioError(f"{where}: u_min and u_max must be numbers, got NaN")
        if np.any(self.u_min >= self.u_max):
            raise ScenarioError(f"{where}: u_min must be < u_max")
        if self.integrator not in ("euler", "rk4"):
            raise ScenarioError(f"{where}: integrator must be 'euler' or 'rk4'")
        if not isinstance(self.perturbation, Perturbation):
            raise ScenarioError(f"{where}: perturbation must be a Perturbation")
        try:
            self.perturbation.check(
                sys_.n_x, self.dt, sys_.name, hasattr(sys_, "damping"), self.horizon
            )
        except ScenarioError as exc:
            raise ScenarioError(f"{where}: {exc}") from None
        if self.moving:
            self._check_motion(where)
        goal_state = np.zeros(sys_.n_x)
        goal_state[list(sys_.goal_dims)] = self.target
        for k, ob in enumerate(self.obstacles):
            if max(ob.dims) >= sys_.n_x:
                raise ScenarioError(f"{where}: obstacles[{k}] acts on {ob.dims}, beyond the state")
            if ob.contains(goal_state):
                raise ScenarioError(f"{where}: the target is inside obstacles[{k}]")
            if self.body_radius > 0 and ob.grown(self.body_radius).contains(goal_state):
                raise ScenarioError(
                    f"{where}: the target is inside obstacles[{k}] grown by the body radius "
                    f"{self.body_radius} (what the controllers avoid)"
                )
            for i, x0 in enumerate(self.initial_states):
                if ob.contains(x0):
                    raise ScenarioError(f"{where}: initial_states[{i}] is inside obstacles[{k}]")
                if self.body_radius > 0 and ob.grown(self.body_radius).contains(x0):
                    raise ScenarioError(
                        f"{where}: initial_states[{i}] is inside obstacles[{k}] grown by the "
                        f"body radius {self.body_radius} (what the controllers avoid)"
                    )
