"""base.paired against direct computations: loops over tasks, runs and resamples written out
here, independently of the module's vectorised code, and the interval's coverage by repetition."""

from __future__ import annotations

import numpy as np
import pytest

from riskrl.base import paired


def _table(seed: int, tasks: int = 4, runs: int = 7) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    luck = rng.normal(size=(tasks, runs))  # shared by both methods: common random numbers
    a = 1.0 + luck + 0.3 * rng.normal(size=(tasks, runs))
    b = 1.2 + luck + 0.3 * rng.normal(size=(tasks, runs))
    return np.round(a, 1), np.round(b, 1)  # rounded: ties happen


def test_iqm_is_the_mean_of_the_middle_half():
    for n in (16, 18, 21):  # divisible by 4 or not: scipy's trim_mean cuts int(n / 4) each end
        x = np.random.default_rng(n).normal(size=n)
        k = int(0.25 * n)
        direct = np.sort(x)[k : n - k].mean()
        assert paired.iqm(x.reshape(1, -1), resamples=10).value == pytest.approx(direct, rel=1e-12)
    x = np.arange(8.0).reshape(2, 4)  # 0..7: the middle half is 2, 3, 4, 5
    assert paired.iqm(x, resamples=10).value == 3.5


def test_probability_of_improvement_counts_every_pair_of_runs_per_task():
    a, b = _table(1)
    per_task = []
    for t in range(a.shape[0]):
        wins = 0.0
        for i in range(a.shape[1]):
            for j in range(b.shape[1]):
                wins += 1.0 if a[t, i] < b[t, j] else 0.5 if a[t, i] == b[t, j] else 0.0
        per_task.append(wins / (a.shape[1] * b.shape[1]))
    got = paired.probability_of_improvement(a, b, resamples=10)
    assert got.value == pytest.approx(np.mean(per_task), rel=1e-12)
    assert paired.probability_of_improvement(a, a, resamples=10).value == 0.5


def test_paired_win_rate_and_difference_compare_run_with_run():
    a, b = _table(2)
    wins = sum(1.0 if x < y else 0.5 if x == y else 0.0 for x, y in zip(a.ravel(), b.ravel(), strict=True))
    assert paired.paired_win_rate(a, b, resamples=10).value == pytest.approx(wins / a.size)
    assert paired.paired_difference(a, b, resamples=10).value == pytest.approx(np.mean(a - b))


def test_performance_profile_counts_feasible_runs_at_or_below_tau():
    a, _ = _table(3)
    feasible = np.random.default_rng(3).random(a.shape) < 0.7
    taus = [-1.0, 0.0, 0.5, 1.0, 2.0, 9.0]
    value, low, high = paired.performance_profile(a, taus, feasible, resamples=200)
    for k, tau in enumerate(taus):
        count = sum(
            1 for t in range(a.shape[0]) for i in range(a.shape[1]) if a[t, i] <= tau and feasible[t, i]
        )
        assert value[k] == pytest.approx(count / a.size)
        assert low[k] <= value[k] + 1e-12 and value[k] <= high[k] + 1e-12
    assert value[-1] == pytest.approx(feasible.mean())  # every score below 9: the feasible share


def test_the_bootstrap_resamples_runs_within_each_task_with_the_same_draw_for_both_methods():
    """The interval equals an explicit loop: per resample, per task, that task's runs drawn with
    replacement from default_rng(seed) in order, the same indices for a and b."""
    a, b = _table(4, tasks=3, runs=5)
    resamples, seed = 300, 11
    rng = np.random.default_rng(seed)
    stats = []
    for _ in range(resamples):
        diffs = []
        for t in range(a.shape[0]):
            idx = rng.integers(0, a.shape[1], size=a.shape[1])
            diffs.extend(a[t, idx] - b[t, idx])
        stats.append(np.mean(diffs))
    got = paired.paired_difference(a, b, resamples=resamples, seed=seed)
    assert got.low == pytest.approx(np.quantile(stats, 0.025), rel=1e-12)
    assert got.high == pytest.approx(np.quantile(stats, 0.975), rel=1e-12)


def test_paired_interval_covers_the_true_difference_and_is_sharper_than_unpaired():
    """Coverage by repetition: 400 tables (seeds 0..399) of 3 tasks x 20 runs whose true mean
    difference is -0.2, normal noise with a shared component (sd 1) and an own one (sd 0.3).
    The 95% paired interval must cover -0.2 in >= 91% of tables (nominal 95%; binomial SE 1.1%
    at 400 tables; the percentile bootstrap undercovers a little at 60 pairs). Its median width
    must be under half that of the unpaired interval (independent resampling of each method)."""
    covered, paired_w, unpaired_w = 0, [], []
    for rep in range(400):
        rng = np.random.default_rng(rep)
        luck = rng.normal(size=(3, 20))
        a = luck + 0.3 * rng.normal(size=(3, 20))
        b = 0.2 + luck + 0.3 * rng.normal(size=(3, 20))
        d = paired.paired_difference(a, b, resamples=400, seed=rep)
        covered += d.low <= -0.2 <= d.high
        paired_w.append(d.high - d.low)
        ma = paired.mean(a, resamples=400, seed=rep)
        mb = paired.mean(b, resamples=400, seed=rep + 10_000)
        unpaired_w.append((ma.high - ma.low) + (mb.high - mb.low))  # >= the unpaired width / sqrt 2
    assert covered / 400 >= 0.91
    assert np.median(paired_w) < 0.5 * np.median(unpaired_w) / np.sqrt(2)


def test_bad_tables_are_refused():
    with pytest.raises(ValueError, match="same"):
        paired.paired_difference(np.zeros((2, 3)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="finite"):
        paired.iqm([[1.0, np.nan]])
    with pytest.raises(ValueError, match="feasible"):
        paired.performance_profile(np.zeros((2, 3)), [0.0], np.ones((3, 2), bool))
