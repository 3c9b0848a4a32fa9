r"""The heading law: a planar velocity u becomes the car's (v, omega).

theta~ = atan2(u2, u1), omega = d(theta~)/dt - k wrap(theta - theta~), and the speed is

- ``speed="aligned"`` (default): v = max(0, u . e_theta) = ||u|| max(0, cos(theta - theta~)),
  the projection of u on the heading: the car never moves forward while facing away from u,
  and its velocity v e_theta never has a component against u. A guard then caps v so that
  no obstacle function falls faster than c' = -guard_gain c along the heading: with
  guard_gain dt < 1 the next Euler state, and the segment to it, stay outside every (grown)
  circle or ellipse (c is a convex quadratic, so c(p + s v e) >= (1 - guard_gain s) c). The
  guarantee is the guard's own, whatever the planar controller does (for a function
  obstacle it is only a first-order one);
- ``speed="paper"``: v = ||u|| whatever the heading error (the paper's law; from a heading
  far from u it drives at full speed in the wrong direction).

d(theta~)/dt is the backward difference of the unwrapped theta~ (the wrapped increment
over dt), so crossing +-pi gives no spike; both outputs are saturated.
"""

from __future__ import annotations

import math

import numpy as np

from cdfbench.controllers.base import Controller, StepInfo, check_number, checked_control
from cdfbench.exceptions import ParameterError

SPEED_LAWS = ("aligned", "paper")  # the default first


def wrap_angle(a):
    """Wrap angles into (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w) if w.ndim else (np.pi if w == -np.pi else float(w))


class HeadingLaw(Controller):
    """Wraps a controller of the car's planar single integrator.

    Args:
        inner: a controller for ``SingleIntegrator(2)`` (QP-CDF, CBF-QP, grad rho, ...).
        k: heading gain (the paper's k = 10).
        omega_max: |omega| saturation, rad/s.
        v_max: speed saturation.
        min_speed: below this ||u|| the heading reference is held (atan2 is undefined at 0).
        speed: the speed law, one of :data:`SPEED_LAWS` (see the module docstring).
        guard_gain: the aligned law's guard, 1/s (0 turns it off); must be < 1 / (the control
            step: dt, or the control period).
    """

    def __init__(
        self,
        inner: Controller,
        k: float = 10.0,
        omega_max: float = 10.0,
        v_max: float = 2.0 * math.sqrt(2.0),
        min_speed: float = 1e-9,
        speed: str = "aligned",
        guard_gain: float = 10.0,
    ):
        self.inner = inner
        self.name = inner.name
        self.k = check_number("heading", "k", k)
        self.omega_max = check_number("heading", "omega_max", omega_max)
        self.v_max = check_number("heading", "v_max", v_max)
        self.min_speed = check_number("heading", "min_speed", min_speed, strict=False)
        if speed not in SPEED_LAWS:
            raise ParameterError(f"heading: speed must be one of {list(SPEED_LAWS)}, got {speed!r}")
        self.speed = speed
        self.guard_gain = check_number("heading", "guard_gain", guard_gain, strict=False)

    def params(self) -> dict:
        return {
            **self.inner.params(),
            "heading_k": self.k,
            "omega_max": self.omega_max,
            "v_max": self.v_max,
            "heading_speed": self.speed,
            "guard_gain": self.guard_gain,
        }

    def reset(self, scenario) -> None:
        self.dt = scenario.control_step  # dt, or the control period of a zero-order hold
        if self.guard_gain * self.dt >= 1.0:
            raise ParameterError(
                f"heading: guard_gain must be < 1 / (control step) = {1.0 / self.dt:g}, got "
                f"{self.guard_gain}"
            )
        self._guarded = scenario.grown_obstacles if self.speed == "aligned" else ()
        self.inner.reset(scenario.design())
        self._previous_reference: float | None = None

    def control(self, t: float, x: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        x = np.asarray(x, dtype=float)
        u, info = self.inner.control(t, x[:2])
        u = checked_control(self.name, u, 2, t)  # the planar law's: NaN had become v = 0
        speed = float(np.hypot(u[0], u[1]))
        previous = self._previous_reference
        if speed > self.min_speed:
            reference = math.atan2(u[1], u[0])
        else:
            reference = x[2] if previous is None else previous
        rate = 0.0 if previous is None else wrap_angle(reference - previous) / self.dt
        self._previous_reference = reference
        omega = rate - self.k * wrap_angle(x[2] - reference)
        omega = float(np.clip(omega, -self.omega_max, self.omega_max))
        if self.speed == "aligned":
            speed = max(0.0, u[0] * math.cos(x[2]) + u[1] * math.sin(x[2]))
        v = min(speed, self.v_max)
        if self.guard_gain > 0.0:
            v = self._guard(x, v)
        return np.array([v, omega]), _with_design_u(info, u)

    def batched_law(self, scenario):
        return self.inner.batched_law(scenario.design())

    def batched_drive(self, scenario):
        from cdfbench.controllers.heading_law import heading_record

        return heading_record(self, scenario)

    def _guard(self, x: np.ndarray, v: float) -> float:
        """The largest speed <= v with c_k' >= -guard_gain c_k for every obstacle."""
        heading = np.array([math.cos(x[2]), math.sin(x[2]), 0.0])
        for ob in self._guarded:
            rate = float(ob.grad_c(x) @ heading)  # dc/ds along the heading
            if rate < 0.0:
                v = min(v, self.guard_gain * max(float(ob.c(x)), 0.0) / -rate)
        return v


def _with_design_u(info: StepInfo, u) -> StepInfo:
    from dataclasses import replace

    return replace(info, design_u=tuple(float(v) for v in u))
