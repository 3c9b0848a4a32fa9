"""Summary statistics of the report: rate intervals and the shifted geometric mean."""

from __future__ import annotations

import math

import numpy as np


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a rate (sane at 0% and 100%, unlike the normal one), from
    :func:`scipy.stats.binomtest`; (nan, nan) for no runs."""
    if n == 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def shifted_geometric_mean(values, shift: float = 10.0) -> float:
    """exp(mean(log(v + s))) - s, as qpbenchmark computes it (s in the unit of v)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return math.nan
    return float(np.exp(np.mean(np.log(v + shift))) - shift)
