"""A vortex field (De Luca and Oriolo, 1994): straight at the target, and inside an
obstacle's sensing ring turned along the circle, towards the side the target is on.

The extension example of ``docs/extending.md``: the whole controller, its study ranges, its
line in the figures, its family and its compiled law are this module; the package's entry
point registers it. ``control()`` and the batched loop call the same compiled step
(:func:`vortex_step`), which the law's record (:data:`VortexLaw`) and ``register_law``
hand to the batched loop, so it runs batched like the built-ins.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from cdfbench import Controller, ControllerSpec, QPStatus, StepInfo
from cdfbench.model.batched import SOLVED, register_law
from cdfbench.model.obstacles import Sphere
from cdfbench.model.systems import SingleIntegrator

# the law as the batched loop takes it: the gains, the input bound, the target and one row
# [centre x, centre y, radius, sensing radius] per obstacle
VortexLaw = namedtuple("VortexLaw", "swirl push bound target obs")


@njit(cache=True)
def vortex_step(x, law, u):
    """u = the vortex field's velocity at x, scaled so that max_i |u_i| = the bound."""
    gx, gy = law.target[0] - x[0], law.target[1] - x[1]
    reach = max(math.hypot(gx, gy), 1e-9)
    u[0], u[1] = gx / reach, gy / reach
    for o in range(law.obs.shape[0]):
        ax, ay = x[0] - law.obs[o, 0], x[1] - law.obs[o, 1]
        d = math.hypot(ax, ay)
        radius, sensing = law.obs[o, 2], law.obs[o, 3]
        if d >= sensing:
            continue
        weight = min(1.0, (sensing - d) / (sensing - radius))
        nx, ny = ax / max(d, 1e-9), ay / max(d, 1e-9)
        tx, ty = -ny, nx
        if tx * gx + ty * gy < 0.0:  # turn towards the side the target is on
            tx, ty = -tx, -ty
        u[0] += weight * (law.swirl * tx + law.push * nx)
        u[1] += weight * (law.swirl * ty + law.push * ny)
    scale = law.bound / max(max(abs(u[0]), abs(u[1])), 1e-9)
    u[0], u[1] = u[0] * scale, u[1] * scale


@njit(cache=True)
def _work(law, n, m):
    return np.zeros(0)  # nothing kept between steps


@njit(cache=True)
def _step(law, work, x, now, u):
    vortex_step(x, law, u)
    return SOLVED


register_law(VortexLaw, work=_work, step=_step)


class Vortex(Controller):
    name = "vortex"
    speed_regime = "saturated"  # the velocity is scaled to the input bound
    spec = ControllerSpec(
        tuning={"swirl": (0.1, 10.0), "push": (0.01, 5.0)},
        colour="#117733",
        dash=(0, (2, 2)),
        family="potential",
        in_study=True,
        batched="any solver",  # batched_law() below
    )

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, SingleIntegrator) and system.n_x == 2

    @classmethod
    def applies_to_obstacles(cls, obstacles, system) -> bool:
        return all(isinstance(ob, Sphere) for ob in obstacles)

    def __init__(self, *, swirl: float = 2.0, push: float = 0.5):
        if not (swirl > 0 and push >= 0):
            raise ValueError(f"vortex: swirl must be > 0 and push >= 0, got {swirl}, {push}")
        self.swirl, self.push = float(swirl), float(push)

    def reset(self, scenario) -> None:
        rows = [[*ob.center, ob.radius, ob.sensing_radius] for ob in scenario.grown_obstacles]
        bound = float(min(np.min(scenario.u_max), np.min(-np.asarray(scenario.u_min))))
        self.law = VortexLaw(self.swirl, self.push, bound, np.asarray(scenario.target, float),
                             np.asarray(rows, dtype=float).reshape(-1, 4))  # fmt: skip

    def batched_law(self, scenario):
        return self.law

    def control(self, t, x):
        u = np.empty(2)
        vortex_step(np.asarray(x, dtype=float), self.law, u)
        return u, StepInfo(QPStatus.NO_QP, mode="closed_form")

    def params(self) -> dict:
        return {"swirl": self.swirl, "push": self.push}
