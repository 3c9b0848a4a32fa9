"""Paired comparisons of two controllers on the same (scene, start) pairs.

The statistics the comparison study reports, each from ``scipy.stats`` where it has one:
success by McNemar's exact test (a binomial test on the discordant pairs), a continuous
metric by the Wilcoxon signed-rank test on the pairs both reached with the Hodges-Lehmann
shift, and intervals by a bootstrap that resamples scenes (clusters), never single runs,
because the runs of one field share its obstacles. Holm's step-down correction is the one
piece written here: scipy has no Holm, and it is five lines (tested on a worked example).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from scipy import stats


def mcnemar_exact(a_success, b_success) -> dict:
    """Paired success of a and b: the discordant counts (a only, b only), the exact
    two-sided p-value, and the difference in success rate."""
    a, b = np.asarray(a_success, dtype=bool), np.asarray(b_success, dtype=bool)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError("a_success and b_success must be paired 1-D arrays")
    a_only, b_only = int(np.sum(a & ~b)), int(np.sum(~a & b))
    discordant = a_only + b_only
    p = stats.binomtest(a_only, discordant, 0.5).pvalue if discordant else 1.0
    return {
        "n": int(a.size),
        "a_only": a_only,
        "b_only": b_only,
        "p": float(p),
        "difference": float(a.mean() - b.mean()) if a.size else float("nan"),
    }


@njit(cache=True)
def _walsh_count(d, s):
    """How many Walsh sums d_i + d_j (i <= j) of the sorted ``d`` are <= s (two pointers)."""
    n, count, j = d.size, 0, d.size - 1
    for i in range(n):
        while j >= i and d[i] + d[j] > s:
            j -= 1
        if j < i:
            break
        count += j - i + 1
    return count


@njit(cache=True)
def _walsh_snap(d, s):
    """The largest Walsh sum <= s of the sorted ``d``."""
    best, j = -np.inf, d.size - 1
    for i in range(d.size):
        while j >= i and d[i] + d[j] > s:
            j -= 1
        if j < i:
            break
        best = max(best, d[i] + d[j])
    return best


@njit(cache=True)
def _walsh_next(d, s):
    """The smallest Walsh sum > s of the sorted ``d`` (there must be one)."""
    best, j = np.inf, d.size - 1
    for i in range(d.size):  # j: the smallest index >= i with d_i + d_j > s
        while j - 1 >= i and d[i] + d[j - 1] > s:
            j -= 1
        if j < i:
            j = i
        if d[i] + d[j] > s:
            best = min(best, d[i] + d[j])
    return best


@njit(cache=True)
def _walsh_kth(d, k, m):
    """The k-th and m-th smallest (1-based, k <= m <= k + 1) Walsh sums of the sorted
    ``d``, exactly: bisection on the value with an O(n) count until at most
    max(n, 64) sums lie in the bracket (lo, hi], which holds both, then those sums are
    listed and sorted (a bracket that floating point cannot split holds one value)."""
    n = d.size
    lo = 2.0 * d[0] - 1.0 - abs(2.0 * d[0])  # below every sum: count 0 < k
    hi = 2.0 * d[-1]  # every sum: count N >= m
    below, upto = 0, n * (n + 1) // 2  # the counts at lo and hi
    while upto - below > max(n, 64):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            return hi, hi
        count = _walsh_count(d, mid)
        if count >= m:
            hi, upto = mid, count
        elif count < k:
            lo, below = mid, count
        else:  # count == k < m: the k-th is the largest sum <= mid, the m-th the next
            hi, upto = mid, count
            return _walsh_snap(d, mid), _walsh_next(d, mid)
    inside = np.empty(upto - below)
    at, first, last = 0, n - 1, n - 1  # for each i: the j >= i with lo < d_i + d_j <= hi
    for i in range(n):
        while last >= i and d[i] + d[last] > hi:
            last -= 1
        if last < i:
            break
        first = min(first, last)
        while first >= i and d[i] + d[first] > lo:
            first -= 1
        for j in range(max(first + 1, i), last + 1):
            inside[at] = d[i] + d[j]
            at += 1
    inside.sort()
    return inside[k - below - 1], inside[m - below - 1]


@njit(cache=True)
def _hodges_lehmann_sorted(d):
    n = d.size
    total = n * (n + 1) // 2
    if total % 2:
        middle = (total + 1) // 2
        return _walsh_kth(d, middle, middle)[0] / 2.0
    a, b = _walsh_kth(d, total // 2, total // 2 + 1)
    return (a + b) / 4.0


def hodges_lehmann(differences) -> float:
    """The Hodges-Lehmann shift of paired differences: the median of the Walsh averages
    (d_i + d_j) / 2, i <= j (the estimate that goes with the signed-rank test). Selected
    in O(n log n) without forming the n(n+1)/2 averages, so a bootstrap can afford it
    (0.1 ms instead of 9 ms at n = 800; equal to the sorted averages' median in the tests)."""
    d = np.sort(np.asarray(differences, dtype=float))
    if d.size == 0:
        return float("nan")
    return float(_hodges_lehmann_sorted(d))


def wilcoxon_paired(a, b) -> dict:
    """Signed-rank test of a - b on the pairs where both are finite, with the
    Hodges-Lehmann shift (a's minus b's). Zero differences are ranked (Pratt's method)
    rather than dropped, as the shift keeps them too (time steps of 0.01 s make ties
    common)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both = np.isfinite(a) & np.isfinite(b)
    d = a[both] - b[both]
    if d.size == 0 or np.all(d == 0):
        return {"pairs": int(d.size), "shift": hodges_lehmann(d), "p": 1.0}
    return {
        "pairs": int(d.size),
        "shift": hodges_lehmann(d),
        "p": signed_rank_p(d),
    }


EXACT_PERMUTATION_MAX = 13  # scipy's: up to 2**13 sign flips, fewer than its 9,999 resamples


def signed_rank_p(d) -> float:
    """``scipy.stats.wilcoxon(d, zero_method="pratt").pvalue``. With ties or zeros and at
    most 13 pairs scipy takes the exact permutation distribution, but evaluates its 2**n
    sign flips one at a time in Python (7 s for 13 pairs on a slow core, and the quick
    study asks hundreds); here the same test is run with the statistic vectorised (0.1 s).
    ``tests/test_paired.py`` checks the two agree."""
    d = np.asarray(d, dtype=float)
    ties = np.unique(np.abs(d)).size < d.size or bool(np.any(d == 0))
    if not ties or d.size > EXACT_PERMUTATION_MAX:
        return float(stats.wilcoxon(d, zero_method="pratt").pvalue)

    def positive_rank_sum(x, axis=-1):
        return stats.wilcoxon(x, zero_method="pratt", method="asymptotic",
                              alternative="greater", axis=axis).statistic  # fmt: skip

    return float(
        stats.permutation_test(
            (d,), positive_rank_sum, permutation_type="samples", vectorized=True,
            n_resamples=9999, alternative="two-sided",
        ).pvalue
    )  # fmt: skip


@njit(cache=True, parallel=True)
def _hodges_lehmann_resamples(picks, starts, sizes, values, out):
    """Hodges-Lehmann of each resample: row r of ``picks`` names clusters, whose values
    are ``values[starts[c]:starts[c] + sizes[c]]``; pooled, sorted, then the shift."""
    for r in prange(picks.shape[0]):
        total = 0
        for j in range(picks.shape[1]):
            total += sizes[picks[r, j]]
        pooled = np.empty(total)
        at = 0
        for j in range(picks.shape[1]):
            c = picks[r, j]
            pooled[at : at + sizes[c]] = values[starts[c] : starts[c] + sizes[c]]
            at += sizes[c]
        pooled.sort()
        out[r] = _hodges_lehmann_sorted(pooled) if total else np.nan


def cluster_bootstrap(clusters, values, statistic, *, n_resamples=2000, seed=0, level=0.95):
    """A percentile interval of ``statistic(values[rows])`` when whole clusters (scenes) are
    resampled with replacement: ``clusters`` labels each row of ``values``. Resampling is
    ``scipy.stats.bootstrap`` over the cluster labels; for :func:`hodges_lehmann` the
    resamples are evaluated together, compiled and in parallel (the study takes hundreds
    of these intervals: 70 s of the default run otherwise), on the same draws."""
    clusters = np.asarray(clusters)
    labels, index = np.unique(clusters, return_inverse=True)
    rows = {label: np.flatnonzero(clusters == label) for label in labels}
    values = np.asarray(values)

    def pooled(sample):
        picked = np.concatenate([rows[labels[int(k)]] for k in sample])
        return statistic(values[picked])

    vectorized = statistic is hodges_lehmann
    if vectorized:
        order = np.argsort(index, kind="stable")
        grouped = np.ascontiguousarray(values[order], dtype=float)
        sizes = np.bincount(index, minlength=labels.size)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])

        def pooled(sample, axis=-1):  # noqa: F811 (the vectorised form of the same)
            picks = np.ascontiguousarray(np.moveaxis(sample, axis, -1).astype(np.int64))
            flat = picks.reshape(-1, picks.shape[-1])
            out = np.empty(flat.shape[0])
            _hodges_lehmann_resamples(flat, starts, sizes, grouped, out)
            return out.reshape(picks.shape[:-1])

    result = stats.bootstrap(
        (np.arange(labels.size),),
        pooled,
        vectorized=vectorized,
        n_resamples=n_resamples,
        confidence_level=level,
        method="percentile",
        random_state=seed,
    )
    ci = result.confidence_interval
    return float(ci.low), float(ci.high)


def cluster_mean_interval(
    clusters, values, *, n_resamples=2000, seed=0, level=0.95, rate: bool = False
):
    """(mean, low, high, standard error) of the pooled mean of ``values`` when clusters
    are resampled: the same bootstrap as :func:`cluster_bootstrap` with ``np.mean``,
    vectorised over the clusters' sums and sizes (the study takes hundreds of these).

    Where the bootstrap has no spread it gives no interval (NaN), except for a ``rate``
    that is 0 or 1 everywhere: there the exact (Clopper-Pearson) interval of 0 or k
    successes in k clusters, each cluster counted once, the conservative bound that
    still respects the clusters (a 0 of 1,000 runs in 50 fields bounds the rate by 7.1%,
    not 0.4%)."""
    clusters, values = np.asarray(clusters), np.asarray(values, dtype=float)
    labels, index = np.unique(clusters, return_inverse=True)
    sums = np.bincount(index, weights=values, minlength=labels.size)
    sizes = np.bincount(index, minlength=labels.size).astype(float)
    mean = float(values.mean()) if values.size else float("nan")
    nan = float("nan")
    if labels.size < 2:
        return mean, nan, nan, nan
    if np.all(values == values.flat[0]):
        if rate and values.flat[0] in (0.0, 1.0):
            k = int(values.flat[0]) * labels.size
            ci = stats.binomtest(k, labels.size).proportion_ci(level, method="exact")
            return mean, float(ci.low), float(ci.high), nan
        return mean, nan, nan, nan

    def pooled(sample, axis=-1):
        k = sample.astype(int)
        return sums[k].sum(axis=axis) / sizes[k].sum(axis=axis)

    result = stats.bootstrap(
        (np.arange(labels.size),),
        pooled,
        vectorized=True,
        n_resamples=n_resamples,
        confidence_level=level,
        method="percentile",
        random_state=seed,
    )
    ci = result.confidence_interval
    return mean, float(ci.low), float(ci.high), float(result.standard_error)


def cluster_signed_rank(clusters, differences) -> float:
    """The signed-rank test across clusters: each cluster's mean paired difference is one
    observation (``scipy.stats.wilcoxon``, zeros ranked as Pratt), so a field counts
    once however many of its starts differ. p = 1 with no nonzero cluster."""
    clusters, d = np.asarray(clusters), np.asarray(differences, dtype=float)
    if d.size == 0:
        return float("nan")
    labels, index = np.unique(clusters, return_inverse=True)
    means = np.bincount(index, weights=d) / np.bincount(index)
    if np.all(means == 0):
        return 1.0
    return _signed_rank(means)


_SIGNED_RANK: dict[tuple, float] = {}  # p by sorted cluster means


def _signed_rank(means: np.ndarray) -> float:
    """The two-sided signed-rank p of ``means``, computed once per set of values (their
    order does not matter, and their negation has the same p: a success difference is
    often minus the collision one). With zeros or ties and at most 13 clusters, the exact
    test over all 2^n sign flips, as scipy's wilcoxon would run it, but through
    ``scipy.stats.permutation_test`` with a vectorised statistic (0.35 s a call the other
    way, and the scene tables make hundreds; decision Y12)."""
    key, flipped = tuple(np.sort(means)), tuple(np.sort(-means))
    for known in (key, flipped):
        if known in _SIGNED_RANK:
            return _SIGNED_RANK[known]
    magnitudes = np.abs(means)
    tied = np.any(magnitudes == 0) or np.unique(magnitudes).size < magnitudes.size
    if tied and means.size <= 13:
        ranks = stats.rankdata(magnitudes)  # Pratt: zeros take ranks and add nothing

        def positive_ranks(x, axis=-1):  # the signed-rank statistic of sign-flipped x
            return np.sum(np.where(np.moveaxis(x, axis, -1) > 0, ranks, 0.0), axis=-1)

        p = float(stats.permutation_test((means,), positive_ranks, permutation_type="samples",
                                         vectorized=True, n_resamples=np.inf).pvalue)  # fmt: skip
    else:  # scipy's choice: exact without ties, the normal approximation beyond 13
        p = float(stats.wilcoxon(means, zero_method="pratt").pvalue)
    _SIGNED_RANK[key] = p
    return p


def minimum_detectable_difference(standard_error: float, alpha=0.05, power=0.8) -> float:
    """The smallest true difference a two-sided level-``alpha`` Wald-type test of an
    estimate with ``standard_error`` detects with probability ``power``:
    (z_{1-alpha/2} + z_{power}) * SE (2.80 SE at 0.05 and 0.8)."""
    return float((stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)) * standard_error)


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error), in the input's order."""
    p = np.asarray(pvalues, dtype=float)
    order = np.argsort(p)
    m = p.size
    adjusted = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out
