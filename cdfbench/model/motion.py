"""How an obstacle moves: its centre's displacement from where it is at t = 0.

A motion is a pure function of time, so a run can be replayed and two controllers meet the
same obstacles at the same moments. The kinds are those the dynamic-navigation papers and
their peers run (constant velocity, waypoints, a sinusoid): ``spec()`` is the scenario
file's ``motion = {...}`` table, and :func:`motion_from_spec` reads it back, refusing any
value that is not finite or not of the obstacle's dimension.
"""

from __future__ import annotations

import math

import numpy as np

from cdfbench.exceptions import ScenarioError


def _is_number(value) -> bool:
    """A number as a file gives one: not a bool, not a string of digits."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def _vector(name: str, value, dim: int) -> np.ndarray:
    if not (isinstance(value, list | tuple | np.ndarray)
            and all(_is_number(v) for v in np.ravel(np.asarray(value, dtype=object)))):  # fmt: skip
        raise ScenarioError(f"motion {name} must be {dim} finite numbers, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ScenarioError(f"motion {name} must be {dim} finite numbers, got {value!r}") from None
    if arr.size != dim or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"motion {name} must be {dim} finite numbers, got {value!r}")
    return arr


def _number(name: str, value, *, positive: bool = False) -> float:
    if not _is_number(value):
        raise ScenarioError(f"motion {name} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ScenarioError(f"motion {name} must be a number, got {value!r}") from None
    if not math.isfinite(number) or (positive and number <= 0):
        what = "a finite number > 0" if positive else "a finite number"
        raise ScenarioError(f"motion {name} must be {what}, got {value!r}")
    return number


class Motion:
    """The centre's displacement ``offset(t)`` (zero at t = 0) and its rate."""

    kind: str

    def offset(self, t: float) -> np.ndarray:
        raise NotImplementedError

    def velocity(self, t: float) -> np.ndarray:
        raise NotImplementedError

    def top_speed(self) -> float:
        """The largest speed the centre reaches: what the study compares with the robot's."""
        raise NotImplementedError

    def spec(self) -> dict:
        raise NotImplementedError

    def __repr__(self):
        return f"{type(self).__name__}({self.spec()})"


class ConstantVelocity(Motion):
    """offset(t) = v t."""

    kind = "constant_velocity"

    def __init__(self, velocity):
        self.v = np.asarray(velocity, dtype=float).reshape(-1)

    def offset(self, t):
        return self.v * t

    def velocity(self, t):
        return self.v.copy()

    def top_speed(self):
        return float(np.linalg.norm(self.v))

    def spec(self):
        return {"kind": self.kind, "velocity": self.v.tolist()}


class Waypoints(Motion):
    """Piecewise linear through ``points`` (offsets from the t = 0 centre) at ``times``
    (increasing, the first 0, whose point is the zero offset); held at the last one."""

    kind = "waypoints"

    def __init__(self, times, points):
        self.times = np.asarray(times, dtype=float).reshape(-1)
        self.points = np.asarray(points, dtype=float).reshape(self.times.size, -1)

    def offset(self, t):
        return np.array([np.interp(t, self.times, column) for column in self.points.T])

    def velocity(self, t):
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        if i >= self.times.size - 1 or i < 0:
            return np.zeros(self.points.shape[1])
        span = self.times[i + 1] - self.times[i]
        return (self.points[i + 1] - self.points[i]) / span

    def top_speed(self):
        legs = np.diff(self.points, axis=0)
        return float(np.max(np.linalg.norm(legs, axis=1) / np.diff(self.times), initial=0.0))

    def spec(self):
        return {"kind": self.kind, "times": self.times.tolist(), "points": self.points.tolist()}


class Sinusoid(Motion):
    """offset(t) = a (sin(omega t + phase) - sin(phase)): a back-and-forth along ``a``."""

    kind = "sinusoid"

    def __init__(self, amplitude, omega: float, phase: float = 0.0):
        self.a = np.asarray(amplitude, dtype=float).reshape(-1)
        self.omega = float(omega)
        self.phase = float(phase)

    def offset(self, t):
        return self.a * (math.sin(self.omega * t + self.phase) - math.sin(self.phase))

    def velocity(self, t):
        return self.a * self.omega * math.cos(self.omega * t + self.phase)

    def top_speed(self):
        return float(np.linalg.norm(self.a) * abs(self.omega))

    def spec(self):
        return {"kind": self.kind, "amplitude": self.a.tolist(), "omega": self.omega,
                "phase": self.phase}  # fmt: skip


KINDS = ("constant_velocity", "waypoints", "sinusoid")
_KEYS = {
    "constant_velocity": {"velocity"},
    "waypoints": {"times", "points"},
    "sinusoid": {"amplitude", "omega", "phase"},
}


def motion_from_spec(spec, dim: int) -> Motion:
    """The motion of a scenario file's ``motion = {kind = ..., ...}`` for an obstacle on
    ``dim`` coordinates; one :class:`ScenarioError` naming the first bad value."""
    if isinstance(spec, Motion):
        spec = spec.spec()
    if not isinstance(spec, dict):
        raise ScenarioError(f"motion must be a table with a kind, got {spec!r}")
    kind = spec.get("kind")
    if kind not in KINDS:
        raise ScenarioError(f"motion kind must be one of {', '.join(KINDS)}, got {kind!r}")
    unknown = set(spec) - _KEYS[kind] - {"kind"}
    if unknown:
        raise ScenarioError(f"motion {kind} takes {', '.join(sorted(_KEYS[kind]))}; "
                            f"unknown: {', '.join(sorted(unknown))}")  # fmt: skip
    missing = _KEYS[kind] - set(spec) - ({"phase"} if kind == "sinusoid" else set())
    if missing:
        raise ScenarioError(f"motion {kind} needs {', '.join(sorted(missing))}")
    if kind == "constant_velocity":
        return ConstantVelocity(_vector("velocity", spec["velocity"], dim))
    if kind == "sinusoid":
        return Sinusoid(_vector("amplitude", spec["amplitude"], dim),
                        _number("omega", spec["omega"], positive=True),
                        _number("phase", spec.get("phase", 0.0)))  # fmt: skip
    times = spec["times"]
    if not isinstance(times, list | tuple) or len(times) < 2:
        raise ScenarioError(f"motion waypoints needs 2 or more times, got {times!r}")
    times = np.array([_number("times", t) for t in times])
    points = spec["points"]
    if not isinstance(points, list | tuple) or len(points) != times.size:
        raise ScenarioError(f"motion waypoints needs a point per time ({times.size}), "
                            f"got {points!r}")  # fmt: skip
    points = np.array([_vector("points", p, dim) for p in points])
    if times[0] != 0.0 or np.any(np.diff(times) <= 0):
        raise ScenarioError(f"motion times must start at 0 and increase, got {times.tolist()}")
    if np.any(points[0] != 0.0):
        raise ScenarioError("motion points are offsets from the obstacle's centre at t = 0: "
                            f"the first must be zero, got {points[0].tolist()}")  # fmt: skip
    return Waypoints(times, points)


__all__ = ["KINDS", "ConstantVelocity", "Motion", "Sinusoid", "Waypoints", "motion_from_spec"]
