"""Built-in scenario suites by name: each is a function seed -> list of Scenarios."""

from cdfbench.bench.suites import (
    dubins,
    duffing,
    dynamic_classes,
    random_obstacles,
    random_spheres,
    scene_classes,
)
from cdfbench.exceptions import UnknownName

SUITES = {
    "duffing": duffing.scenarios,
    "dubins": dubins.scenarios,
    "random_obstacles": random_obstacles.random_scenarios,
    "random_spheres": random_spheres.random_spheres,
    "head_on": scene_classes.head_on,
    "head_on_axis": scene_classes.head_on_axis,  # the symmetry-set probe (decision V2)
    "u_trap": scene_classes.u_trap,
    "u_trap_towards": scene_classes.u_trap_towards,
    "corridor": scene_classes.corridor,
    "poisson_forest": scene_classes.poisson_forest,
    "crossing": dynamic_classes.crossing,  # moving obstacles (issue 33)
    "oncoming": dynamic_classes.oncoming,
    "crowd": dynamic_classes.crowd,
}
# the others ignore the seed: they run once, at seed 0
SEEDED = {
    "random_obstacles",
    "random_spheres",
    "head_on",
    "head_on_axis",
    "u_trap",
    "u_trap_towards",
    "corridor",
    "poisson_forest",
    "crossing",
    "oncoming",
    "crowd",
}


def suite_scenarios(name: str, seed: int = 0, **options):
    if name not in SUITES:
        raise UnknownName("suite", name, SUITES)
    return SUITES[name](seed, **options) if name in SEEDED else SUITES[name]()


__all__ = ["SEEDED", "SUITES", "suite_scenarios"]
