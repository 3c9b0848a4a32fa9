"""The primary analysis: the sign-flip test across fields, its inverted interval, against
scipy and on the issue's worked example (4 of 50 fields carry the whole difference)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from cdfbench.report.primary import (
    RESAMPLES,
    SignFlipNull,
    compare_fields,
    field_means,
    sign_flip_interval,
    sign_flip_p,
)


def scipy_p(values, n_resamples=np.inf, seed=None):
    return stats.permutation_test(
        (np.asarray(values, float),),
        lambda x, axis=-1: np.sum(x, axis=axis),
        permutation_type="samples",
        vectorized=True,
        n_resamples=n_resamples,
        random_state=seed,
    ).pvalue


def test_exact_p_is_scipys_with_the_zero_fields_left_in(rng):
    for _ in range(20):
        means = np.where(rng.random(12) < 0.4, 0.0, rng.normal(0.1, 0.3, 12))
        means[rng.random(12) < 0.2] = 0.25  # ties
        p, exact = sign_flip_p(means)
        assert exact and p == pytest.approx(scipy_p(means), rel=1e-12)


def test_monte_carlo_p_agrees_with_scipys_within_its_error(rng):
    for shift in (0.0, 0.05, 0.12):
        means = rng.normal(shift, 0.3, 30)
        p, exact = sign_flip_p(means, seed=1)
        reference = scipy_p(means, n_resamples=RESAMPLES, seed=2)
        error = 4 * np.sqrt(max(reference, 1e-3) / RESAMPLES)  # two MC estimates, 4 sigma
        assert not exact and abs(p - reference) < error + 2 / RESAMPLES, (p, reference)


def test_the_interval_evaluates_scipys_p_at_every_shift(rng):
    means = np.round(rng.normal(-0.1, 0.3, 11), 2)
    means[:3] = 0.0  # zero fields enter through their binomial
    null = SignFlipNull(means, seed=0)
    for mu in (-0.4, -0.1, -0.03, 0.0, 0.02, 0.3):
        assert null.p(mu) == pytest.approx(scipy_p(means - mu), rel=1e-12), mu


def test_four_fields_of_fifty_give_p_one_eighth_and_an_interval_reaching_zero():
    """The single integrator's QP-CDF against CLF-CBF-QP: every failure in 4 fields."""
    means = np.zeros(50)
    means[:4] = [-1.0, -0.95, -0.3, -0.1]
    p, exact = sign_flip_p(means)
    assert exact and p == pytest.approx(0.125)  # 2 x (1/2)^4
    low, high = sign_flip_interval(means)
    assert high == pytest.approx(0.0, abs=1e-12)  # 0 stays in: no claim of a difference
    assert -0.2 < low < means.mean() < high


def test_the_interval_covers_the_true_shift(rng):
    """Coverage of the inverted interval on symmetric noise: about 95% (exact test)."""
    hits = 0
    for _ in range(200):
        means = 0.2 + rng.normal(0.0, 0.5, 10)
        low, high = sign_flip_interval(means, bounds=(-5.0, 5.0))
        hits += low <= 0.2 <= high
    assert 0.9 <= hits / 200 <= 0.99


def test_too_few_fields_leave_the_parameters_range():
    low, high = sign_flip_interval(np.array([-0.5, -0.2, -0.4]))  # min p = 2/8 > 0.05
    assert (low, high) == (-1.0, 1.0)


def test_compare_fields_counts_the_fields_each_way():
    clusters = np.repeat(np.arange(6), 4)
    a = np.ones(24)
    b = np.ones(24)
    a[0:2] = 0.0  # field 0 favours b
    b[4] = 0.0  # field 1 favours a
    result = compare_fields(clusters, a, b)
    assert (result.fields, result.favour_a, result.favour_b, result.differing) == (6, 1, 1, 2)
    assert result.p == 1.0 and result.exact
    assert result.difference == pytest.approx(np.mean(field_means(clusters, a - b)))
    same = compare_fields(clusters, a, a)
    assert same.differing == 0 and same.p == 1.0 and np.isnan(same.low) and np.isnan(same.high)


def test_the_interval_holds_zero_exactly_when_the_test_does_not_reject(rng):
    """The interval inverts the test that is reported: two configurations of 50 fields
    near p = 0.05 (a reviewer's counterexamples to an interval built on other draws), and
    random ones."""
    first = np.zeros(50)
    first[:11] = np.array([15, -11, -11, -19, -1, -6, -13, 3, -11, -7, -19]) / 20
    second = np.zeros(50)
    second[:13] = np.array([-8, 12, -20, 16, -8, -8, -11, -8, -15, -14, 5, -20, -13]) / 20
    cases = [first, second]
    for _ in range(30):
        means = np.zeros(50)
        k = int(rng.integers(3, 25))
        means[:k] = rng.integers(-20, 10, k) / 20
        cases.append(means)
    for means in cases:
        p, _ = sign_flip_p(means)
        low, high = sign_flip_interval(means)
        holds_zero = low <= 1e-9 and high >= -1e-9  # bisection resolution
        assert holds_zero == (p > 0.05), (p, low, high)


def test_the_interval_does_not_depend_on_the_fields_order(rng):
    means = np.zeros(50)
    means[:20] = rng.integers(-20, 5, 20) / 20  # 20 differ: Monte Carlo
    first = sign_flip_interval(means)
    for _ in range(3):
        assert sign_flip_interval(rng.permutation(means)) == pytest.approx(first, abs=1e-12)
