"""The navigation function of Rimon and Koditschek (1992) for sphere worlds."""

from __future__ import annotations

import numpy as np

from cdfbench.controllers.base import check_number
from cdfbench.controllers.spec import ControllerSpec

from .closed_form import ClosedFormController
from .closed_form_laws import NAVIGATION


def workspace_ball(scenario, margin: float) -> tuple[np.ndarray, float]:
    """The sphere world's outer boundary: the ball around the box that holds the target,
    the starts and every obstacle's sensing region (plane coordinates), its radius the
    box's half-diagonal plus ``margin``. A basin map's region (that box grown by 1 on each
    side) lies inside it when margin >= sqrt(2) (the default 1.5); outside it phi is not
    defined and the law returns u = 0."""
    points = [np.asarray(scenario.target, float)]
    points += [np.asarray(x0, float) for x0 in scenario.initial_states]
    for ob in scenario.grown_obstacles:
        points += [ob.center - ob.sensing_radius, ob.center + ob.sensing_radius]
    points = np.array(points)
    lo, hi = points.min(axis=0), points.max(axis=0)
    return 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo) + margin)


class NavigationFunction(ClosedFormController):
    r"""u = -K grad phi, phi = gamma_d / (gamma_d^kappa + beta)^(1/kappa), rescaled to the box.

    gamma_d = ||q - q_d||^2 and beta = beta_0 prod_k beta_k with beta_0 = R_0^2 - ||q - q_0||^2
    (the workspace ball, :func:`workspace_ball`) and beta_k = ||q - c_k||^2 - r_k^2 (every
    obstacle, known globally). phi is evaluated in workspace units (q / R_0), where Rimon and
    Koditschek's bound on kappa is stated; phi is a navigation function only for kappa above
    a scene-dependent bound, and the report shows where the kappa in use is below it
    (spurious minima). The construction assumes disjoint obstacles inside the workspace;
    overlapping circles of the random fields make beta's zero set their union's boundary.

    Args:
        kappa: the exponent (>= 1).
        gain: K [units^2/s]: phi is dimensionless and its gradient is in 1/units.
        workspace_margin: added to the workspace radius (units).
        goal_radius, u_bound: see :class:`~baselines.closed_form.ClosedFormController`.
    """

    name = "nav_fn"
    spec = ControllerSpec(
        tuning={"kappa": (1.0, 30.0), "gain": (10.0, 1e9)},
        colour="#B8A000",  # Okabe-Ito yellow darkened: legible on white
        dash=(0, (3, 1, 1, 1)), family="potential", in_study=True, batched="any solver",
    )  # fmt: skip
    kind = NAVIGATION

    def __init__(
        self,
        *,
        kappa: float = 4.0,
        gain: float = 1e4,
        workspace_margin: float = 1.5,
        goal_radius: float | None = None,
        u_bound: float | None = None,
    ):
        super().__init__(goal_radius=goal_radius, u_bound=u_bound)
        self.kappa = check_number(self.name, "kappa", kappa, low=1.0, strict=False)
        self.gain = check_number(self.name, "gain", gain)
        self.workspace_margin = check_number(self.name, "workspace_margin", workspace_margin)

    def params(self) -> dict:
        return {
            "kappa": self.kappa,
            "gain": self.gain,
            "workspace_margin": self.workspace_margin,
            "goal_radius": self.goal_radius,
        }

    def law_parameters(self, scenario) -> dict:
        self.q0, self.R0 = workspace_ball(scenario, self.workspace_margin)
        return {"kappa": self.kappa, "gain": self.gain, "r0": self.R0, "q0": self.q0}
