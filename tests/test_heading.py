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


def test_the_guard_keeps_the_next_step_outside_every_obstacle():
    """Any planar u, any heading, starts just outside a circle or an ellipse: one Euler
    step (and the segment to it) never enters, and c falls by at most guard_gain dt."""
    from dataclasses import replace

    from cdfbench.model.obstacles import Ellipse

    rng = np.random.default_rng(7)
    base = dubins_scenario()
    ellipse = Ellipse((3.0, 1.0), (2.0, 0.8), angle=0.6, sensing_margin=0.5)
    for obstacles in (base.obstacles, (ellipse,)):
        scenario = replace(base, obstacles=obstacles)
        ob = obstacles[0]
        axes = ob.axes if isinstance(ob, Ellipse) else np.array([ob.radius, ob.radius])
        turn = getattr(ob, "R", np.eye(2))
        checked = capped = 0
        for _ in range(400):  # just outside the surface: up to 0.1 of a semi-axis
            phi = rng.uniform(0.0, 2.0 * math.pi)
            scale = 1.0 + rng.uniform(1e-4, 0.1)
            p = ob.center + turn @ (scale * axes * [math.cos(phi), math.sin(phi)])
            x = np.array([*p, rng.uniform(-math.pi, math.pi)])
            u = rng.uniform(-2.0, 2.0, 2)
            law = HeadingLaw(Scripted([u]), speed="aligned")
            law.reset(scenario)
            (v, _), _ = law.control(0.0, x)
            projection = max(0.0, u @ [math.cos(x[2]), math.sin(x[2])])
            capped += v < min(projection, law.v_max) - 1e-12
            step = x + scenario.dt * np.array([v * math.cos(x[2]), v * math.sin(x[2]), 0.0])
            assert ob.c(step) >= (1.0 - law.guard_gain * scenario.dt) * ob.c(x) - 1e-12
            assert not ob.segment_hits(x, step)
            checked += 1
        assert checked == 400 and capped > 20  # the guard acted, and was needed


def test_the_guard_is_off_at_zero_and_checked_against_dt():
    scenario = dubins_scenario()
    x = np.array([0.9, 1.0, 0.0])  # 0.1 from the first circle, facing it
    for gain, expected in ((0.0, 2.0), (10.0, None)):
        law = HeadingLaw(Scripted([(2.0, 0.0)]), guard_gain=gain)
        law.reset(scenario)
        (v, _), _ = law.control(0.0, x)
        if expected is None:
            assert v < 2.0
        else:
            assert v == expected
    too_fast = HeadingLaw(Scripted([(2.0, 0.0)]), guard_gain=100.0)
    with pytest.raises(
        ParameterError, match=r"guard_gain must be < 1 / \(control step\) = 100, got 100.0"
    ):
        too_fast.reset(scenario)
