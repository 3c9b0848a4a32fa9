"""The one controller interface every method implements, and its typed step record."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import ClassVar

import numpy as np

from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import ParameterError


class QPStatus(StrEnum):
    """What happened to the QP of one control step."""

    OPTIMAL = "optimal"  # the QP was solved as posed
    INFEASIBLE = "infeasible"  # the QP had no solution; the fallback ran
    SOLVER_ERROR = "solver_error"  # the solver failed on a QP that has a solution
    NO_QP = "no_qp"  # no QP this step (closed-form controller, local LQR region)


@dataclass(slots=True)
class StepInfo:
    """The record of one ``control()`` call. (Not frozen: a frozen dataclass takes 2 us to
    build, as long as the compiled QP-CDF step itself.)

    Attributes:
        qp_status: see :class:`QPStatus`.
        solver: QP solver name, or None.
        build_time: seconds spent evaluating the density and building the QP.
        solve_time: seconds inside the solver (all solves of the step, fallback included).
        relaxation: largest slack the fallback needed on a constraint row (0 when the
            QP was solved as posed), in the units of the rho-normalised row.
        fallback_used: the returned control is not the solution of the QP as posed.
        mode: "qp", "local" (linear controller near the target) or "closed_form".
        violation: largest violation of the constraints the returned solution was
            solved under (solver accuracy), NaN if no QP was solved.
        message: why a fallback ran, or the solver's error.
        design_u: for a heading-law car, the planar control before the mapping.
        uncontrolled_rows: constraint rows the input cannot act on this step (a CBF row
            with L_g h = 0): the row holds or fails whatever the control.
        barrier_min: smallest barrier value h_k(x) (CBF controllers), NaN otherwise.
    """

    qp_status: QPStatus
    solver: str | None = None
    build_time: float = 0.0
    solve_time: float = 0.0
    relaxation: float = 0.0
    fallback_used: bool = False
    mode: str = "qp"
    violation: float = math.nan
    message: str = ""
    design_u: tuple[float, ...] | None = None
    uncontrolled_rows: int = 0
    barrier_min: float = math.nan


def check_number(owner: str, name: str, value, *, low: float = 0.0, strict: bool = True):
    """``value`` as a float, finite and above ``low`` (``strict``: >, else >=).

    Raises:
        ParameterError: naming ``owner`` and the parameter, e.g.
            "qp_cdf: beta must be > 0, got -1.0".
    """
    sign = ">" if strict else ">="
    try:
        number = math.nan if isinstance(value, bool) else float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and (number > low if strict else number >= low)):
        raise ParameterError(f"{owner}: {name} must be a number {sign} {low:g}, got {value!r}")
    return number


def handover_radius(override: float | None, scenario) -> float:
    """The radius of the LQR hand-over: the scenario's (one policy for every controller)
    unless a controller's parameter overrides it."""
    return float(scenario.handover_radius if override is None else override)


class Controller:
    """Base class: ``reset`` once per run, then one ``control`` call per step.

    Subclasses set ``name`` and override :meth:`applies_to` when they only make sense on
    some systems; the harness asks before running and records "not applicable". For the
    Dubins car, :meth:`applies_to` is asked about the planar model the heading law drives,
    unless ``drives_car_directly``.
    """

    name: ClassVar[str] = "controller"
    uses_qp: ClassVar[bool] = False  # True: takes a required ``solver`` argument
    drives_car_directly: ClassVar[bool] = False  # False: a car gets it through the heading law
    # how fast it moves, which says whose times to goal compare (the report's regimes):
    # "nominal" tracks the LQR nominal, "saturated" a tuned gain at the input bound
    speed_regime: ClassVar[str] = "unstated"
    # its place in the studies and figures; a subclass declares its own (one it inherits is
    # not read: a variant is not its parent's line in a figure nor a study member)
    spec: ClassVar[ControllerSpec] = ControllerSpec()
    # True: its rows read the obstacles' velocities in a moving scene (the time term, H23);
    # False: it treats each obstacle as static where it is at each step (the frozen reading)
    time_term: ClassVar[bool] = False

    @classmethod
    def applies_to(cls, system) -> bool:
        return True

    @classmethod
    def applies_to_obstacles(cls, obstacles, system) -> bool:
        """Whether the controller is defined among these (grown) obstacles on ``system``
        (a law built for circles says no to an ellipse: "not applicable", not an error)."""
        return True

    @classmethod
    def solver_applies(cls, solver: str, system) -> bool:
        """Whether ``solver`` can solve this controller's QP on ``system`` (the grid offers
        only those); a structure-exploiting solver may handle only some shapes."""
        return True

    def reset(self, scenario) -> None:
        raise NotImplementedError

    def follow(self, snapshot) -> None:
        """Take the obstacles of ``snapshot``: the scene this controller was reset on, later
        (each obstacle translated, :meth:`Scenario.at`). By default a reset on it; a law
        that packs circles moves their centres in place instead (:func:`move_packed`),
        which keeps its compiled step bound, its warm start and its fallback's state, and
        saves the reset's LQR (about 0.5 ms a step, decision H22)."""
        self.reset(snapshot)

    def obstacle_velocities(self, scenario, width: int | None = None) -> np.ndarray:
        """(n_obstacles, width or n_x): the obstacles' velocities this controller's rows
        use on ``scenario``: the snapshot's (:meth:`Scenario.at`) with the time term, zero
        in the frozen reading and on a static scene."""
        n = scenario.system.n_x if width is None else width
        rates = scenario.obstacle_velocities
        if not self.time_term or rates is None:
            return np.zeros((len(scenario.obstacles), n))
        return np.ascontiguousarray(rates[:, :n])

    def control(self, t: float, x: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        raise NotImplementedError

    def params(self) -> dict:
        """The parameters that define this controller (recorded in every result row)."""
        return {}

    def __getstate__(self):
        """A controller pickles without its bound compiled step (:func:`bound_step`, a
        closure over numba's entry point): the next ``control()`` binds it again."""
        state = self.__dict__.copy()
        if state.get("_bound") is not None:
            state["_bound"] = None
        return state

    def compiled_law(self):
        """``(step, args)`` once reset, if ``step(x, *args, u)`` computes in compiled code the
        control that :meth:`control` returns (the law the batched loop runs; ``perf`` times
        it in a compiled loop), else None."""
        return None

    def batched_law(self, scenario):
        """The record of this controller's law in the batched loop, once reset on
        ``scenario`` (:mod:`cdfbench.model.batched`: a ``namedtuple`` registered with
        ``register_law``), or None: it runs one start at a time. Raise
        :class:`~cdfbench.exceptions.CdfbenchError` to say why a setting is not batched."""
        return None

    def batched_drive(self, scenario):
        """The record of what turns the law's control into the plant's input (the car's
        heading law); by default the plant applies it as it is."""
        from cdfbench.controllers.heading_law import direct_record

        return direct_record()


def moved_centres(snapshot, width: int, r2, rs2=None) -> np.ndarray | None:
    """The centres (n, width) of ``snapshot``'s (grown) obstacles if they are as many circles
    on the first ``width`` coordinates as ``r2`` holds, with those squared radii (and the
    squared sensing radii ``rs2``): a snapshot of the scene they were packed from; else
    None."""
    from cdfbench.model.obstacles import Sphere

    obstacles = snapshot.grown_obstacles
    if len(obstacles) != len(r2):
        return None
    for k, ob in enumerate(obstacles):
        if not (type(ob) is Sphere and ob.dims == tuple(range(width)) and ob.radius**2 == r2[k]
                and (rs2 is None or ob.sensing_radius**2 == rs2[k])):  # fmt: skip
            return None
    return np.array([ob.center for ob in obstacles], dtype=float).reshape(-1, width)


def move_packed(obs, snapshot, vel=None, velocities=None) -> bool:
    """Write the centres of ``snapshot``'s (grown) obstacles into the packed rows ``obs``
    ([centre (w), r^2, r_s^2]) and ``velocities`` (w columns) into ``vel``, in place. False,
    with nothing written, unless :func:`moved_centres` finds them."""
    width = obs.shape[1] - 2
    centres = moved_centres(snapshot, width, obs[:, width], obs[:, width + 1])
    if centres is None:
        return False
    obs[:, :width] = centres
    if vel is not None:
        vel[:] = velocities
    return True


def checked_control(name: str, u, n_u: int, t: float) -> np.ndarray:
    """``u`` as a float array of the system's ``n_u`` inputs, or a ControllerError naming the
    controller: a control of another size, or not finite, would be run as a real outcome
    (a NaN control had ended "diverged" on the plane and "stalled" on the car, exit 0)."""
    from cdfbench.exceptions import ControllerError

    try:
        u = np.array(u, dtype=float)  # a copy: held and delayed, it must not change
    except (TypeError, ValueError):
        raise ControllerError(f"controller '{name}' returned a control that is not numbers "
                              f"at t = {t:g}: {u!r}"[:300]) from None  # fmt: skip
    if u.shape != (n_u,):
        raise ControllerError(f"controller '{name}' returned a control of shape {u.shape} at "
                              f"t = {t:g}; the system takes {n_u} inputs")  # fmt: skip
    if not np.all(np.isfinite(u)):
        raise ControllerError(f"controller '{name}' returned a control that is not finite at "
                              f"t = {t:g}: {u.tolist()}")  # fmt: skip
    return u


def is_plain_state(x, n: int) -> bool:
    """x is what a compiled step bound by :func:`bound_step` takes: a float64,
    C-contiguous ndarray of n entries."""
    return (type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,)
            and x.flags.c_contiguous and x.flags.aligned)  # fmt: skip


def bound_step(step, args, x, u):
    """``step(x, *args, u)`` for these argument types, as a function of (x, u) that calls the
    compiled code without numba's dispatch: dispatching types a record's every field at each
    call (1.1-1.7 us of a 3-6 us control step, measured), and a law's record and work arrays
    are fixed from one ``reset`` to the next. Call it only with x and u of the first call's
    kind (float64, C-contiguous, the same sizes): the entry point does not check them."""
    found = step(x, *args, u)  # compiles the overload (or loads it from numba's cache)
    entry = step.overloads[tuple(step.typeof_pyval(a) for a in (x, *args, u))].entry_point
    return (lambda x, u: entry(x, *args, u)), found
