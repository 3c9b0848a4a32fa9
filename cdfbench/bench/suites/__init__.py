"""Built-in scenario suites by name: each is a function seed -> list of Scenarios."""

from cdfbench.bench.suites import dubins, duffing, random_obstacles
from cdfbench.exceptions import UnknownName

SUITES = {
    "duffing": duffing.scenarios,
    "dubins": dubins.scenarios,
    "random_obstacles": random_obstacles.scenarios,
}
SEEDED = {"random_obstacles"}  # the others ignore the seed: they run once, at seed 0


def suite_scenarios(name: str, seed: int = 0, **options):
    if name not in SUITES:
        raise UnknownName("suite", name, SUITES)
    return SUITES[name](seed, **options) if name in SEEDED else SUITES[name]()


__all__ = ["SEEDED", "SUITES", "suite_scenarios"]
