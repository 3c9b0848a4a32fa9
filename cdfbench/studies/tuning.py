"""Equal tuning budgets: every controller gets the same number of configurations.

Configuration 0 is the controller's defaults; the others are a seeded Latin hypercube
(``scipy.stats.qmc.LatinHypercube``) over the log-scaled ranges of each controller's
``spec.tuning``, which bracket the values the controllers' authors and their published code use
(``docs/study.md``). Every configuration runs on the training scenes; the one chosen has
the fewest collisions, then the shortest mean time with failures charged at the horizon.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
from scipy.stats import qmc

from cdfbench.controllers.registry import CONTROLLERS, spec_of
from cdfbench.exceptions import CdfbenchError


def search_space(controller: str) -> dict[str, tuple[float, float]]:
    """The controller's search ranges (its ``spec.tuning``): parameter -> (low, high),
    sampled log-uniformly.

    Raises:
        CdfbenchError: the controller declares none.
    """
    tuning = spec_of(controller).tuning
    if tuning is None:
        known = [n for n in CONTROLLERS if spec_of(n).tuning is not None]
        raise CdfbenchError(
            f"no tuning ranges for controller '{controller}' (its spec.tuning; known: "
            f"{sorted(known)})"
        )
    return dict(tuning)


def search_spaces() -> dict[str, dict[str, tuple[float, float]]]:
    """Every registered controller's search ranges, those that declare them."""
    return {n: dict(spec_of(n).tuning) for n in CONTROLLERS if spec_of(n).tuning is not None}


def configurations(controller: str, budget: int, seed: int = 0) -> list[dict]:
    """``budget`` parameter sets: ``{}`` (the defaults) first, then a Latin hypercube of
    ``budget - 1`` points of the controller's search space, 4 significant digits (a
    controller with no parameters, the nominal, has its one set)."""
    space = search_space(controller)
    if budget < 1:
        raise CdfbenchError(f"the tuning budget must be at least 1, got {budget}")
    names = list(space)
    configs: list[dict] = [{}]
    if budget > 1 and names:
        # one stream per controller, from its name: adding a controller leaves the others'
        # draws unchanged (an index into the sorted names shifted them)
        stream = [seed, zlib.crc32(controller.encode())]
        unit = qmc.LatinHypercube(d=len(names), seed=np.random.default_rng(stream))
        points = unit.random(budget - 1)
        lows = np.log([space[p][0] for p in names])
        highs = np.log([space[p][1] for p in names])
        for point in np.exp(lows + points * (highs - lows)):
            configs.append({p: float(f"{v:.4g}") for p, v in zip(names, point)})
    return configs


def choose(summary) -> int:
    """The chosen configuration of one controller's training summary (rows: config,
    collisions, time_charged): fewest collisions, then the shortest mean charged time,
    then the lowest index (the defaults win ties)."""
    ranked = summary.sort_values(["collisions", "time_charged", "config"], kind="stable")
    best = ranked.iloc[0]
    if not math.isfinite(best["time_charged"]):
        raise CdfbenchError("no configuration finished a training run")
    return int(best["config"])


def at_edge(controller: str, params: dict, margin: float = 0.05) -> list[str]:
    """The parameters of ``params`` within ``margin`` of a bound of the search range (in
    log scale): a choice there says the range may cut off better values."""
    space = spec_of(controller).tuning or {}
    edges = []
    for name, value in params.items():
        lo, hi = space[name]
        u = (math.log(value) - math.log(lo)) / (math.log(hi) - math.log(lo))
        if u < margin or u > 1 - margin:
            edges.append(name)
    return edges
