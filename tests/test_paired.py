"""The paired statistics against scipy.stats and worked examples, on fixed data."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from cdfbench.studies.paired import (
    cluster_bootstrap,
    hodges_lehmann,
    holm,
    mcnemar_exact,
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


def test_wilcoxon_uses_the_pairs_both_have_and_scipys_test():
    a = np.array([10.0, 12.0, np.nan, 9.0, 15.0, 11.0, 13.5])
    b = np.array([9.0, 12.5, 8.0, 7.0, 11.0, np.nan, 12.0])
    result = wilcoxon_paired(a, b)
    d = np.array([1.0, -0.5, 2.0, 4.0, 1.5])
    assert result["pairs"] == 5
    assert result["p"] == pytest.approx(stats.wilcoxon(d).pvalue)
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
