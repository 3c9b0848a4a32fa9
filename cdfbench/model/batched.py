"""What the batched loop (:mod:`cdfbench.sim.batch`) asks of a law, a drive and a plant.

The loop is one compiled function that knows no controller or system by name. Each takes
part as a *record*, a ``namedtuple`` whose class numba types, and the compiled functions
registered for that class here; numba picks them by the record's type when it compiles the
loop, so each (law, drive, plant) compiles its own loop, cached on disk like any other:

- a **law** (the controller): ``work(law, n, m)`` allocates what one trajectory needs (its
  scratch and its state, e.g. a warm start or a held input), ``step(law, work, x, now, u)``
  writes the control u at the (seen) state x of the design model and returns SOLVED,
  RELAXED (an infeasible QP solved relaxed: counted) or UNSOLVED (the one-at-a-time path
  must run it); ``vehicle(law, work, seen, command)`` may filter the drive's command (a law
  that drives the car itself), returning the same codes;
- a **drive** turns u into the plant's inputs (the car's heading law), with its own state;
- a **plant** gives x' at (x, applied input) and projects x onto its state space.

A plugin registers its own law the same way (``examples/plugin``). Compiled functions that
take a plugin's records are not written to numba's cache from ``cdfbench`` (its index would
hold types that a process without the plugin cannot load): the plugin's own are cached in
its package, and the batched loop compiles its twin for them in each process.
"""

from __future__ import annotations

from numba import njit, types
from numba.extending import overload

SOLVED, RELAXED, UNSOLVED = 0, 1, 2


def law_work(law, n, m):
    """One trajectory's work for ``law`` (compiled: see :func:`register_law`)."""
    raise NotImplementedError("a compiled-only function: called inside the batched loop")


def law_step(law, work_, x, now, u):
    """The control at x into u; SOLVED, RELAXED or UNSOLVED (compiled only)."""
    raise NotImplementedError("a compiled-only function: called inside the batched loop")


def law_vehicle(law, work_, seen, command):
    """The law's filter of the drive's command (compiled only)."""
    raise NotImplementedError("a compiled-only function: called inside the batched loop")


def drive_work(drive):
    """One trajectory's state for ``drive`` (compiled only)."""
    raise NotImplementedError("a compiled-only function: called inside the batched loop")


def drive_step(drive, state, seen, u, obs, command):
    """The plant's inputs for the control u at the seen state into command (compiled only)."""
    raise NotImplementedError("a compiled-only function: called inside the batched loop")


def plant_rates(plant, x, applied, rates_):
    """x' at x under the applied input into rates (compiled only)."""
    raise NotImplementedError("a compiled-only function: called inside the batched loop")


def plant_project(plant, x):
    """x projected in place onto the plant's state space (compiled only)."""
    raise NotImplementedError("a compiled-only function: called inside the batched loop")


def _inlined(function):
    """``function`` (compiled) inlined into the loop that calls it: a call that is not
    inlined passes the record's arrays, and counts their references, at every step (the
    thin adaptors of each law cost the nominal 0.25 us of its 0.19 us step, measured)."""
    return njit(inline="always", error_model="numpy")(function.py_func)


def _of(record):
    """A typing test: is a numba type that of a ``record`` instance?"""
    return lambda t: isinstance(t, types.BaseNamedTuple) and t.instance_class is record


# the defaults serve every record type, a plugin's too: not cached, as numba's cache index
# would then hold a plugin's types, which a process without the plugin cannot read
@njit
def _no_filter(law, work, seen, command):
    return SOLVED


@njit
def _no_projection(plant, x):
    return None


def register_law(record, *, work, step, vehicle=None) -> None:
    """Make ``record`` instances batched laws: ``work`` and ``step`` (and ``vehicle``, none
    by default) compiled functions of the signatures of :func:`law_work`, :func:`law_step`,
    :func:`law_vehicle`."""
    is_record, vehicle = _of(record), _no_filter if vehicle is None else vehicle
    work, step, vehicle = _inlined(work), _inlined(step), _inlined(vehicle)

    @overload(law_work, inline="always")
    def _work(law, n, m):
        if is_record(law):
            return lambda law, n, m: work(law, n, m)

    @overload(law_step, inline="always")
    def _step(law, work_, x, now, u):
        if is_record(law):
            return lambda law, work_, x, now, u: step(law, work_, x, now, u)

    @overload(law_vehicle, inline="always")
    def _vehicle(law, work_, seen, command):
        if is_record(law):
            return lambda law, work_, seen, command: vehicle(law, work_, seen, command)


def register_drive(record, *, work, step) -> None:
    """Make ``record`` instances drives (:func:`drive_work`, :func:`drive_step`)."""
    # not inlined: compiled once and shared by every law's loop (inlined, each law's loop
    # compiled the drives and the plants again: 29.5 against 17.3 s of a cold compile of the
    # nominal's loop; the step as fast, its records all scalars)
    is_record = _of(record)

    @overload(drive_work, inline="always")
    def _work(drive):
        if is_record(drive):
            return lambda drive: work(drive)

    @overload(drive_step, inline="always")
    def _step(drive, state, seen, u, obs, command):
        if is_record(drive):
            return lambda drive, state, seen, u, obs, command: step(drive, state, seen, u, obs,
                                                                     command)  # fmt: skip


def register_plant(record, *, rates, project=None) -> None:
    """Make ``record`` instances plants (:func:`plant_rates`, :func:`plant_project`). The
    record has a field ``joint_effort``: True if the run's effort adds |applied|^2 dt as one
    term per step (the vehicles'), False if input by input."""
    if "joint_effort" not in record._fields:
        raise TypeError(f"a plant record needs a joint_effort field: {record.__name__}")
    is_record, project = _of(record), _no_projection if project is None else project
    # not inlined, as the drives (register_drive)

    @overload(plant_rates, inline="always")
    def _rates(plant, x, applied, rates_):
        if is_record(plant):
            return lambda plant, x, applied, rates_: rates(plant, x, applied, rates_)

    @overload(plant_project, inline="always")
    def _project(plant, x):
        if is_record(plant):
            return lambda plant, x: project(plant, x)


__all__ = [
    "RELAXED",
    "SOLVED",
    "UNSOLVED",
    "drive_step",
    "drive_work",
    "law_step",
    "law_vehicle",
    "law_work",
    "plant_project",
    "plant_rates",
    "register_drive",
    "register_law",
    "register_plant",
]
