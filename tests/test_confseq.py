"""Anytime-valid confidence sequences and the sequential verdict (riskrl.base.confseq).

Statistical tests state their seed, repetitions and tolerance. A Bernoulli(p) stream checked after
every batch of 20 episodes is simulated as its batch counts, Binomial(20, p) draws: the mixture
depends on the data only through the counts, so this is the same distribution as episode-level
draws. The tolerance of a rate is its bound plus 3 binomial standard errors at that bound.
"""

import os

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.special import logsumexp

from riskrl.base import confseq
from riskrl.base.confseq import (
    CERTIFIED,
    REFUTED,
    UNDECIDED,
    clopper_pearson_lower,
    confidence_sequence,
    fixed_n_episodes,
    log_mixture,
    lower_bound,
    sequential_verdict,
    upper_bound,
    verdict_prior,
)
from riskrl.base.stats import clopper_pearson_upper

ALPHA = 0.05
REPS = 1000
BATCH = 20
N_BATCHES = 100  # streams of 2,000 episodes, 100 checks
TOL = 3 * np.sqrt(ALPHA * (1 - ALPHA) / REPS)  # 0.0207: 3 s.e. of a rate alpha over 1,000 runs


def batch_counts(seed: int, p: float, reps: int = REPS, n_batches: int = N_BATCHES, batch: int = BATCH):
    """(reps, n_batches) failures per batch and the running (n, k) after each."""
    failures = np.random.default_rng(seed).binomial(batch, p, size=(reps, n_batches))
    n = np.broadcast_to(batch * np.arange(1, n_batches + 1), failures.shape)
    return failures, n, np.cumsum(failures, axis=1)


# (a) Time-uniform coverage -----------------------------------------------------------------------


@pytest.mark.parametrize("seed, p", [(101, 0.01), (102, 0.1), (103, 0.5)])
def test_coverage_holds_uniformly_over_time(seed, p):
    """Seed 101..103, 1,000 streams of 2,000 episodes, checked after every batch of 20: the
    fraction of streams whose interval *ever* excludes p is <= alpha + 3 s.e. (0.0707), for the
    two-sided CS and for each one-sided bound (Jeffreys prior). Measured: two-sided 0.004 / 0.008
    / 0.008 at p = 0.01 / 0.1 / 0.5, one-sided upper 0.035 / 0.025 / 0.006, lower 0.001 / 0.006 /
    0.005 (Ville's bound is not attained over 2,000 episodes; the exact mean-one test below is
    the sharp check of the martingale)."""
    _, n, k = batch_counts(seed, p)
    low, high = confidence_sequence(n, k, ALPHA, side="two")
    assert np.mean(((low > p) | (high < p)).any(axis=1)) <= ALPHA + TOL
    assert np.mean((upper_bound(n, k, ALPHA) < p).any(axis=1)) <= ALPHA + TOL
    assert np.mean((lower_bound(n, k, ALPHA) > p).any(axis=1)) <= ALPHA + TOL


def test_the_coverage_check_catches_a_fixed_n_interval_checked_every_batch():
    """The same setup (seed 102, p = 0.1) with the fixed-n Clopper-Pearson upper bound at 95%
    looked at after every batch: it excludes p at some look far more often than alpha (measured
    0.254), so the coverage test above can fail."""
    p = 0.1
    _, n, k = batch_counts(102, p)
    assert np.mean((clopper_pearson_upper(k, n, 1 - ALPHA) < p).any(axis=1)) > ALPHA + TOL
    # Looked at once, at the end, it keeps its level (measured 0.048).
    assert np.mean(clopper_pearson_upper(k[:, -1], n[:, -1], 1 - ALPHA) < p) <= ALPHA + TOL


# (b) Wrong verdicts --------------------------------------------------------------------------------

DELTA = 0.1
VERDICT_BATCHES = 250  # 5,000 episodes


@pytest.mark.parametrize(
    "seed, p, wrong, right",
    [
        (201, DELTA - 0.01, REFUTED, CERTIFIED),
        (202, DELTA + 0.01, CERTIFIED, REFUTED),
        (203, DELTA, REFUTED, None),
    ],
)
def test_wrong_verdicts_are_rare(seed, p, wrong, right):
    """Seed 201..203, 1,000 runs of up to 5,000 episodes in batches of 20, delta 0.1, alpha 0.05:
    the wrong verdict's rate is <= alpha + 3 s.e. (0.0707) at p = delta - 0.01, delta + 0.01 and
    p = delta (where "certified" is right: P_fail <= delta holds). Measured wrong: 0.000 / 0.001 /
    0.023. At the margins the right verdict is reached in a good share of runs (measured 0.433 /
    0.412), so the budget lets the test decide."""
    failures, _, _ = batch_counts(seed, p, n_batches=VERDICT_BATCHES)
    v = sequential_verdict(failures, DELTA, ALPHA, BATCH)
    assert np.mean(v.outcome == wrong) <= ALPHA + TOL
    if right is not None:
        assert np.mean(v.outcome == right) > 0.2
    # The verdict is the bounds' verdict: at the stop the bound is across delta ...
    assert np.all(v.upper[v.outcome == CERTIFIED] < DELTA)
    assert np.all(v.lower[v.outcome == REFUTED] > DELTA)
    undecided = v.outcome == UNDECIDED
    assert np.all(v.episodes[undecided] == BATCH * VERDICT_BATCHES)
    # ... and one batch earlier it was not.
    earlier = (~undecided) & (v.batches > 1)
    n_before = v.episodes[earlier] - BATCH
    k_before = np.cumsum(failures, axis=1)[earlier, v.batches[earlier] - 2]
    prior = verdict_prior(DELTA)
    assert np.all(upper_bound(n_before, k_before, ALPHA, prior) >= DELTA)
    assert np.all(lower_bound(n_before, k_before, ALPHA, prior) <= DELTA)


def test_the_verdict_check_catches_a_fixed_n_test_repeated_every_batch():
    """Seed 203, p = delta: refuting as soon as the fixed-n 95% Clopper-Pearson lower bound
    exceeds delta at some look is wrong in far more than alpha of the runs (measured 0.329)."""
    _, n, k = batch_counts(203, DELTA, n_batches=VERDICT_BATCHES)
    assert np.mean((clopper_pearson_lower(k, n, 1 - ALPHA) > DELTA).any(axis=1)) > ALPHA + TOL


def test_verdict_on_a_hand_made_stream():
    """delta 0.1: 300 episodes without a failure certify (the one-sided bound then is below
    0.1); all failures refute at once; a stream at exactly the rate stays undecided."""
    v = sequential_verdict(np.zeros(30, dtype=int), 0.1, 0.05, 10)
    assert v.outcome == CERTIFIED and v.upper < 0.1 and 0 < v.episodes <= 300
    v = sequential_verdict(np.full(30, 10), 0.1, 0.05, 10)
    assert v.outcome == REFUTED and v.lower > 0.1 and v.batches == 1
    v = sequential_verdict(np.full(30, 1), 0.1, 0.05, 10, bounds=False)
    assert v.outcome == UNDECIDED and v.episodes == 300 and np.isnan(v.upper)
    # Batches of varying size: only the running counts matter.
    same = sequential_verdict(np.array([[0, 0, 0]]), 0.1, 0.05, np.array([100, 50, 150]))
    assert same.episodes[0] in (100, 150, 300)


# (c) The mixture, its inversion and its shape -----------------------------------------------------

PRIORS = [(0.5, 0.5), (2.0, 7.0), verdict_prior(0.1)]


@pytest.mark.parametrize("prior", PRIORS, ids=["jeffreys", "beta27", "verdict-mixture"])
@pytest.mark.parametrize("side", ["two", "upper", "lower"])
def test_the_mixture_is_a_martingale_with_mean_one(prior, side):
    """Exact, no simulation: E_p[M_n(p)] = sum_k Bin(k; n, p) M_n(p; k) = 1 for every n and p.
    A missing or wrong normaliser (B(a, b), I_p(a, b)) or a wrong posterior breaks it."""
    for n in (1, 7, 60, 500):
        k = np.arange(n + 1)
        for p in (0.003, 0.1, 0.5, 0.93):
            log_mean = logsumexp(stats.binom.logpmf(k, n, p) + log_mixture(n, k, p, prior, side))
            np.testing.assert_allclose(log_mean, 0.0, atol=1e-9, err_msg=f"n={n} p={p}")


def _reference_log_mixture(n, k, p, a, b, side):
    """Independent formula: the beta-binomial marginal over the binomial likelihood (the
    binomial coefficients cancel), truncations by scipy.stats.beta's cdf / sf."""
    out = stats.betabinom.logpmf(k, n, a, b) - stats.binom.logpmf(k, n, p)
    if side == "upper":
        out += stats.beta.logcdf(p, a + k, b + n - k) - stats.beta.logcdf(p, a, b)
    elif side == "lower":
        out += stats.beta.logsf(p, a + k, b + n - k) - stats.beta.logsf(p, a, b)
    return out


@pytest.mark.parametrize("side", ["two", "upper", "lower"])
def test_closed_form_matches_numerical_integration(side):
    """M_n(p) against quad of the prior-weighted likelihood ratio over the (truncated) support."""
    a, b = 0.5, 0.5
    for n, k, p in [(10, 2, 0.3), (200, 17, 0.12), (200, 17, 0.05), (1000, 0, 0.004), (50, 50, 0.9)]:
        lo, hi = {"two": (0, 1), "upper": (0, p), "lower": (p, 1)}[side]

        def ratio(q, n=n, k=k, p=p):
            return stats.beta.pdf(q, a, b) * np.exp(stats.binom.logpmf(k, n, q) - stats.binom.logpmf(k, n, p))

        mass = integrate.quad(lambda q: stats.beta.pdf(q, a, b), lo, hi)[0]
        value = integrate.quad(ratio, lo, hi, points=[k / n] if lo < k / n < hi else None, limit=200)[0]
        np.testing.assert_allclose(np.exp(log_mixture(n, k, p, (a, b), side)), value / mass, rtol=1e-7)


def _grid_ends(inside_fn, lo: float, hi: float) -> tuple[float, float]:
    """Outermost points of {p in (lo, hi) : inside_fn(p)} by grid search: a grid at step 1e-4,
    then one at step 1e-7 across each boundary cell it finds."""
    coarse = np.linspace(lo, hi, int(round((hi - lo) / 1e-4)) + 1)
    inside = coarse[inside_fn(coarse)]
    ends = []
    for edge, step in ((inside[0], -1e-4), (inside[-1], 1e-4)):
        fine = np.clip(np.linspace(edge + step, edge, 1001), lo, hi)
        hit = fine[inside_fn(fine)]
        ends.append(hit[0])  # the fine grid runs from outside the set inwards
    return min(ends[0], inside[0]), max(ends[1], inside[-1])


@pytest.mark.parametrize("n, k", [(50, 3), (400, 41), (2000, 7), (1000, 0), (300, 300), (20, 10)])
def test_bounds_match_a_brute_force_grid_inversion(n, k):
    """Grid search over p (step 1e-4, refined to 1e-7 at the edges) with the independent
    formula: the CS ends equal the outermost grid points inside the set to 1e-6, for the
    two-sided CS and both one-sided bounds. An end at 0 or 1 is where the set reaches it."""
    a, b = 0.5, 0.5
    threshold = np.log(1 / ALPHA)
    eps = 1e-9
    for side, (low, high) in [
        ("two", confidence_sequence(n, k, ALPHA, (a, b), side="two")),
        ("upper", (0.0, upper_bound(n, k, ALPHA, (a, b)))),
        ("lower", (lower_bound(n, k, ALPHA, (a, b)), 1.0)),
    ]:

        def inside(p, side=side):
            with np.errstate(divide="ignore", invalid="ignore"):
                values = _reference_log_mixture(n, k, p, a, b, side)
            return np.nan_to_num(values, nan=-np.inf) < threshold

        brute_low, brute_high = _grid_ends(inside, eps, 1 - eps)
        brute_low = 0.0 if brute_low <= 1e-6 else brute_low
        brute_high = 1.0 if brute_high >= 1 - 1e-6 else brute_high
        assert abs(low - brute_low) <= 1e-6 and abs(high - brute_high) <= 1e-6, (
            side,
            low,
            brute_low,
            high,
            brute_high,
        )


def test_bounds_contain_the_mle_and_shrink():
    rng = np.random.default_rng(7)
    n = rng.integers(1, 5000, size=2000)
    k = rng.binomial(n, rng.uniform(0, 1, size=n.size))
    mle = k / n
    for low, high in (
        confidence_sequence(n, k, ALPHA, side="two"),
        confidence_sequence(n, k, ALPHA, side="one"),
    ):
        assert np.all((low <= mle) & (mle <= high))
    # At a fixed MLE of 0.1 the interval narrows as n grows, and the one-sided ends lie inside
    # the two-sided ones.
    n = 10 * 2 ** np.arange(12)
    low2, high2 = confidence_sequence(n, n // 10, ALPHA, side="two")
    low1, high1 = confidence_sequence(n, n // 10, ALPHA, side="one")
    assert np.all(np.diff(high2 - low2) < 0) and np.all(np.diff(high1 - low1) < 0)
    assert np.all(high1 < high2) and np.all(low1 > low2)
    # Trivial ends: nothing seen gives [0, 1]; no failure a lower end 0, only failures an upper 1.
    for side in ("two", "one"):
        low, high = confidence_sequence([0, 5, 5], [0, 0, 5], ALPHA, side=side)
        assert low[0] == 0 and high[0] == 1 and low[1] == 0 and high[2] == 1
        assert 0 < high[1] < 1 and 0 < low[2] < 1


def test_one_sided_mixture_is_monotone_in_p():
    """The bound's inversion assumes log M^up increasing on [k/n, 1] (and M^lo decreasing on
    [0, k/n]); proved for Beta(a, 1), checked here for 200 random Beta priors and counts
    (seed 11; a, b log-uniform in [e^-3, e^4], n up to 3,000; 1,000-point grids) and for the
    verdict's default mixture."""
    rng = np.random.default_rng(11)
    for i in range(200):
        prior = np.exp(rng.uniform(-3, 4, size=2)) if i % 4 else verdict_prior(rng.uniform(0.01, 0.5))
        n = int(rng.integers(1, 3000))
        k = int(rng.integers(0, n + 1))
        if 0 < k:
            grid = np.linspace(0, k / n, 1002)[1:-1]
            values = log_mixture(n, k, grid, prior, "lower")
            values = values[np.isfinite(values)]
            assert np.all(np.diff(values) <= 1e-9 * np.maximum(1, np.abs(values[1:]))), (prior, n, k)
        if k < n:
            grid = np.linspace(k / n, 1, 1002)[1:-1]
            values = log_mixture(n, k, grid, prior, "upper")
            values = values[np.isfinite(values)]
            assert np.all(np.diff(values) >= -1e-9 * np.maximum(1, np.abs(values[1:]))), (prior, n, k)


def test_fixed_n_clopper_pearson_baseline():
    # p = 0: no failure ever, certified once 1 - 0.05^(1/n) < 0.1, i.e. n >= 29.
    assert fixed_n_episodes(0.0, 0.1, 0.05, 0.5) == 29
    # Against a direct loop over n with the bound itself.
    p, delta = 0.07, 0.1
    for n in range(1, 2000):
        k = np.arange(n + 1)
        if stats.binom.pmf(k, n, p)[clopper_pearson_upper(k, n, 0.95) < delta].sum() >= 0.5:
            break
    assert fixed_n_episodes(p, delta, 0.05, 0.5) == n
    np.testing.assert_allclose(clopper_pearson_lower(3, 10, 0.9), stats.beta.ppf(0.1, 3, 8))


def test_inputs_are_checked():
    with pytest.raises(ValueError, match="failures <= episodes"):
        confidence_sequence(5, 6)
    with pytest.raises(ValueError, match="alpha"):
        upper_bound(5, 1, alpha=1.5)
    with pytest.raises(ValueError, match="side"):
        log_mixture(5, 1, 0.1, side="both")
    with pytest.raises(ValueError, match="prior"):
        log_mixture(5, 1, 0.1, prior=(0.0, 1.0))
    with pytest.raises(ValueError, match="weights"):
        log_mixture(5, 1, 0.1, prior=[(1, 1, 0.3), (2, 2, 0.3)])
    with pytest.raises(ValueError, match="batch_size"):
        sequential_verdict([[5, 1]], 0.1, batch_size=2)
    with pytest.raises(ValueError, match="delta"):
        sequential_verdict([1], 1.0)


# (d) Efficiency -----------------------------------------------------------------------------------


def efficiency_rows(reps: int = REPS) -> list[tuple]:
    """Median episodes to the right verdict against fixed-n Clopper-Pearson (see the test below);
    also ``make bench``'s section ``benchmarks.certify``."""
    rows = []
    for i, margin in enumerate((0.005, 0.01, 0.02, 0.05, 0.1)):
        for sign, right in ((-1, CERTIFIED), (1, REFUTED)):
            p = max(DELTA + sign * margin, 0.0)
            batch = max(1, round(1 / margin**2 / 500))
            n_batches = int(5 / margin**2) // batch + 10
            failures = np.random.default_rng(301 + 2 * i + (sign > 0)).binomial(
                batch, p, size=(reps, n_batches)
            )
            v = sequential_verdict(failures, DELTA, ALPHA, batch, bounds=False)
            ok = v.outcome == right
            rows.append(
                (sign * margin, p, int(np.median(v.episodes[ok])), int(np.quantile(v.episodes[ok], 0.9)),
                 fixed_n_episodes(p, DELTA, ALPHA, 0.5), fixed_n_episodes(p, DELTA, ALPHA, 0.9), ok.mean(),
                 float(np.mean(v.outcome == (REFUTED + CERTIFIED - right))))
            )  # fmt: skip
    return rows


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("RISKRL_MEASURE") != "1", reason="a measurement: make bench (RISKRL_MEASURE=1)"
)
def test_episodes_to_a_verdict_against_fixed_n_clopper_pearson(capsys):
    """Recorded, not asserted beyond sanity: median episodes to the right verdict at delta 0.1,
    alpha 0.05, p = delta -/+ margin (seeds 301..310, 1,000 runs a case, a check every ~1/500 of
    1/m^2 episodes, a budget of 5/m^2), beside the n a fixed-n one-sided Clopper-Pearson test
    needs to reach it with probability 0.5 and 0.9 (``fixed_n_episodes``, exact). The fixed-n
    test must be told the margin in advance and may look once; the sequential one adapts to
    whatever margin there is.

    Measured (seq = sequential, median and 90th percentile over the runs that got it right):

        margin   p      seq median  seq q90  CP n (power .5)  CP n (power .9)
        -0.005   0.095       28120    63544             9617            30180
        +0.005   0.105       28240    66920             9911            31487
        -0.010   0.090        6000    14510             2384             7387
        +0.010   0.110        6180    15508             2515             8040
        -0.020   0.080        1370     3250              582             1760
        +0.020   0.120        1577     3865              647             2096
        -0.050   0.050         206      447               89              239
        +0.050   0.150         270      660              118              368
        -0.100   0.000          45       45               29               29
        +0.100   0.200          85      191               34              109
    """
    rows = efficiency_rows()
    for _, _, _, _, _, _, right_rate, wrong_rate in rows:
        assert wrong_rate <= ALPHA + TOL
        assert right_rate > 0.9
    with capsys.disabled():
        print("\nmargin      p  seq median  seq q90  CP n (power .5)  CP n (power .9)  right")
        for m, p, med, q90, cp50, cp90, right_rate, _ in rows:
            print(f"{m:+.3f}  {p:.3f}  {med:10d}  {q90:7d}  {cp50:15d}  {cp90:15d}  {right_rate:.3f}")


def test_module_constants_are_consistent():
    assert confseq.OUTCOMES[CERTIFIED] == "certified" and confseq.OUTCOMES[REFUTED] == "refuted"
    assert np.isclose(verdict_prior(0.2)[:, 2].sum(), 1.0)


@pytest.mark.parametrize("delta", [0.001, 0.1, 0.46])
def test_the_verdicts_screen_never_drops_a_decisive_check(delta):
    """``_may_decide`` skips the incomplete betas where a side cannot reach 1/alpha: on every
    (n, k) with n up to 20,000 (k on a grid through delta n, seed 0, 4,000 points) and alpha
    0.05 / 0.001, wherever log M^up(delta) or log M^lo(delta) reaches the threshold the screen
    lets it through; and it does screen most points out (else it would be no speed-up)."""
    rng = np.random.default_rng(0)
    n = rng.integers(1, 20_000, size=4_000).astype(float)
    k = np.clip(np.round(n * delta + rng.normal(0, 4, n.size) * np.sqrt(n * delta + 1)), 0, n)
    prior = verdict_prior(delta)
    for alpha in (0.05, 0.001):
        threshold = np.log(1 / alpha)
        up, lo = confseq._may_decide(n, k, delta, prior, threshold)
        certify = confseq.log_mixture(n, k, delta, prior, "upper") >= threshold
        refute = confseq.log_mixture(n, k, delta, prior, "lower") >= threshold
        assert certify.any() and refute.any()  # the grid reaches both verdicts
        assert not (certify & ~up).any() and not (refute & ~lo).any()
        assert (up | lo).mean() < 0.8
