"""The car's heading law: angle wrapping, no omega spike at +-pi, saturations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.controllers.base import Controller, QPStatus, StepInfo
from cdfbench.controllers.heading import HeadingLaw, wrap_angle
from cdfbench.exceptions import ParameterError


class Scripted(Controller):
    """Returns the planar controls it is given, one per call."""

    name = "scripted"

    def __init__(self, controls):
        self.controls = list(controls)

    def reset(self, scenario):
        self.k = 0

    def control(self, t, x):
        u = np.asarray(self.controls[self.k], dtype=float)
        self.k += 1
        return u, StepInfo(QPStatus.NO_QP, mode="closed_form")


def test_wrap_angle():
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(2 * math.pi + 0.1) == pytest.approx(0.1)
    assert np.allclose(wrap_angle(np.array([-3.5, 3.5])), [-3.5 + 2 * math.pi, 3.5 - 2 * math.pi])


def test_no_omega_spike_when_the_reference_crosses_pi():
    """u turns slowly through the negative x axis: atan2 jumps by 2 pi, omega must not."""
    scenario = dubins_scenario()
    angles = np.linspace(math.pi - 0.05, math.pi + 0.05, 21)  # crosses +-pi
    law = HeadingLaw(Scripted([(math.cos(a), math.sin(a)) for a in angles]), k=10.0)
    law.reset(scenario)
    rate = 0.005 / scenario.dt  # the reference's true rate of turn
    omegas = []
    for a in angles:
        state = np.array([0.0, 0.0, a])  # heading already aligned (unwrapped on purpose)
        (_, omega), _ = law.control(0.0, state)
        omegas.append(omega)
    assert np.allclose(omegas[1:], rate, atol=1e-6)


def test_heading_error_uses_the_short_way_round():
    scenario = dubins_scenario()
    law = HeadingLaw(Scripted([(-1.0, 1e-3)]), k=10.0, omega_max=100.0, speed="paper")
    law.reset(scenario)
    (v, omega), info = law.control(0.0, np.array([0.0, 0.0, -math.pi + 0.01]))
    # theta - theta~ ~ -pi + 0.01 - (pi - 0.001) wraps to ~ +0.011: a small, negative omega
    assert -0.2 < omega < 0
    assert v == pytest.approx(math.hypot(1.0, 1e-3))
    assert info.design_u == pytest.approx((-1.0, 1e-3))


@pytest.mark.parametrize("heading", [0.0, 0.5, 1.5, 2.0, math.pi, -2.5])
def test_aligned_speed_is_the_projection_on_the_heading(heading):
    """v = max(0, u . e_theta): full speed when aligned, none while facing away from u."""
    scenario = dubins_scenario()
    law = HeadingLaw(Scripted([(1.2, 0.0)]))
    law.reset(scenario)
    (v, _), _ = law.control(0.0, np.array([0.0, 0.0, heading]))
    assert v == pytest.approx(max(0.0, 1.2 * math.cos(heading)), abs=1e-15)
    assert (v > 0) == (abs(heading) < math.pi / 2)


def test_an_unknown_speed_law_is_refused():
    with pytest.raises(ParameterError, match=r"speed must be one of \['aligned', 'paper'\]"):
        HeadingLaw(Scripted([(1.0, 0.0)]), speed="fast")


def test_saturations():
    scenario = dubins_scenario()
    law = HeadingLaw(Scripted([(0.0, -5.0)]), k=10.0, omega_max=10.0, v_max=2.0, speed="paper")
    law.reset(scenario)
    (v, omega), _ = law.control(0.0, np.array([0.0, 0.0, math.pi / 2]))
    assert v == 2.0 and omega == -10.0  # -k * wrap(pi) = -31.4, clipped
    aligned = HeadingLaw(Scripted([(0.0, -5.0)]), k=10.0, omega_max=10.0, v_max=2.0)
    aligned.reset(scenario)
    (v, _), _ = aligned.control(0.0, np.array([0.0, 0.0, -math.pi / 2 + 0.1]))
    assert v == 2.0  # 5 cos(0.1) = 4.98, clipped


def test_zero_control_keeps_the_heading():
    scenario = dubins_scenario()
    law = HeadingLaw(Scripted([(0.0, 0.0), (0.0, 0.0)]))
    law.reset(scenario)
    for _ in range(2):
        (v, omega), _ = law.control(0.0, np.array([1.0, 1.0, 0.3]))
        assert v == 0.0 and omega == 0.0
