"""The drives of the batched loop (:mod:`cdfbench.model.batched`) compiled: the car's heading
law and the bicycle's, computing what :meth:`HeadingLaw.control` and
:meth:`BicycleLaw.control` do (``tests/test_batch.py`` holds them equal), and the direct
drive of every other system."""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from cdfbench.model.batched import register_drive

# the drives share one record type, told apart by kind at run time (as the plants do:
# one loop per law, decision P12): the plant applies u itself (DIRECT), the car's heading
# law (HEADING: HeadingLaw's settings, aligned 1.0 for speed="aligned", guard its gain there,
# else 0, and the control step it differentiates the reference over), the bicycle's
# (BICYCLE: the heading law's, then BicycleLaw's and its system's limits)
Drive = namedtuple(
    "Drive",
    "kind k omega_max v_max min_speed aligned guard control_step wheelbase max_steer "
    "steer_gain max_steer_rate creep",
)
DIRECT, HEADING, BICYCLE = range(3)


def direct_record() -> Drive:
    """The drive of every system but the vehicles."""
    return Drive(DIRECT, *([0.0] * 12))


def heading_record(law, scenario, kind: int = HEADING) -> Drive:
    """The drive of a :class:`~cdfbench.controllers.heading.HeadingLaw` on ``scenario``."""
    aligned = law.speed == "aligned"
    return Drive(kind, float(law.k), float(law.omega_max), float(law.v_max),
                 float(law.min_speed), float(aligned),
                 float(law.guard_gain) if aligned else 0.0, float(scenario.control_step),
                 0.0, 0.0, 0.0, 0.0, 0.0)  # fmt: skip


def bicycle_record(law, scenario) -> Drive:
    """The drive of a :class:`~cdfbench.controllers.bicycle.BicycleLaw` on ``scenario``."""
    system = scenario.system
    return heading_record(law, scenario, BICYCLE)._replace(
        wheelbase=float(system.wheelbase), max_steer=float(system.max_steer),
        steer_gain=float(law.steer_gain), max_steer_rate=float(law.max_steer_rate),
        creep=float(law.creep_speed))  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def _wrap(a):
    """As cdfbench.controllers.heading.wrap_angle: into (-pi, pi]."""
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.pi if w == -np.pi else w


@njit(cache=True, inline="always", error_model="numpy")
def _guard(seen, v, obs, gain):
    """As HeadingLaw._guard: the largest speed <= v with c' >= -gain c for each circle."""
    nd = obs.shape[1] - 2
    for o in range(obs.shape[0]):
        c_o = (seen[0] - obs[o, 0]) ** 2 + (seen[1] - obs[o, 1]) ** 2 - obs[o, nd]
        rate = 2.0 * ((seen[0] - obs[o, 0]) * math.cos(seen[2])
                      + (seen[1] - obs[o, 1]) * math.sin(seen[2]))  # fmt: skip
        if rate < 0.0:
            v = min(v, gain * max(c_o, 0.0) / -rate)
    return v


@njit(cache=True)
def _work(drive):
    """The reference heading and whether there is one yet."""
    return np.zeros(2)


@njit(cache=True, inline="always", error_model="numpy")
def _heading(drive, state, seen, u, obs):
    """The car's (v, omega) for the planar u at the seen state."""
    speed = math.hypot(u[0], u[1])
    reference, has_reference = state[0], state[1] > 0.0
    if speed > drive.min_speed:
        new_reference = math.atan2(u[1], u[0])
    else:
        new_reference = reference if has_reference else seen[2]
    rate = _wrap(new_reference - reference) / drive.control_step if has_reference else 0.0
    state[0], state[1] = new_reference, 1.0
    omega = rate - drive.k * _wrap(seen[2] - new_reference)
    omega = min(max(omega, -drive.omega_max), drive.omega_max)
    if drive.aligned > 0.0:  # speed="aligned": u projected on the heading
        speed = max(0.0, u[0] * math.cos(seen[2]) + u[1] * math.sin(seen[2]))
    v = min(speed, drive.v_max)
    if drive.guard > 0.0:
        v = _guard(seen, v, obs, drive.guard)
    return v, omega


@njit(cache=True, inline="always", error_model="numpy")
def _heading_step(drive, state, seen, u, obs, command):
    command[0], command[1] = _heading(drive, state, seen, u, obs)


@njit(cache=True, inline="always", error_model="numpy")
def _bicycle_step(drive, state, seen, u, obs, command):
    """As BicycleLaw.control: creep while turning, steer towards omega."""
    v, omega = _heading(drive, state, seen, u, obs)
    wanted = math.hypot(u[0], u[1])
    if v < drive.creep and wanted > drive.min_speed:
        v = min(drive.creep, wanted, drive.v_max)
        if drive.guard > 0.0:
            v = _guard(seen, v, obs, drive.guard)
    steer = math.atan(drive.wheelbase * omega / max(v, drive.creep))
    steer = min(max(steer, -drive.max_steer), drive.max_steer)
    sigma = drive.steer_gain * (steer - seen[3])
    command[0] = v
    command[1] = min(max(sigma, -drive.max_steer_rate), drive.max_steer_rate)


@njit(cache=True, error_model="numpy")
def _step(drive, state, seen, u, obs, command):
    if drive.kind == HEADING:
        _heading_step(drive, state, seen, u, obs, command)
    elif drive.kind == BICYCLE:
        _bicycle_step(drive, state, seen, u, obs, command)
    else:
        for i in range(u.size):
            command[i] = u[i]


register_drive(Drive, work=_work, step=_step)

__all__ = ["BICYCLE", "DIRECT", "HEADING", "Drive", "bicycle_record", "direct_record",
           "heading_record"]  # fmt: skip
