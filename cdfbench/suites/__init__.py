"""Built-in scenario suites by name."""

from cdfbench.suites import dubins, duffing

SUITES = {
    "duffing": duffing.scenarios,
    "dubins": dubins.scenarios,
}


def suite_scenarios(name: str):
    from cdfbench.exceptions import UnknownName

    if name not in SUITES:
        raise UnknownName("suite", name, SUITES)
    return SUITES[name]()


__all__ = ["SUITES", "suite_scenarios"]
