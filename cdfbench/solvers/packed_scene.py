"""The scene as the compiled kernels take it: a code for the built-in system and the
sphere obstacles as arrays, or None where the general (Python) path must serve."""

from __future__ import annotations

import numpy as np

from cdfbench.model.obstacles import Sphere
from cdfbench.model.systems import DoubleIntegrator, Duffing, SingleIntegrator

# the compiled rows' codes: not the plants' kinds (model/systems/plants.py numbers its own),
# and kept as they were: numba's cache holds them compiled into every caller of the rows, and
# a checkout updated over a warm cache would run the old code with new values (decision T2)
SINGLE_INTEGRATOR, DUFFING, DOUBLE_INTEGRATOR = 0, 1, 2


def system_code(system) -> int | None:
    if type(system) is SingleIntegrator:
        return SINGLE_INTEGRATOR
    if type(system) is Duffing:
        return DUFFING
    if type(system) is DoubleIntegrator:
        return DOUBLE_INTEGRATOR
    return None


def obstacle_width(system) -> int:
    """How many leading state coordinates the compiled kernels' spheres act on: the
    position's (the whole state of an integrator, a double integrator's position block)."""
    return len(system.position_dims)


def sphere_arrays(obstacles, width: int):
    """(centres, r^2, r_s^2) if every obstacle is a sphere on the state's first ``width``
    coordinates (:func:`obstacle_width`), else None."""
    if not all(type(ob) is Sphere and ob.dims == tuple(range(width)) for ob in obstacles):
        return None
    centres = np.array([ob.center for ob in obstacles], dtype=float).reshape(-1, width)
    r2 = np.array([ob.radius**2 for ob in obstacles], dtype=float)
    rs2 = np.array([ob.sensing_radius**2 for ob in obstacles], dtype=float)
    return centres, r2, rs2
