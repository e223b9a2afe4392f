"""Comparing methods over tasks and seeds: paired differences, probability of improvement,
performance profiles and the interquartile mean, each with a stratified bootstrap interval.

The tools of Agarwal et al. (2021), "Deep RL at the edge of the statistical precipice" (NeurIPS;
its library rliable was archived in 2025 and knows no constraint), on plain NumPy / SciPy, with
one addition that riskrl's benchmark makes possible: methods share their seeds (common random
numbers: seed i of every method sees the same maps, starts and, where the method allows, the
same draws), so a method's scores can be compared run by run with another's (``paired_difference``)
instead of mean against mean, which is far sharper when the runs' luck is shared.

Scores are arrays of shape (tasks, runs): a task is a (world, Delta) cell, a run a seed; every
task has the same runs (a rectangle: no NaN). *Lower is better* throughout (riskrl's regret);
negate a score where higher is better. ``feasible`` (same shape, bool) marks runs whose policy
meets the constraint; the profile counts a run only when it is feasible.

Intervals: the stratified percentile bootstrap -- each resample draws, within every task, that
task's runs with replacement (the same draw for every method, so pairs stay pairs), and the
statistic is recomputed; the interval is the ``(1 - confidence) / 2`` quantiles. Seeded
(``numpy.random.default_rng(seed)``), so a table is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

RESAMPLES = 2000


class Estimate(NamedTuple):
    """A point estimate and its bootstrap interval."""

    value: float
    low: float
    high: float


def _scores(x, name: str = "scores") -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] < 1:
        raise ValueError(f"{name}: expected an array (tasks, runs), got shape {np.shape(x)}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: every score must be finite (tasks x runs, no NaN)")
    return a


def _same_shape(*arrays: np.ndarray) -> None:
    shapes = {a.shape for a in arrays}
    if len(shapes) != 1:
        raise ValueError(f"paired scores must have the same (tasks, runs) shape, got {sorted(shapes)}")


def resample_indices(tasks: int, runs: int, resamples: int = RESAMPLES, seed: int = 0) -> np.ndarray:
    """(resamples, tasks, runs) run indices: each resample draws, within each task, ``runs`` of
    its runs with replacement (the stratified bootstrap)."""
    return np.random.default_rng(seed).integers(0, runs, size=(resamples, tasks, runs))


def stratified_bootstrap(
    statistic: Callable[..., np.ndarray],
    *arrays,
    confidence: float = 0.95,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``statistic(*arrays)`` and its stratified percentile-bootstrap interval.

    statistic: takes arrays of shape (B, tasks, runs) (a stack of B resamples) and returns (B,)
    (or (B, k): then value / low / high are (k,) arrays). Every array is resampled with the same
    indices, so runs paired across methods stay paired.
    """
    data = [_scores(a) for a in arrays]
    _same_shape(*data)
    tasks, runs = data[0].shape
    value = np.asarray(statistic(*(a[None] for a in data)))[0]
    idx = resample_indices(tasks, runs, resamples, seed)
    stats = np.asarray(statistic(*(np.take_along_axis(a[None], idx, axis=2) for a in data)))
    alpha = (1.0 - confidence) / 2.0
    return value, np.quantile(stats, alpha, axis=0), np.quantile(stats, 1.0 - alpha, axis=0)


def _estimate(statistic, *arrays, **kw) -> Estimate:
    v, lo, hi = stratified_bootstrap(statistic, *arrays, **kw)
    return Estimate(float(v), float(lo), float(hi))


def _mean(x: np.ndarray) -> np.ndarray:
    return x.reshape(x.shape[0], -1).mean(axis=1)


def _iqm(x: np.ndarray) -> np.ndarray:
    """Interquartile mean over tasks and runs of each resample: the mean of the middle half of
    the sorted scores (``scipy.stats.trim_mean(..., 0.25)``: a quarter cut from each end)."""
    from scipy.stats import trim_mean

    return trim_mean(x.reshape(x.shape[0], -1), 0.25, axis=1)


def mean(scores, **kw) -> Estimate:
    """The mean score over tasks and runs (every task has the same runs: equal weights)."""
    return _estimate(_mean, scores, **kw)


def iqm(scores, **kw) -> Estimate:
    """The interquartile mean over tasks and runs (Agarwal et al.: robust to the outlying runs
    that make the mean noisy, more efficient than the median)."""
    return _estimate(_iqm, scores, **kw)


def paired_difference(a, b, statistic: str = "mean", **kw) -> Estimate:
    """The mean (or ``"iqm"``) of a - b over runs paired by (task, seed): below zero, method a
    scores lower (better) than b. The bootstrap resamples the pairs."""
    fn = {"mean": _mean, "iqm": _iqm}[statistic]
    return _estimate(lambda x, y: fn(x - y), a, b, **kw)


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(a run of x scores lower than a run of y on the same task), ties counted one half,
    averaged over tasks: the Mann-Whitney U statistic over all pairs of runs, per task."""
    less = (x[..., :, None] < y[..., None, :]).mean(axis=(-1, -2))
    ties = (x[..., :, None] == y[..., None, :]).mean(axis=(-1, -2))
    return (less + 0.5 * ties).mean(axis=-1)


def probability_of_improvement(a, b, **kw) -> Estimate:
    """P(X < Y) of Agarwal et al.: on a task drawn uniformly, a random run of method a scores
    lower (better) than a random run of b (ties one half). 0.5: no difference. It compares
    every run of a with every run of b, not only the paired ones."""
    return _estimate(_poi, a, b, **kw)


def paired_win_rate(a, b, **kw) -> Estimate:
    """The fraction of (task, seed) pairs in which a scores lower than b (ties one half): the
    paired counterpart of ``probability_of_improvement``."""
    return _estimate(lambda x, y: _mean((x < y) + 0.5 * (x == y)), a, b, **kw)


def performance_profile(scores, taus, feasible=None, **kw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fraction of runs (over tasks and runs) with score <= tau and, if given, feasible, for
    each tau; and its bootstrap band (low, high), each (len(taus),)."""
    s = _scores(scores)
    ok = np.ones_like(s) if feasible is None else np.asarray(feasible, dtype=float)
    if ok.shape != s.shape:
        raise ValueError(f"feasible: expected shape {s.shape}, got {ok.shape}")
    t = np.asarray(taus, dtype=float)

    def profile(x: np.ndarray, f: np.ndarray) -> np.ndarray:
        hit = (x[..., None] <= t) & (f[..., None] > 0.5)  # (B, tasks, runs, taus)
        return hit.reshape(x.shape[0], -1, t.size).mean(axis=1)

    value, low, high = stratified_bootstrap(profile, s, ok, **kw)
    return np.asarray(value), np.asarray(low), np.asarray(high)


__all__ = [
    "RESAMPLES",
    "Estimate",
    "iqm",
    "mean",
    "paired_difference",
    "paired_win_rate",
    "performance_profile",
    "probability_of_improvement",
    "resample_indices",
    "stratified_bootstrap",
]
