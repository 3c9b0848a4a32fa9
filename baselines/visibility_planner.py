"""A global planner as a reference row: the shortest path among the circles, followed as
feedback.

Reactive methods fail in U-traps and corridors; whether a scene could be solved at all is a
planner's question. At every step the law heads, at the input bound, for the node of the
visibility graph (:mod:`cdfbench.model.shortest_paths`: corners of the 32-gons around the
circles grown by ``margin``, and the target) that it sees with the least segment plus
distance to go, which follows the graph's shortest path (decision V6). It knows the whole
scene, so it is a reference, never a finding: its spec family is "planner".

Its time is not the least time: under a box bound a diagonal is sqrt(2) faster than an
axis, and the shortest path is followed at the bound's speed along it. It stalls where no
node is visible: a gap narrower than twice the margin, or a target within the margin of a
circle.
"""

from __future__ import annotations

from cdfbench.controllers.base import check_number
from cdfbench.controllers.spec import ControllerSpec
from cdfbench.model.shortest_paths import VisibilityGraph

from .closed_form import ClosedFormController
from .closed_form_laws import PLANNER


class VisibilityPlanner(ClosedFormController):
    """The visibility-graph planner on the planar single integrator (and so the car and the
    bicycle through their heading laws), among circles.

    Args:
        margin: how far its polygons keep from the grown circles [state units].
        goal_radius, u_bound: see :class:`~baselines.closed_form.ClosedFormController`.
    """

    name = "planner"
    spec = ControllerSpec(
        tuning={}, colour="#999933", dash=(0, (1, 2)), family="planner", in_study=True,
        in_grid=False, batched="any solver",
    )  # fmt: skip
    kind = PLANNER

    @classmethod
    def applies_to(cls, system) -> bool:
        return super().applies_to(system) and system.n_x == 2

    def __init__(
        self,
        *,
        margin: float = 0.05,
        goal_radius: float | None = None,
        u_bound: float | None = None,
    ):
        super().__init__(goal_radius=goal_radius, u_bound=u_bound)
        self.margin = check_number(self.name, "margin", margin, strict=False)

    def params(self) -> dict:
        return {"margin": self.margin, "goal_radius": self.goal_radius}

    def law_parameters(self, scenario) -> dict:
        """The margin, the nodes (x, y) and each node's distance to go."""
        obstacles = scenario.grown_obstacles
        graph = VisibilityGraph([ob.center for ob in obstacles], [ob.radius for ob in obstacles],
                                scenario.target_position, self.margin)  # fmt: skip
        return {"margin": self.margin, "nodes": graph.nodes, "to_go": graph.to_go}
