"""Binomial bounds against scipy.stats and their coverage."""

import numpy as np
from scipy import stats

from riskrl.base.stats import clopper_pearson_upper, wilson_interval


def test_wilson_matches_the_closed_form_and_scipy():
    # Wilson (1927) for 3 of 10 at 95%: (0.1078, 0.6032).
    low, high = wilson_interval(3, 10)
    np.testing.assert_allclose([low, high], [0.10779, 0.60322], atol=1e-5)
    ci = stats.binomtest(37, 200).proportion_ci(0.95, method="wilson")
    np.testing.assert_allclose(wilson_interval(37, 200), [ci.low, ci.high], rtol=1e-12)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_clopper_pearson_upper_matches_the_beta_quantile():
    k = np.array([0, 1, 5, 99])
    n = np.array([10, 50, 100, 100])
    np.testing.assert_allclose(clopper_pearson_upper(k, n, 0.9), stats.beta.ppf(0.9, k + 1, n - k))
    assert clopper_pearson_upper(10, 10) == 1.0


def test_clopper_pearson_upper_covers_at_least_its_confidence():
    """Seed 0, 20,000 binomial draws of n = 60 at p = 0.2; miss rate <= 0.05 + 3 sd (0.0046)."""
    draws = np.random.default_rng(0).binomial(60, 0.2, size=20_000)
    miss = np.mean(clopper_pearson_upper(draws, 60, 0.95) < 0.2)
    assert miss <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 20_000)
