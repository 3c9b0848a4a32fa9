"""Equal tuning budgets: every controller gets the same number of configurations.

Configuration 0 is the controller's defaults; the others are a seeded Latin hypercube
(``scipy.stats.qmc.LatinHypercube``) over the log-scaled ranges of :data:`SEARCH_SPACES`,
which bracket the values the controllers' authors and their published code use
(``docs/study.md``). Every configuration runs on the training scenes; the one chosen has
the fewest collisions, then the shortest mean time with failures charged at the horizon.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
from scipy.stats import qmc

from cdfbench.exceptions import CdfbenchError

# controller -> parameter -> (low, high), sampled log-uniformly
SEARCH_SPACES: dict[str, dict[str, tuple[float, float]]] = {
    "qp_cdf": {"alpha": (0.05, 20.0), "beta": (1e-4, 1e-1)},
    "clf_cbf_qp": {"c": (0.01, 2.0), "gamma": (0.1, 10.0), "p": (1.0, 1000.0)},
    "grad_rho": {"k": (10.0, 20000.0), "alpha": (0.05, 20.0)},
    "cbf_qp_native": {"gamma0": (0.1, 5.0), "gamma1": (0.1, 5.0), "k_v": (0.5, 20.0)},
    "clf_cbf_qp_rotated": {
        "c": (0.01, 2.0),
        "gamma": (0.1, 10.0),
        "p": (1.0, 1000.0),
        "theta_max": (0.05, 1.57),
    },
    "apf": {"k_att": (0.1, 30.0), "k_rep": (1e-3, 10.0), "influence": (0.05, 0.5)},
    "nav_fn": {"kappa": (1.0, 30.0), "gain": (10.0, 1e9)},
    "hocbf": {"gamma1": (0.1, 10.0), "gamma2": (0.1, 10.0), "c": (0.01, 2.0), "p": (1.0, 1000.0)},
    "mpc_cbf": {"gamma": (0.05, 1.0), "q": (1.0, 100.0), "terminal": (10.0, 1000.0)},
    "nominal": {},  # nothing to tune: its one configuration is the LQR
}


def configurations(controller: str, budget: int, seed: int = 0) -> list[dict]:
    """``budget`` parameter sets: ``{}`` (the defaults) first, then a Latin hypercube of
    ``budget - 1`` points of the controller's search space, 4 significant digits (a
    controller with no parameters, the nominal, has its one set)."""
    if controller not in SEARCH_SPACES:
        raise CdfbenchError(
            f"no tuning ranges for controller '{controller}' (known: {sorted(SEARCH_SPACES)})"
        )
    if budget < 1:
        raise CdfbenchError(f"the tuning budget must be at least 1, got {budget}")
    space = SEARCH_SPACES[controller]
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
    space = SEARCH_SPACES.get(controller, {})
    edges = []
    for name, value in params.items():
        lo, hi = space[name]
        u = (math.log(value) - math.log(lo)) / (math.log(hi) - math.log(lo))
        if u < margin or u > 1 - margin:
            edges.append(name)
    return edges
