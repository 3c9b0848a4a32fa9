"""The scene as the compiled kernels take it: a code for the built-in system and the
sphere obstacles as arrays, or None where the general (Python) path must serve."""

from __future__ import annotations

import numpy as np

from cdfbench.model.obstacles import Sphere
from cdfbench.model.systems import Duffing, SingleIntegrator

SINGLE_INTEGRATOR, DUFFING = 0, 1


def system_code(system) -> int | None:
    if type(system) is SingleIntegrator:
        return SINGLE_INTEGRATOR
    if type(system) is Duffing:
        return DUFFING
    return None


def sphere_arrays(obstacles, n_x: int):
    """(centres, r^2, r_s^2) if every obstacle is a sphere on the whole state, else None."""
    if not all(type(ob) is Sphere and ob.dims == tuple(range(n_x)) for ob in obstacles):
        return None
    centres = np.array([ob.center for ob in obstacles], dtype=float).reshape(-1, n_x)
    r2 = np.array([ob.radius**2 for ob in obstacles], dtype=float)
    rs2 = np.array([ob.sensing_radius**2 for ob in obstacles], dtype=float)
    return centres, r2, rs2
