r"""The bicycle law: a planar velocity u becomes the kinematic bicycle's (v, sigma).

The heading law (:class:`cdfbench.controllers.heading.HeadingLaw`) gives the speed v and the
turn rate omega a unicycle would use. A bicycle cannot turn in place, so where the aligned
speed law would stop it (u behind the heading) it keeps creeping forward at
v = min(creep_speed, ||u||), which the obstacle guard still caps. Its steering reference is
the angle that turns at omega at speed v (at the creep speed when slower: atan2(L omega, v)
jumps between the limits as omega changes sign at v = 0), inside the limit,

    delta_ref = clip(atan(L omega / max(v, creep_speed)), -max_steer, max_steer),

and the steering rate tracks it, sigma = clip(steer_gain (delta_ref - delta), +-max_steer_rate).
With steer_gain times the control step <= 1 each update moves delta at most to delta_ref,
so the nominal Euler steps never reach the plant's steering stop (|delta| = max_steer,
where :meth:`KinematicBicycle.project` clips); a delay, noise on the seen delta or an input
gain can push a rate into the stop, and the plant then holds delta at the limit.
"""

from __future__ import annotations

import math

import numpy as np

from cdfbench.controllers.base import StepInfo, check_number
from cdfbench.controllers.heading import HeadingLaw
from cdfbench.exceptions import ParameterError

BICYCLE_KEYS = ("steer_gain", "max_steer_rate", "creep_speed")  # beyond the heading law's


class BicycleLaw(HeadingLaw):
    """Wraps a controller of the bicycle's planar single integrator.

    Args:
        inner: a controller for ``SingleIntegrator(2)``.
        steer_gain: 1/s, the steering rate per radian of steering error; at most
            1 / (control step).
        max_steer_rate: |sigma| saturation, rad/s.
        creep_speed: the forward speed kept while turning towards a u behind the heading.
        **heading: the heading law's parameters (k, omega_max, v_max, min_speed, speed,
            guard_gain).
    """

    def __init__(
        self,
        inner,
        steer_gain: float = 20.0,
        max_steer_rate: float = 5.0,
        creep_speed: float = 0.3,
        **heading,
    ):
        super().__init__(inner, **heading)
        self.steer_gain = check_number("bicycle", "steer_gain", steer_gain)
        self.max_steer_rate = check_number("bicycle", "max_steer_rate", max_steer_rate)
        self.creep_speed = check_number("bicycle", "creep_speed", creep_speed)

    def params(self) -> dict:
        return {**super().params(), "steer_gain": self.steer_gain,
                "max_steer_rate": self.max_steer_rate, "creep_speed": self.creep_speed}  # fmt: skip

    def reset(self, scenario) -> None:
        super().reset(scenario)
        if self.steer_gain * self.dt > 1.0:
            raise ParameterError(
                f"bicycle: steer_gain must be <= 1 / (control step) = {1.0 / self.dt:g}, got "
                f"{self.steer_gain}"
            )
        self.wheelbase = scenario.system.wheelbase
        self.max_steer = scenario.system.max_steer

    def batched_drive(self, scenario):
        from cdfbench.controllers.heading_law import bicycle_record

        return bicycle_record(self, scenario)

    def control(self, t: float, x: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        x = np.asarray(x, dtype=float)
        (v, omega), info = super().control(t, x[:3])
        wanted = math.hypot(*info.design_u)
        if v < self.creep_speed and wanted > self.min_speed:  # turn while creeping on
            v = min(self.creep_speed, wanted, self.v_max)
            if self.guard_gain > 0.0:
                v = self._guard(x[:3], v)
        reference = math.atan(self.wheelbase * omega / max(v, self.creep_speed))
        reference = min(max(reference, -self.max_steer), self.max_steer)
        sigma = self.steer_gain * (reference - x[3])
        sigma = min(max(sigma, -self.max_steer_rate), self.max_steer_rate)
        return np.array([v, sigma]), info


__all__ = ["BICYCLE_KEYS", "BicycleLaw"]
