"""The paired statistics against scipy.stats and worked examples, on fixed data."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from cdfbench.report.paired import (
    cluster_bootstrap,
    cluster_mean_interval,
    cluster_signed_rank,
    hodges_lehmann,
    holm,
    mcnemar_exact,
    minimum_detectable_difference,
    wilcoxon_paired,
)


def test_mcnemar_counts_the_discordant_pairs_and_tests_them_exactly():
    a = np.array([1, 1, 1, 1, 1, 1, 1, 0, 0, 1], dtype=bool)
    b = np.array([1, 0, 0, 0, 0, 0, 1, 1, 0, 1], dtype=bool)
    result = mcnemar_exact(a, b)
    assert (result["a_only"], result["b_only"]) == (5, 1)
    assert result["p"] == pytest.approx(stats.binomtest(5, 6, 0.5).pvalue)
    assert result["p"] == pytest.approx(0.21875)  # 2 * (1 + 6) / 64
    assert result["difference"] == pytest.approx(0.8 - 0.4)
    assert mcnemar_exact(a, a)["p"] == 1.0
    with pytest.raises(ValueError):
        mcnemar_exact(a, b[:5])


def test_hodges_lehmann_is_the_median_of_the_walsh_averages():
    d = np.array([1.0, 2.0, 4.0])
    # Walsh averages: 1, 1.5, 2.5, 2, 3, 4 -> median 2.25
    assert hodges_lehmann(d) == pytest.approx(2.25)
    assert np.isnan(hodges_lehmann([]))


@pytest.mark.parametrize("n", [2, 5, 9, 11, 14, 30])
def test_signed_rank_p_is_scipys_wilcoxon_with_ties_and_zeros(n):
    """The vectorised exact permutation test is scipy's own, to the last digits; beyond 13
    pairs, or without ties, scipy is called directly."""
    from cdfbench.report.paired import signed_rank_p

    rng = np.random.default_rng(n)
    rounded = np.round(rng.normal(size=n), 1)
    with_zero = np.r_[0.0, np.round(rng.normal(size=n - 1), 1)]
    mostly_zero = np.r_[0.3, -0.3, 0.3, np.zeros(n - 3)] if n > 3 else np.array([0.2, 0.0])
    for d in (rounded, with_zero, rng.normal(size=n), mostly_zero):
        expected = stats.wilcoxon(d, zero_method="pratt").pvalue
        assert signed_rank_p(d) == pytest.approx(expected, rel=1e-12, abs=1e-15), d
    if n == 14:  # and at the largest size scipy permutes exactly (seconds there, in scipy)
        d = np.r_[0.0, 0.5, np.round(rng.normal(size=11), 1)]
        assert signed_rank_p(d) == pytest.approx(stats.wilcoxon(d, zero_method="pratt").pvalue)


def test_wilcoxon_uses_the_pairs_both_have_and_scipys_test():
    a = np.array([10.0, 12.0, np.nan, 9.0, 15.0, 11.0, 13.5])
    b = np.array([9.0, 12.5, 8.0, 7.0, 11.0, np.nan, 12.0])
    result = wilcoxon_paired(a, b)
    d = np.array([1.0, -0.5, 2.0, 4.0, 1.5])
    assert result["pairs"] == 5
    assert result["p"] == pytest.approx(stats.wilcoxon(d, zero_method="pratt").pvalue)
    assert result["shift"] == pytest.approx(hodges_lehmann(d))
    assert wilcoxon_paired(a, a)["p"] == 1.0


def test_cluster_bootstrap_resamples_scenes_not_runs():
    """Two scenes, all successes in one and none in the other: a run bootstrap would give a
    narrow interval around 0.5; resampling the two scenes gives 0 to 1."""
    clusters = np.repeat([0, 1], 50)
    success = np.concatenate([np.ones(50), np.zeros(50)])
    lo, hi = cluster_bootstrap(clusters, success, np.mean, n_resamples=999, seed=1)
    assert lo == 0.0 and hi == 1.0
    runs = stats.bootstrap((success,), np.mean, n_resamples=999, random_state=1,
                           method="percentile").confidence_interval  # fmt: skip
    assert runs.high - runs.low < 0.3
    again = cluster_bootstrap(clusters, success, np.mean, n_resamples=999, seed=1)
    assert again == (lo, hi)  # seeded: the same tables on a rerun


def test_holm_step_down_on_a_worked_example():
    p = np.array([0.01, 0.04, 0.03, 0.005])
    # sorted 0.005, 0.01, 0.03, 0.04 -> x4, x3, x2, x1 = 0.02, 0.03, 0.06, 0.04 -> monotone
    assert holm(p) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # 2 x 0.5, then monotone, capped


def walsh_median(d):
    """The definition: the median of the n(n+1)/2 Walsh averages, formed one by one."""
    d = np.asarray(d, dtype=float)
    i, j = np.triu_indices(d.size)
    return float(np.median((d[i] + d[j]) / 2.0))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 50, 301])
def test_fast_hodges_lehmann_equals_the_walsh_median(n):
    rng = np.random.default_rng(n)
    for d in (rng.normal(size=n), rng.integers(-3, 4, size=n).astype(float), np.full(n, 2.5)):
        assert hodges_lehmann(d) == pytest.approx(walsh_median(d), rel=1e-12, abs=1e-12)


def test_fast_hodges_lehmann_is_exact_on_ties_and_both_parities():
    """The selection lists the sums of a narrowed bracket; with ties a bisection point can
    hold exactly k sums below it: every case equals the definition to the bit."""
    rng = np.random.default_rng(11)
    for _ in range(300):
        n = int(rng.integers(1, 160))
        d = np.round(rng.normal(size=n), int(rng.integers(0, 3)))
        assert hodges_lehmann(d) == walsh_median(d)


def test_cluster_mean_interval_is_the_cluster_bootstrap_of_the_mean():
    rng = np.random.default_rng(3)
    clusters = np.repeat(np.arange(12), rng.integers(3, 9, size=12))
    values = rng.random(clusters.size) < np.repeat(rng.random(12), np.bincount(clusters))
    mean, lo, hi, se = cluster_mean_interval(clusters, values, n_resamples=999, seed=4)
    assert mean == pytest.approx(values.mean())
    assert (lo, hi) == pytest.approx(
        cluster_bootstrap(clusters, values, np.mean, n_resamples=999, seed=4), abs=1e-12
    )
    assert 0 < se < 0.5 and lo <= mean <= hi


def test_minimum_detectable_difference_is_2_8_standard_errors():
    assert minimum_detectable_difference(0.01) == pytest.approx(
        (stats.norm.ppf(0.975) + stats.norm.ppf(0.8)) * 0.01
    )
    assert minimum_detectable_difference(0.01) == pytest.approx(0.028, abs=2e-4)


def test_cluster_signed_rank_counts_each_cluster_once():
    clusters = np.repeat(np.arange(8), 25)
    d = np.zeros(200)
    d[:25] = 1.0  # one field differs on every start: 25 discordant pairs, one field
    assert cluster_signed_rank(clusters, d) == pytest.approx(  # zeros: the exact sign flips
        stats.wilcoxon(np.r_[1.0, np.zeros(7)], zero_method="pratt").pvalue
    )
    six = np.repeat(np.arange(6), 10)  # six equal positive fields: the exact p is 2 / 2^6
    assert cluster_signed_rank(six, np.ones(60)) == pytest.approx(2 / 64)
    tied = np.repeat([0.5, 0.5, -0.2, 1.0, 0.0, 0.3, 0.3], 3)
    assert cluster_signed_rank(np.repeat(np.arange(7), 3), tied) == pytest.approx(
        stats.wilcoxon(np.array([0.5, 0.5, -0.2, 1.0, 0.0, 0.3, 0.3]), zero_method="pratt").pvalue
    )  # scipy's own exact permutation test on the same means
    distinct = np.repeat(np.arange(1.0, 9.0) * np.r_[1, -1, 1, 1, -1, 1, 1, 1], 25)
    assert cluster_signed_rank(clusters, distinct) == pytest.approx(  # no ties: scipy's exact
        stats.wilcoxon(np.arange(1.0, 9.0) * np.r_[1, -1, 1, 1, -1, 1, 1, 1]).pvalue
    )
    assert cluster_signed_rank(clusters, -distinct) == cluster_signed_rank(clusters, distinct)
    assert cluster_signed_rank(clusters, d) > 0.3  # McNemar on the pairs: p = 6e-8
    assert stats.binomtest(25, 25).pvalue < 1e-7
    assert cluster_signed_rank(clusters, np.zeros(200)) == 1.0


def test_degenerate_intervals_are_exact_over_clusters_or_none():
    clusters = np.repeat(np.arange(50), 20)
    mean, lo, hi, _ = cluster_mean_interval(clusters, np.zeros(1000), rate=True)
    assert (mean, lo) == (0.0, 0.0)
    assert hi == pytest.approx(stats.binomtest(0, 50).proportion_ci(method="exact").high)
    assert hi == pytest.approx(0.0711, abs=1e-3)
    assert np.isnan(cluster_mean_interval(clusters, np.zeros(1000))[1])  # not a rate
    assert np.isnan(cluster_mean_interval(np.zeros(10), np.ones(10), rate=True)[1])
