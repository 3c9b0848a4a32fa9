r"""CLF-CBF-QP with the CLF gradient rotated near the obstacles: a heuristic inspired by Reis,
Aguiar and Tabuada (IEEE L-CSS 2021, arXiv 2003.07819), who rotate the CLF itself (its shape a
controller state) to remove the boundary equilibria the plain CLF-CBF-QP introduces; rotating
only the gradient in the CLF row keeps the QP and carries none of their guarantees.

The plain QP parks where grad V and grad h_k are collinear (the start, the obstacle's centre
and the goal on one line). Rotating grad V in the CLF row by an angle that grows as the state
enters an obstacle's sensing ring makes the CLF ask for motion round the obstacle, so at such
a point the CBF row no longer cancels it:

.. math::

    \theta(x) = \theta_{max} \max_k \operatorname{clip}\!\left(1 - \frac{h_k(x)}{r_{s,k}^2 -
    r_k^2}, 0, 1\right), \qquad (R(\theta)\,\nabla V)^\top u - \delta \le -c V,

with the same cost, CBF rows, box and hand-over as :class:`baselines.clf_cbf_qp.CLFCBFQP`.
The rotation is counter-clockwise (one fixed sense, so symmetric starts go round the same
side), and it acts only inside the sensing rings, where the other controllers see the
obstacle. Inside a ring the row no longer asks V to decrease (docs/baselines.md); the
rotation schedule, linear in h_k over the ring, is our choice.
"""

from __future__ import annotations

import math

import numpy as np

from cdfbench.controllers.base import check_number, move_packed
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.exceptions import ControllerError, ParameterError
from cdfbench.model.systems import SingleIntegrator
from cdfbench.solvers.packed_scene import sphere_arrays

from .cbf_qp_law import rotate_clf_row
from .clf_cbf_qp import CLFCBFQP


class RotatedCLFCBFQP(CLFCBFQP):
    """CLF-CBF-QP with the CLF row's gradient rotated by theta(x) (module docstring).

    Args:
        theta_max: the rotation at an obstacle's boundary [rad], in [0, pi/2]; 0 is the
            plain CLF-CBF-QP.
        the rest: as :class:`~baselines.clf_cbf_qp.CLFCBFQP`.
    """

    name = "clf_cbf_qp_rotated"
    # not in the default grid: its QP has CLF-CBF-QP's shape, whose solver study the grid has
    spec = ControllerSpec(
        tuning={**CLFCBFQP.spec.tuning, "theta_max": (0.05, 1.57)},  # CLF-CBF-QP's, and its angle
        colour="#E69F00", dash=(0, (1, 1)), family="barrier variant", in_study=True,
        in_grid=False, batched="any solver", batched_max_inputs=2,
    )  # fmt: skip

    @classmethod
    def applies_to(cls, system) -> bool:
        return isinstance(system, SingleIntegrator) and system.n_x == 2

    @classmethod
    def applies_to_obstacles(cls, obstacles, system) -> bool:
        return sphere_arrays(obstacles, 2) is not None

    def __init__(self, solver: str, *, theta_max: float = 1.2, **options):
        super().__init__(solver, **options)
        self.theta_max = check_number(self.name, "theta_max", theta_max, strict=False)
        if self.theta_max > math.pi / 2:
            raise ParameterError(f"{self.name}: theta_max must be <= pi/2, got {theta_max}")

    def params(self) -> dict:
        return super().params() | {"theta_max": self.theta_max}

    def reset(self, scenario) -> None:
        spheres = sphere_arrays(scenario.grown_obstacles, 2)
        if not self.applies_to(scenario.system) or spheres is None:
            raise ControllerError(
                f"{self.name} is defined for a planar single integrator among circles"
            )
        centres, r2, rs2 = spheres
        self.rings = np.ascontiguousarray(np.hstack([centres, r2[:, None], rs2[:, None]]))
        super().reset(scenario)

    def follow(self, snapshot) -> None:
        if move_packed(self.rings, snapshot):  # the rings the numpy rows rotate by
            super().follow(snapshot)
        else:
            self.reset(snapshot)

    def law_parameters(self) -> dict:
        return {**super().law_parameters(), "theta": self.theta_max}

    def build_qp(self, t, x):
        problem, relaxable = super().build_qp(t, x)
        rotate_clf_row(x, self.rings, self.theta_max, problem.G)
        return problem, relaxable
