"""The study's declared primary analysis: the field (scene) is the unit of inference.

The starts of one field share its obstacles, so their outcomes are not independent: a
difference that four fields carry is evidence from four clusters, however many starts they
hold. Each comparison is therefore made on the fields' paired mean differences d_f (the
mean over the field's starts of a's outcome minus b's):

- the test is the sign-flip permutation test of sum_f d_f (``scipy.stats.permutation_test``),
  exact over every sign pattern of the fields that differ when there are at most
  ``EXACT_FIELDS`` of them (a field with d_f = 0 adds 0 under every flip), Monte Carlo
  beyond;
- the interval is that test inverted: every shift mu at which the sign-flip test of
  d_f - mu over all fields keeps p > 0.05. It stays honest with few informative fields,
  where a bootstrap over fields cannot (no resample of four fields that all favour b can
  come out in a's favour, so its upper bound sits below 0 however weak the evidence);
- beside it, how many fields differ and which way.

``docs/study.md`` (primary analysis) declares this design; decisions E1-E2 give the reasons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

EXACT_FIELDS = 16  # up to 2**16 sign patterns are enumerated; Monte Carlo beyond
RESAMPLES = 9999  # Monte Carlo sign patterns (scipy's default)
LEVEL = 0.95
BISECTIONS = 40  # halvings of the bracket of each bound: 1e-12 of a rate difference


@dataclass(frozen=True)
class FieldComparison:
    """a against b over the fields. ``difference``: the mean of the fields' mean paired
    differences (the pooled difference when every field has the same number of starts);
    [low, high]: the inverted sign-flip interval; ``p``: the two-sided sign-flip p-value
    (``exact``: enumerated); ``fields``: how many; ``favour_a`` / ``favour_b``: the fields
    whose mean difference is > 0 / < 0."""

    difference: float
    low: float
    high: float
    p: float
    exact: bool
    fields: int
    favour_a: int
    favour_b: int

    @property
    def differing(self) -> int:
        return self.favour_a + self.favour_b


def field_means(clusters, differences) -> np.ndarray:
    """The mean of ``differences`` per cluster label (in the labels' sorted order)."""
    clusters, d = np.asarray(clusters), np.asarray(differences, dtype=float)
    _, index = np.unique(clusters, return_inverse=True)
    return np.bincount(index, weights=d) / np.bincount(index)


def _sum(x, axis=-1):
    return np.sum(x, axis=axis)


def sign_flip_p(means, *, seed: int = 0) -> tuple[float, bool]:
    """Two-sided p of the sign-flip test of sum(means) = 0, and whether it was exact.
    Only the nonzero means take part (a zero is the same under either sign). Exact:
    ``scipy.stats.permutation_test``; Monte Carlo: :class:`SignFlipNull` at mu = 0, the
    null the interval inverts (scipy's takes 3 s for 600 fields, the study asks hundreds)."""
    nonzero = np.asarray(means, dtype=float)
    nonzero = nonzero[nonzero != 0.0]
    if nonzero.size < 2:  # scipy needs two; one sign flip gives p = 2 * 1/2
        return 1.0, True
    if nonzero.size > EXACT_FIELDS:
        return SignFlipNull(nonzero, seed).p(0.0), False
    result = stats.permutation_test(
        (nonzero,),
        _sum,
        permutation_type="samples",
        vectorized=True,
        n_resamples=np.inf,
        alternative="two-sided",
    )
    return float(result.pvalue), True


class SignFlipNull:
    """The null distribution of T(mu) = sum_f s_f (m_f - mu) over random signs s_f, and
    the two-sided p(mu) of the observed sum_f (m_f - mu), scipy's definition (twice the
    smaller one-sided p; ties within 100 eps of the observed; in Monte Carlo the observed
    counted among the draws).

    The k nonzero means take every sign pattern (k <= ``EXACT_FIELDS``) or ``RESAMPLES``
    seeded ones, assigned to the means in sorted order (so the labels of the fields do not
    matter); the z zero means enter exactly: they add -mu (2B - z) with B ~ Binomial(z, 1/2).
    At mu = 0 this is the test :func:`sign_flip_p` reports, so the interval holds 0 exactly
    when that test does not reject. p(mu) is unimodal in mu (each one-sided p is monotone),
    so the accepted set is an interval and bisection finds its edges."""

    def __init__(self, means: np.ndarray, seed: int):
        means = np.asarray(means, dtype=float)
        nonzero = np.sort(means[means != 0.0])
        k, self.z, self.n = nonzero.size, int(np.sum(means == 0.0)), means.size
        self.exact = k <= EXACT_FIELDS
        if self.exact:
            patterns = (np.arange(2**k)[:, None] >> np.arange(k)) & 1
        else:
            rng = np.random.default_rng(seed)
            patterns = rng.integers(0, 2, size=(RESAMPLES, k), dtype=np.int8)
        signs = (1 - 2 * patterns).astype(np.int8)
        b = np.arange(self.z + 1)
        w = stats.binom.pmf(b, self.z, 0.5)
        b, w = b[w > 1e-18], w[w > 1e-18]  # the tails past 1e-18 change no p printed
        self.a = (signs @ nonzero)[:, None]  # sum of s_f m_f over the nonzero fields
        # sum of every s_f: the nonzero fields' and 2B - z of the zero fields'
        self.t = signs.sum(axis=1, dtype=np.int64)[:, None] + (2 * b - self.z)[None, :]
        self.w = w  # P(B = b)
        self.patterns = signs.shape[0]
        self.total = float(nonzero.sum())

    def p(self, mu: float) -> float:
        observed = self.total - self.n * mu
        null = self.a - mu * self.t
        gamma = 100 * np.finfo(float).eps * abs(observed)
        less = float(np.count_nonzero(null <= observed + gamma, axis=0) @ self.w)
        greater = float(np.count_nonzero(null >= observed - gamma, axis=0) @ self.w)
        if self.exact:
            one_sided = min(less, greater) / self.patterns
        else:
            one_sided = (min(less, greater) + 1.0) / (self.patterns + 1.0)
        return min(1.0, 2.0 * one_sided)


def sign_flip_interval(means, *, bounds=(-1.0, 1.0), level=LEVEL, seed=0):
    """The shifts mu the sign-flip test does not reject at 1 - ``level``: (low, high),
    each found by bisection between the estimate (p = 1 there) and the parameter's bound
    (``bounds``: a difference of two rates lies in [-1, 1]); a bound the test never
    rejects towards is returned as the parameter's bound itself."""
    means = np.asarray(means, dtype=float)
    if means.size < 2:
        return math.nan, math.nan
    null = SignFlipNull(means, seed)
    alpha = 1.0 - level
    estimate = float(means.mean())

    def edge(outer: float) -> float:
        if null.p(outer) > alpha:
            return outer
        inside, outside = estimate, outer  # p(inside) > alpha >= p(outside)
        for _ in range(BISECTIONS):
            middle = 0.5 * (inside + outside)
            if null.p(middle) > alpha:
                inside = middle
            else:
                outside = middle
        return inside

    return edge(bounds[0]), edge(bounds[1])


def compare_fields(clusters, a, b, *, bounds=(-1.0, 1.0), seed: int = 0) -> FieldComparison:
    """The primary comparison of paired outcomes ``a`` and ``b`` (one per run; e.g. success
    as 0/1) whose runs belong to ``clusters``."""
    means = field_means(clusters, np.asarray(a, dtype=float) - np.asarray(b, dtype=float))
    if means.size == 0:
        nan = math.nan
        return FieldComparison(nan, nan, nan, nan, True, 0, 0, 0)
    p, exact = sign_flip_p(means, seed=seed)
    low = high = math.nan  # no field differs: no interval (every shift fits no variation)
    if np.any(means != 0.0):
        low, high = sign_flip_interval(means, bounds=bounds, seed=seed)
    return FieldComparison(
        difference=float(means.mean()),
        low=low,
        high=high,
        p=p,
        exact=exact,
        fields=int(means.size),
        favour_a=int(np.sum(means > 0)),
        favour_b=int(np.sum(means < 0)),
    )
