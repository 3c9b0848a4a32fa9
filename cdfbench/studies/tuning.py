"""Equal tuning budgets: every controller gets the same number of configurations, and the
same allowance of edge probes.

Configuration 0 is the controller's defaults; the others are a seeded Latin hypercube
(``scipy.stats.qmc.LatinHypercube``) over the log-scaled ranges of each controller's
``spec.tuning``, which bracket the values the controllers' authors and their published code use
(``docs/study.md``). Every configuration runs on the training scenes; the one chosen is, of
those tied at the top (the fewest collisions, the highest success, a mean time with failures
charged at the horizon within 1% of the best), the one with the largest median clearance,
clearances within 1% of the largest counting as equal (decision V8).

A choice with a parameter at the edge of its range is then probed (decision V7): the same
configuration with that parameter moved inward (:func:`inward`) runs on the training scenes
too, and the choice is made again over all, at most :data:`PROBES` times per controller.
An edge stays when its probe loses by the same rule, which is the training data asking for
it (:func:`why_kept` says how), or when the allowance ran out (the table says so).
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
EDGE_MARGIN = 0.05  # a value within 5% of a bound of its log range is at the edge
PROBE_AT = 0.15  # the inward probe: at 15% of the log range from the near bound (V7)
PROBES = 4  # edge probes each controller may run on top of the budget, the same for all
SEPARABLE_P = 0.05  # a probe's time differs from the choice's below this paired p (V7)
CLEARANCE_TOLERANCE = 0.01  # median clearances within 1% of the plateau's largest tie (V8)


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
    tied = summary["time_charged"] <= fastest * (1.0 + TIME_TOLERANCE)
    if "joined" in summary:  # edge probes the training fields cannot tell apart (V7)
        tied = tied | summary["joined"].astype(bool)
    return best & tied


def widest(tied) -> pd.Series:
    """The rows of ``tied`` whose median clearance is within :data:`CLEARANCE_TOLERANCE` of
    the largest (decision V8: a margin 1e-16 or a twentieth of a per cent wider is no reason
    to keep a parameter at an edge); all of them when no clearance is known (NaN)."""
    clearance = tied["median_clearance"]
    most = clearance.max()
    if np.isnan(most):
        return pd.Series(True, index=tied.index)
    if np.isinf(most):  # no obstacle ever in range: only those as wide
        return clearance == most
    return clearance >= most - CLEARANCE_TOLERANCE * abs(most)


def choose(summary) -> int:
    """The chosen configuration: of the :func:`plateau`, those with the :func:`widest`
    median clearance (a tie keeps the margin, not the last hundredth of a second), then the
    fewest parameters at a range's edge (an ``edges`` column, where there is one: a full tie
    does not ask for an edge, V7), then the lowest index (the defaults win ties)."""
    tied = summary[plateau(summary)]
    tied = tied[widest(tied)]
    keys = [*(["edges"] if "edges" in tied else []), "config"]
    return int(tied.sort_values(keys, kind="stable").iloc[0]["config"])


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


def at_edge(controller: str, params: dict, margin: float = EDGE_MARGIN, system=None) -> list[str]:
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


def inward(controller: str, params: dict, name: str, system=None) -> dict:
    """``params`` with ``name`` moved from the edge of its log range to :data:`PROBE_AT`
    of it from the near bound (4 significant digits, as the configurations)."""
    lo, hi = search_space(controller, system)[name]
    u = (math.log(params[name]) - math.log(lo)) / (math.log(hi) - math.log(lo))
    place = PROBE_AT if u < 0.5 else 1.0 - PROBE_AT
    value = math.exp(math.log(lo) + place * (math.log(hi) - math.log(lo)))
    return {**params, name: float(f"{value:.4g}")}


def time_p(kept_runs, probe_runs) -> float:
    """p of the Wilcoxon signed-rank test (``scipy.stats.wilcoxon``) on the difference of
    mean charged time per training field, kept minus probe: the same starts, the field the
    unit (the start on a one-scene system, the Duffing); 1 when no field differs."""
    from scipy import stats

    unit = "scene" if kept_runs["scene"].nunique() > 1 else "start"
    a = kept_runs.groupby(unit)["time_charged"].mean()
    b = probe_runs.groupby(unit)["time_charged"].mean().reindex(a.index)
    differences = (a - b).to_numpy()
    differences = differences[differences != 0.0]
    if differences.size == 0:
        return 1.0
    return float(stats.wilcoxon(differences).pvalue)


def why_kept(summary, kept: int, probe: int) -> str:
    """How the inward ``probe`` lost to the ``kept`` configuration by :func:`choose`'s rule:
    the first of collisions, success, time (outside the plateau's tolerance) and median
    clearance that decided."""
    rows = summary.set_index("config")
    a, b = rows.loc[kept], rows.loc[probe]
    if b["collisions"] > a["collisions"]:
        return f"{int(b['collisions'] - a['collisions'])} more collisions inward"
    if b["success"] < a["success"]:
        return f"success {b['success'] - a['success']:+.1%} inward"
    on = plateau(summary)
    if not on[summary["config"] == probe].any():
        fastest = summary.loc[on, "time_charged"].min()
        p = b.get("time_p", math.nan)
        paired = f", paired across fields p = {p:.2g}" if p == p else ""
        return f"time {b['time_charged'] / fastest - 1:+.1%} over the plateau's best inward{paired}"
    tied = summary[on]
    if widest(tied)[tied["config"] == probe].any():  # as wide as the choice, within V8
        return ("a full tie inward: the choice kept on fewer parameters at an edge, or as "
                "the earlier configuration")  # fmt: skip
    return f"median clearance {b['median_clearance'] - a['median_clearance']:+.3g} inward"
