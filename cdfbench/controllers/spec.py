"""What the harness, the studies and the report know of a controller, kept beside its class.

Each controller class carries one :class:`ControllerSpec` (``Controller.spec``); the tables
that used to be keyed by controller name in five modules (the tuning ranges, the figure
styles, the batched laws, the study's controllers, the default grid and basin maps) are
read from it, so a new controller, a plugin's included, is one module (docs/extending.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

FAMILIES = ("density", "barrier", "barrier variant", "potential", "reference", "planner",
            "other")  # fmt: skip
BATCHED = (None, "any solver", "own solver")


@dataclass(frozen=True)
class ControllerSpec:
    """A controller's place in the benchmark.

    Attributes:
        tuning: parameter -> (low, high), the study's log-uniform search ranges, which
            bracket the values the method's authors use (``docs/study.md``); ``{}``: nothing
            to tune; None: the study cannot tune it (``--no-tune`` still runs it).
        system_tuning: system name -> more ranges on that system (QP-CDF's gamma_c on the
            double integrator: a parameter the others do not read); the other systems'
            configurations stay as they are.
        colour, dash: its line in every figure (matplotlib colour and dash); None: the
            next spare pair (``report.plots.controller_style``).
        family: "density", "barrier" (the safety filters a system's headline compares
            QP-CDF with, the first present in registry order), "barrier variant",
            "potential", "reference" (ignores the obstacles: a reference row, never a
            finding), "planner" (knows the whole scene: a reference row, never a finding,
            never a leader) or "other".
        in_study: among the study's default controllers.
        study_systems: the systems it runs on in the default study (None: every one it
            applies to; ``--controllers`` runs it wherever it applies).
        in_grid: among the default grid's controllers (``--controllers`` still runs it).
        batched: how the batched compiled path runs it: "any solver" (its compiled law
            serves whatever solver is asked), "own solver" (only with its own exact solver),
            None (one start at a time). The law itself is in ``sim/batch.py`` (issue 27).
        batched_max_inputs: the batched law's largest planar input count (None: any).
        basin_points: grid points per axis of the default report's basin maps.
        time_term_of: the controller this one is with the obstacles' time derivative in its
            rows (issue 33): it runs with that one's tuned parameters, so in a moving scene
            the two differ by the term alone, and the dynamic tables pair them.
    """

    tuning: Mapping[str, tuple[float, float]] | None = None
    system_tuning: Mapping[str, Mapping[str, tuple[float, float]]] = field(default_factory=dict)
    colour: str | None = None
    dash: object = "-"
    family: str = "other"
    in_study: bool = False
    study_systems: tuple[str, ...] | None = None
    in_grid: bool = True
    batched: str | None = None
    batched_max_inputs: int | None = None
    basin_points: int = 30
    time_term_of: str | None = None

    def __post_init__(self):
        if self.tuning is not None:  # read-only: one spec is shared by every run
            object.__setattr__(self, "tuning", MappingProxyType(dict(self.tuning)))
        frozen = {k: MappingProxyType(dict(v)) for k, v in dict(self.system_tuning).items()}
        object.__setattr__(self, "system_tuning", MappingProxyType(frozen))

    def problems(self, parameters) -> list[str]:
        """What is wrong with this spec for a controller with keyword ``parameters``."""
        found = []
        if self.family not in FAMILIES:
            found.append(f"spec.family must be one of {FAMILIES}, got {self.family!r}")
        if self.batched not in BATCHED:
            found.append(f"spec.batched must be one of {BATCHED}, got {self.batched!r}")
        if not (isinstance(self.basin_points, int) and self.basin_points >= 2):
            found.append(f"spec.basin_points must be an integer >= 2, got {self.basin_points!r}")
        extra = [r for ranges in self.system_tuning.values() for r in ranges.items()]
        if extra and self.tuning is None:
            found.append("spec.system_tuning needs spec.tuning (the ranges on every system)")
        for name, bounds in [*(self.tuning or {}).items(), *extra]:
            if name not in parameters:
                found.append(f"spec.tuning names '{name}', which is not a keyword parameter")
                continue
            pair = isinstance(bounds, tuple | list) and len(bounds) == 2
            numbers = pair and all(isinstance(b, int | float) for b in bounds)
            if not (numbers and 0 < bounds[0] < bounds[1] < math.inf):
                found.append(
                    f"spec.tuning['{name}'] must be (low, high) with 0 < low < high "
                    f"(sampled log-uniformly), got {bounds!r}"
                )
        if self.colour is not None:
            from matplotlib.colors import is_color_like

            if not is_color_like(self.colour):
                found.append(f"spec.colour {self.colour!r} is not a matplotlib colour")
        return found
