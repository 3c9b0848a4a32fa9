"""The artificial potential field of Khatib (1986): an attractive well plus FIRAS repulsion."""

from __future__ import annotations

from cdfbench.controllers.base import check_number, move_packed
from cdfbench.controllers.spec import ControllerSpec

from .closed_form import ClosedFormController
from .closed_form_laws import APF


class PotentialField(ClosedFormController):
    r"""u = -grad(U_att + U_rep), rescaled to the box (direction kept).

    U_att = k_att/2 d^2 with d = ||x - x_T|| (conic beyond ``conic_radius`` d*:
    k_att d* d - k_att d*^2/2, so the pull stays k_att d* far away), and per obstacle the
    FIRAS term U_rep = k_rep/2 (1/rho - 1/rho_0)^2 where rho = ||x - c|| - r < rho_0.
    With k_att = 1 the attractive field equals the single integrator's LQR (K = I), so
    the potential field is the common nominal plus repulsion.

    Args:
        k_att: attractive gain [1/s].
        k_rep: repulsive gain [units^3/s] (Khatib's eta).
        influence: rho_0, the distance from an obstacle's surface within which it repels
            (default: each obstacle's sensing-ring width r_s - r, the same region in which
            the density's Psi_k and the CBF rows see it).
        conic_radius: d* (default None: quadratic everywhere).
        goal_radius, u_bound: see :class:`~baselines.closed_form.ClosedFormController`.
    """

    name = "apf"
    spec = ControllerSpec(
        tuning={"k_att": (0.1, 30.0), "k_rep": (1e-3, 10.0), "influence": (0.05, 0.5)},
        colour="#56B4E9", dash=(0, (5, 1, 1, 1, 1, 1)), family="potential", in_study=True,
        batched="any solver",
    )  # fmt: skip
    kind = APF

    def __init__(
        self,
        *,
        k_att: float = 1.0,
        k_rep: float = 0.1,
        influence: float | None = None,
        conic_radius: float | None = None,
        goal_radius: float | None = None,
        u_bound: float | None = None,
    ):
        super().__init__(goal_radius=goal_radius, u_bound=u_bound)
        self.k_att = check_number(self.name, "k_att", k_att)
        self.k_rep = check_number(self.name, "k_rep", k_rep, strict=False)
        self.influence = (
            None if influence is None else check_number(self.name, "influence", influence)
        )
        self.conic_radius = (
            None if conic_radius is None else check_number(self.name, "conic_radius", conic_radius)
        )

    def params(self) -> dict:
        return {
            "k_att": self.k_att,
            "k_rep": self.k_rep,
            "influence": "ring width" if self.influence is None else self.influence,
            "conic_radius": "none" if self.conic_radius is None else self.conic_radius,
            "goal_radius": self.goal_radius,
        }

    def follow(self, snapshot) -> None:
        """The obstacles moved: the law reads only their packed rows, moved in place."""
        if not move_packed(self.law.obs, snapshot):
            self.reset(snapshot)

    def law_parameters(self, scenario) -> dict:
        return {"k_att": self.k_att, "conic": self.conic_radius or 0.0, "k_rep": self.k_rep,
                "influence": self.influence or 0.0}  # fmt: skip
