"""Equal tuning budgets: every controller gets the same number of configurations.

Configuration 0 is the controller's defaults; the others are a seeded Latin hypercube
(``scipy.stats.qmc.LatinHypercube``) over the log-scaled ranges of each controller's
``spec.tuning``, which bracket the values the controllers' authors and their published code use
(``docs/study.md``). Every configuration runs on the training scenes; the one chosen is, of
those tied at the top (the fewest collisions, the highest success, a mean time with failures
charged at the horizon within 1% of the best), the one with the largest median clearance.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pandas as pd
from scipy.stats import qmc

from cdfbench.controllers.registry import CONTROLLERS, spec_of
from cdfbench.exceptions import CdfbenchError

TIME_TOLERANCE = 0.01  # mean charged times within 1% of the best are tied (decision V3)


def search_space(controller: str, system: str | None = None) -> dict[str, tuple[float, float]]:
    """The controller's search ranges on ``system`` (its ``spec.tuning``, and its
    ``spec.system_tuning`` for that system): parameter -> (low, high), sampled
    log-uniformly.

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
    return {**tuning, **spec_of(controller).system_tuning.get(system, {})}


def search_spaces() -> dict[str, dict[str, tuple[float, float]]]:
    """Every registered controller's search ranges, those that declare them."""
    return {n: dict(spec_of(n).tuning) for n in CONTROLLERS if spec_of(n).tuning is not None}


def configurations(
    controller: str, budget: int, seed: int = 0, system: str | None = None
) -> list[dict]:
    """``budget`` parameter sets: ``{}`` (the defaults) first, then a Latin hypercube of
    ``budget - 1`` points of the controller's search space on ``system``, 4 significant
    digits (a controller with no parameters, the nominal, has its one set)."""
    space = search_space(controller, system)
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


def plateau(summary) -> pd.Series:
    """The configurations tied at the top of one controller's training summary (rows:
    config, collisions, success, time_charged): the fewest collisions, then the highest
    success, then a mean charged time within :data:`TIME_TOLERANCE` of the best of those
    (decision V3: a difference the training set cannot tell from noise buys nothing)."""
    if not np.isfinite(summary["time_charged"]).any():
        raise CdfbenchError("no configuration finished a training run")
    safest = summary["collisions"] == summary["collisions"].min()
    best = safest & (summary["success"] == summary.loc[safest, "success"].max())
    fastest = summary.loc[best, "time_charged"].min()
    return best & (summary["time_charged"] <= fastest * (1.0 + TIME_TOLERANCE))


def choose(summary) -> int:
    """The chosen configuration: of the :func:`plateau`, the one with the largest median
    clearance (a tie keeps the margin, not the last hundredth of a second), then the lowest
    index (the defaults win ties)."""
    tied = summary[plateau(summary)]
    ranked = tied.sort_values(["median_clearance", "config"], ascending=[False, True],
                              kind="stable")  # fmt: skip
    return int(ranked.iloc[0]["config"])


def plateau_ranges(summary, controller: str, system=None) -> str:
    """The plateau's width: how many configurations it holds and each tuned parameter's
    range over them (the defaults' value standing for config 0)."""
    import json

    from cdfbench.controllers.registry import controller_class, controller_defaults

    tied = summary[plateau(summary)]
    defaults = controller_defaults(controller_class(controller))
    names = list(search_space(controller, system)) if spec_of(controller).tuning else []
    parts = [f"{len(tied)} of {len(summary)}"]
    for name in names:
        values = [json.loads(p).get(name, defaults.get(name)) for p in tied["params"]]
        values = [float(v) for v in values if isinstance(v, int | float)]
        if values:
            parts.append(f"{name} {min(values):.3g}-{max(values):.3g}")
    return "; ".join(parts)


def at_edge(controller: str, params: dict, margin: float = 0.05, system=None) -> list[str]:
    """The parameters of ``params`` within ``margin`` of a bound of the search range (in
    log scale): a choice there says the range may cut off better values."""
    space = search_space(controller, system) if spec_of(controller).tuning is not None else {}
    edges = []
    for name, value in params.items():
        lo, hi = space[name]
        u = (math.log(value) - math.log(lo)) / (math.log(hi) - math.log(lo))
        if u < margin or u > 1 - margin:
            edges.append(name)
    return edges
