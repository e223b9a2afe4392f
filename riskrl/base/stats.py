"""Binomial confidence bounds for failure probabilities."""

from __future__ import annotations

from statistics import NormalDist

import numpy as np


def wilson_interval(failures, n, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Two-sided Wilson score interval for a binomial proportion (arrays broadcast).

    n = 0 gives (0, 1).
    """
    failures = np.asarray(failures, dtype=float)
    n = np.asarray(n, dtype=float)
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = failures / n
        denom = 1.0 + z * z / n
        centre = (p + z * z / (2.0 * n)) / denom
        half = z * np.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    low = np.where(n > 0, np.clip(centre - half, 0.0, 1.0), 0.0)
    high = np.where(n > 0, np.clip(centre + half, 0.0, 1.0), 1.0)
    return low, high


def clopper_pearson_upper(failures, n, confidence: float = 0.95) -> np.ndarray:
    """One-sided exact upper confidence bound on a binomial proportion.

    P(true p > bound) <= 1 - confidence for every p. failures = n gives 1.
    """
    from scipy.special import betaincinv  # imported here: scipy costs ~0.3 s at CLI start

    failures = np.asarray(failures, dtype=float)
    n = np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore"):
        ub = betaincinv(failures + 1.0, np.maximum(n - failures, 1e-300), confidence)
    return np.where(failures >= n, 1.0, ub)


def bootstrap_interval(
    values, statistic=np.median, confidence: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over the values (e.g. seeds).

    Resamples with replacement from ``numpy.random.default_rng(seed)``, so the interval is
    reproducible. NaNs are dropped; fewer than two values give (nan, nan).
    """
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    stats = statistic(x[rng.integers(0, x.size, size=(resamples, x.size))], axis=1)
    alpha = (1.0 - confidence) / 2.0
    return float(np.quantile(stats, alpha)), float(np.quantile(stats, 1.0 - alpha))
