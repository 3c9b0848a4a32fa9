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


def hodges_lehmann(differences) -> float:
    """The Hodges-Lehmann shift of paired differences: the median of the Walsh averages
    (d_i + d_j) / 2, i <= j (the estimate that goes with the signed-rank test)."""
    d = np.asarray(differences, dtype=float)
    if d.size == 0:
        return float("nan")
    i, j = np.triu_indices(d.size)
    return float(np.median((d[i] + d[j]) / 2.0))


def wilcoxon_paired(a, b) -> dict:
    """Signed-rank test of a - b on the pairs where both are finite, with the
    Hodges-Lehmann shift (a's minus b's)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both = np.isfinite(a) & np.isfinite(b)
    d = a[both] - b[both]
    if d.size == 0 or np.all(d == 0):
        return {"pairs": int(d.size), "shift": hodges_lehmann(d), "p": 1.0}
    return {
        "pairs": int(d.size),
        "shift": hodges_lehmann(d),
        "p": float(stats.wilcoxon(d).pvalue),
    }


def cluster_bootstrap(clusters, values, statistic, *, n_resamples=2000, seed=0, level=0.95):
    """A percentile interval of ``statistic(values[rows])`` when whole clusters (scenes) are
    resampled with replacement: ``clusters`` labels each row of ``values``. Resampling is
    ``scipy.stats.bootstrap`` over the cluster labels."""
    clusters = np.asarray(clusters)
    labels = np.unique(clusters)
    rows = {label: np.flatnonzero(clusters == label) for label in labels}
    values = np.asarray(values)

    def pooled(sample):
        picked = np.concatenate([rows[labels[int(k)]] for k in sample])
        return statistic(values[picked])

    result = stats.bootstrap(
        (np.arange(labels.size),),
        pooled,
        vectorized=False,
        n_resamples=n_resamples,
        confidence_level=level,
        method="percentile",
        random_state=seed,
    )
    ci = result.confidence_interval
    return float(ci.low), float(ci.high)


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error), in the input's order."""
    p = np.asarray(pvalues, dtype=float)
    order = np.argsort(p)
    m = p.size
    adjusted = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out
