"""A vortex field (De Luca and Oriolo, 1994): straight at the target, and inside an
obstacle's sensing ring turned along the circle, towards the side the target is on.

The extension example of ``docs/extending.md``: the whole controller, its study ranges, its
line in the figures and its family are this module; the package's entry point registers
it. It runs one start at a time (the batched path has no law for it: ``spec.batched`` None).
"""

from __future__ import annotations

import numpy as np

from cdfbench import Controller, ControllerSpec, QPStatus, StepInfo
from cdfbench.model.obstacles import Sphere
from cdfbench.model.systems import SingleIntegrator


class Vortex(Controller):
    name = "vortex"
    speed_regime = "saturated"  # the velocity is scaled to the input bound
    spec = ControllerSpec(
        tuning={"swirl": (0.1, 10.0), "push": (0.01, 5.0)},
        colour="#117733",
        dash=(0, (2, 2)),
        family="potential",
        in_study=True,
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
        self.target = np.asarray(scenario.target, float)
        self.obstacles = [(ob.center, ob.radius, ob.sensing_radius)
                          for ob in scenario.grown_obstacles]  # fmt: skip
        self.bound = float(min(np.min(scenario.u_max), np.min(-np.asarray(scenario.u_min))))

    def control(self, t, x):
        to_goal = self.target - x
        u = to_goal / max(np.linalg.norm(to_goal), 1e-9)
        for centre, radius, sensing in self.obstacles:
            away = x - centre
            d = np.linalg.norm(away)
            if d >= sensing:
                continue
            weight = min(1.0, (sensing - d) / (sensing - radius))
            normal = away / max(d, 1e-9)
            tangent = np.array([-normal[1], normal[0]])
            if tangent @ to_goal < 0:
                tangent = -tangent
            u = u + weight * (self.swirl * tangent + self.push * normal)
        u = self.bound * u / max(np.max(np.abs(u)), 1e-9)
        return u, StepInfo(QPStatus.NO_QP, mode="closed_form")

    def params(self) -> dict:
        return {"swirl": self.swirl, "push": self.push}
