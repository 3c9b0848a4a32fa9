"""The built-in systems' dynamics compiled, as the batched loop's plants
(:mod:`cdfbench.model.batched`): x' = f(x) + g(x) (gain u), each as its class's
``dynamics`` writes it, and the bicycle's steering stop (``KinematicBicycle.project``).
``gain`` is the plant's input gain (a perturbation: the model assumes 1)."""

from __future__ import annotations

import math
from collections import namedtuple

from numba import njit

from cdfbench.model.batched import register_plant

# the built-in plants share one record type, told apart by kind at run time: numba then
# compiles one loop per law, not per law and system (decision P12); a system of a plugin
# may register a record of its own (cdfbench.model.batched.register_plant)
Plant = namedtuple("Plant", "kind gain damping wheelbase max_steer joint_effort")
SINGLE_INTEGRATOR, DOUBLE_INTEGRATOR, DUFFING, CAR, BICYCLE = range(5)


def plant(kind: int, gain: float, *, damping=0.0, wheelbase=0.0, max_steer=0.0) -> Plant:
    """A built-in plant's record; ``joint_effort`` for the vehicles (their (v, omega) or
    (v, steering rate) effort is one term per step)."""
    return Plant(kind, float(gain), float(damping), float(wheelbase), float(max_steer),
                 kind in (CAR, BICYCLE))  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def _single_integrator(plant, x, applied, rates):
    for i in range(x.size):
        rates[i] = plant.gain * applied[i]


@njit(cache=True, inline="always", error_model="numpy")
def _double_integrator(plant, x, applied, rates):
    m = applied.size  # p' = v, v' = u
    for i in range(m):
        rates[i], rates[m + i] = x[m + i], plant.gain * applied[i]


@njit(cache=True, inline="always", error_model="numpy")
def _duffing(plant, x, applied, rates):
    cube = x[0] * x[0] * x[0]  # x1^3 written as in Duffing.f
    rates[0] = x[1]
    rates[1] = x[0] - cube - plant.damping * x[1] + plant.gain * applied[0]


@njit(cache=True, inline="always", error_model="numpy")
def _car(plant, x, applied, rates):
    v, omega = plant.gain * applied[0], plant.gain * applied[1]
    rates[0], rates[1], rates[2] = math.cos(x[2]) * v, math.sin(x[2]) * v, omega


@njit(cache=True, inline="always", error_model="numpy")
def _bicycle(plant, x, applied, rates):
    v = plant.gain * applied[0]
    rates[0], rates[1] = math.cos(x[2]) * v, math.sin(x[2]) * v
    rates[2], rates[3] = math.tan(x[3]) / plant.wheelbase * v, plant.gain * applied[1]


@njit(cache=True, inline="always", error_model="numpy")
def _steering_stop(plant, x):
    x[3] = min(max(x[3], -plant.max_steer), plant.max_steer)


@njit(cache=True, error_model="numpy")
def _rates(plant, x, applied, rates):
    if plant.kind == SINGLE_INTEGRATOR:
        _single_integrator(plant, x, applied, rates)
    elif plant.kind == DOUBLE_INTEGRATOR:
        _double_integrator(plant, x, applied, rates)
    elif plant.kind == DUFFING:
        _duffing(plant, x, applied, rates)
    elif plant.kind == CAR:
        _car(plant, x, applied, rates)
    else:
        _bicycle(plant, x, applied, rates)


@njit(cache=True, error_model="numpy")
def _project(plant, x):
    if plant.kind == BICYCLE:
        _steering_stop(plant, x)


register_plant(Plant, rates=_rates, project=_project)

__all__ = ["BICYCLE", "CAR", "DOUBLE_INTEGRATOR", "DUFFING", "SINGLE_INTEGRATOR", "Plant",
           "plant"]  # fmt: skip
