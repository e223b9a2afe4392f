"""Anytime-valid confidence sequences for a failure probability, and a sequential verdict on it.

A confidence sequence (CS) is a sequence of intervals that hold the true p at *every* sample
size at once with probability >= 1 - alpha, so a run may look after every batch and stop when it
likes (Howard, Ramdas, McAuliffe & Sekhon 2021, "Time-uniform, nonparametric, nonasymptotic
confidence sequences", Ann. Statist. 49(2)). A fixed-n interval (``stats.clopper_pearson_upper``)
checked after every batch loses its level: it is a baseline for a sample size planned in advance.

Method: the beta-binomial (conjugate) mixture martingale of Robbins (1970, "Statistical methods
related to the law of the iterated logarithm", Ann. Math. Statist. 41(5)); the same construction
underlies the Monte Carlo test of Ding, Gandy & Hahn (2020, "A simple method for implementing
Monte Carlo tests", Comput. Stat. 35). After n episodes with k failures, for a null p and a prior
Beta(a, b) over alternatives q,

    M_n(p) = int q^k (1 - q)^(n - k) dBeta(q; a, b) / (p^k (1 - p)^(n - k))
           = B(a + k, b + n - k) / B(a, b) / (p^k (1 - p)^(n - k)).

Each likelihood ratio (q / p)^k ((1 - q) / (1 - p))^(n - k) is a nonnegative martingale with mean
1 under p, so their mixture is one too, and Ville's inequality gives P_p(M_n(p) >= 1/alpha for
some n) <= alpha. The CS is {p : M_n(p) < 1/alpha}. Chosen over the betting CS of Waudby-Smith &
Ramdas (2024, JRSS-B 86(1)) because it has a closed form in the counts alone (no path-dependent
bets, so batches of any size give the same answer as episode-by-episode data), is exact for
Bernoulli data and is cheap to vectorise (the betting CS suits general bounded data, where no
likelihood exists).

Sides (``side``):

* ``"two"``: the set above. log M_n is convex in p (minus the log-likelihood) with M_n(k/n) <= 1,
  so the set is an interval around the MLE; one martingale covers both ends at level alpha.
* ``"upper"`` / ``"lower"``: one-sided mixtures with the prior truncated to alternatives below
  (above) the null, q in (0, p) (q in (p, 1)), renormalised (the one-sided beta-binomial mixture
  in the spirit of Howard et al. 2021 and of confseq's ``BetaBinomialMixture(is_one_sided=True)``,
  which truncates its prior at the null the same way):

      M_n^up(p) = M_n(p) * I_p(a + k, b + n - k) / I_p(a, b)         (I the regularised beta)

  For a fixed p the truncated prior is still a fixed mixing distribution, so M^up is a test
  martingale under p; the upper bound u_n = sup {p : M_n^up(p) < 1/alpha} has P(p > u_n for some
  n) <= alpha. Measured, it is slightly tighter than the two-sided bound at 2 alpha (n = 1000,
  k = 100, alpha 0.05, Jeffreys: 0.13348 against 0.13597; two-sided at alpha: 0.13818).
  Monotonicity: M^up(p) <= 1 for p <= k/n (each ratio is <= 1 there), so [0, k/n] is never
  excluded; above k/n it increases in p -- proved for a Beta(a, 1) prior (with q = p u the
  truncated prior is u ~ Beta(a, 1) for every p, and each ratio increases in p for fixed u), and
  checked numerically for general (a, b) (``tests/test_confseq.py``); the root found by
  bracketing on [k/n, 1] is then the supremum. The verdict does not depend on it (below).
* A mixture of Betas (rows (a, b, weight)) is one more prior. Each component is truncated and
  renormalised on its own with its weight kept, so the one-sided mixture is a weighted sum of
  increasing functions of p and stays monotone.

``sequential_verdict`` tests H0: p >= delta with M^up evaluated at delta and H0': p <= delta with
M^lo at delta. Under any p >= delta each ratio (q/delta)^X ((1-q)/(1-delta))^(1-X), q < delta,
has mean 1 + (p - delta)(q - delta) / (delta (1 - delta)) <= 1: M^up(delta) is a nonnegative
supermartingale for the whole composite null, and Ville applies. Alpha is not split: each side is
tested at alpha, because given the truth at most one of the two verdicts is wrong -- "certified"
(P_fail <= delta) is wrong only if p > delta, "refuted" only if p <= delta (p = delta counts as
certified-correct, refuted-wrong) -- so P(wrong verdict) <= alpha for every p. The pair (lower,
upper) reported with it is two one-sided bounds at alpha each, i.e. a two-sided CS at 2 alpha.

Arrays broadcast; ``episodes`` n and ``failures`` k are running counts (non-decreasing in time).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from riskrl.base.stats import clopper_pearson_upper

SIDES = ("two", "upper", "lower")
# Jeffreys' prior for the interval: mass near 0 suits small failure probabilities.
DEFAULT_PRIOR = (0.5, 0.5)
# Prior strengths (a + b) of the verdict's default mixture (``verdict_prior``).
VERDICT_STRENGTHS = (5.0, 50.0, 500.0)
# Batches of a verdict evaluated at a time (``sequential_verdict``).
VERDICT_CHUNK = 32
# Verdict outcomes (``Verdict.outcome``); ``OUTCOMES[code]`` is the name.
UNDECIDED, CERTIFIED, REFUTED = 0, 1, 2
OUTCOMES = ("undecided", "certified", "refuted")
# Root-finding tolerance on p (absolute).
P_TOL = 1e-13
# Below this, log I_x(a, b) comes from a series instead of log(scipy's betainc) (``_log_betainc``).
_TAIL = 1e-250
# log M is clipped here inside the root finder (inf at p = 0 or 1 would stall the interpolation).
_LOG_CAP = 700.0


def log_mixture(episodes, failures, p, prior=DEFAULT_PRIOR, side: str = "two") -> np.ndarray:
    """log M_n(p) of the beta-binomial mixture (module docstring); arrays broadcast.

    prior: Beta(a, b) as (a, b), or a mixture of Betas as rows (a, b) or (a, b, weight).
    side "two": the full prior; "upper": prior truncated to q < p (evidence that p is too high);
    "lower": truncated to q > p (each component truncated and renormalised, its weight kept).
    At p = 0 for "upper" (p = 1 for "lower") the truncated prior is empty and the value is -inf
    (no evidence); tail masses too small for a float are handled in logs (``_log_betainc``).
    """
    from scipy.special import betaln, logsumexp, xlog1py, xlogy

    if side not in SIDES:
        raise ValueError(f"side: {side!r} is not one of {', '.join(SIDES)}")
    a, b, log_w = _prior(prior)
    n = np.asarray(episodes, dtype=float)[..., None]
    k = np.asarray(failures, dtype=float)[..., None]
    p = np.asarray(p, dtype=float)[..., None]
    post_a, post_b = a + k, b + n - k
    with np.errstate(divide="ignore", invalid="ignore"):
        out = log_w + betaln(post_a, post_b) - betaln(a, b) - xlogy(k, p) - xlog1py(n - k, -p)
        if side != "two":
            upper_tail = side == "lower"
            out = out + _log_betainc(post_a, post_b, p, upper_tail) - _log_betainc(a, b, p, upper_tail)
    out = np.where(np.isnan(out), -np.inf, out)
    if out.shape[-1] == 1:
        return out[..., 0]
    with np.errstate(divide="ignore"):
        return logsumexp(out, axis=-1)


def _log_betainc(a, b, x, upper_tail: bool):
    """log I_x(a, b) (``upper_tail``: log of 1 - I_x(a, b)), also where it underflows.

    Far in a tail, where scipy's ``betainc`` is below ``_TAIL`` (or 0), the hypergeometric series
    I_x(a, b) = x^a (1 - x)^b / (a B(a, b)) sum_j prod_{i<j} (a + b + i) x / (a + 1 + i)
    (DLMF 8.17.8 with 2F1(a + b, 1; a + 1; x)) is summed in logs by ``_tail_series``.
    (scipy's ``hyp2f1`` is not used: it returns garbage at some integer parameters, e.g.
    hyp2f1(1000, 1, 500, 0.07) < 0.)
    """
    from scipy.special import betainc, betaincc

    a, b, x = (np.array(v, dtype=float) for v in np.broadcast_arrays(a, b, x))
    value = betaincc(a, b, x) if upper_tail else betainc(a, b, x)
    with np.errstate(divide="ignore"):
        out = np.array(np.log(value), dtype=float)
    tiny = (value < _TAIL) & (x > 0) & (x < 1)
    if tiny.any():
        a_, b_, x_ = a[tiny], b[tiny], x[tiny]
        if upper_tail:  # 1 - I_x(a, b) = I_{1-x}(b, a)
            a_, b_, x_ = b_, a_, 1.0 - x_
        out[tiny] = _tail_series(a_, b_, x_)
    return out


def _tail_series(a, b, x, max_terms: int = 1_000_000):
    """log I_x(a, b) by the positive series of ``_log_betainc`` (arrays of one shape).

    Its term ratios (a + b + i) x / (a + 1 + i) fall from r0 = (a + b) x / (a + 1) towards x, so
    it converges geometrically wherever r0 < 1, which holds where I_x(a, b) is tiny (x below
    the Beta's bulk). Summed until a term is below 1e-17 of the sum.
    """
    from scipy.special import betaln, xlog1py, xlogy

    if np.any((a + b) * x >= a + 1):
        raise RuntimeError("incomplete beta: the tail series does not converge here")
    total = np.ones_like(x)
    term = np.ones_like(x)
    active = np.ones(x.shape, dtype=bool)
    for i in range(max_terms):
        term[active] *= (a[active] + b[active] + i) * x[active] / (a[active] + 1.0 + i)
        total[active] += term[active]
        active &= term > 1e-17 * total
        if not active.any():
            break
    else:
        raise RuntimeError("incomplete beta: the tail series did not converge")
    return xlogy(a, x) + xlog1py(b, -x) - np.log(a) - betaln(a, b) + np.log(total)


def confidence_sequence(
    episodes, failures, alpha: float = 0.05, prior=DEFAULT_PRIOR, side: str = "two"
) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of the CS at each (n, k); arrays broadcast, n = 0 gives (0, 1).

    side "two": P(p outside [lower, upper] for some n) <= alpha. side "one": lower from the
    "lower" mixture and upper from the "upper" one, each at alpha (P(p > upper for some n) <=
    alpha and P(p < lower for some n) <= alpha; jointly <= 2 alpha).

    Each end is a root of log M(p) = log(1/alpha), found on [0, k/n] or [k/n, 1] by Chandrupatla's
    method (``scipy.optimize.elementwise.find_root``, vectorised) to ``P_TOL``; the end of the
    final bracket on the rejected side is returned, so rounding never narrows the interval.
    """
    if side not in ("two", "one"):
        raise ValueError(f"side: {side!r} is not 'two' or 'one'")
    _check_alpha(alpha)
    n, k = _counts(episodes, failures)
    upper_side, lower_side = ("two", "two") if side == "two" else ("upper", "lower")
    return (
        _bound(n, k, alpha, prior, lower_side, upper=False),
        _bound(n, k, alpha, prior, upper_side, upper=True),
    )


def upper_bound(episodes, failures, alpha: float = 0.05, prior=DEFAULT_PRIOR) -> np.ndarray:
    """One-sided anytime-valid upper bound: P(p > upper_bound for some n) <= alpha."""
    _check_alpha(alpha)
    n, k = _counts(episodes, failures)
    return _bound(n, k, alpha, prior, "upper", upper=True)


def lower_bound(episodes, failures, alpha: float = 0.05, prior=DEFAULT_PRIOR) -> np.ndarray:
    """One-sided anytime-valid lower bound: P(p < lower_bound for some n) <= alpha."""
    _check_alpha(alpha)
    n, k = _counts(episodes, failures)
    return _bound(n, k, alpha, prior, "lower", upper=False)


def _bound(n, k, alpha, prior, side, upper):
    """One end of the CS, vectorised over the broadcast (n, k)."""
    from scipy.optimize import elementwise

    threshold = np.log(1.0 / alpha)
    # No root to find: nothing seen, or the MLE at the end of [0, 1] the bound points to.
    trivial = (n == 0) | (k == n if upper else k == 0)
    out = np.full(n.shape, 1.0 if upper else 0.0)
    todo = ~trivial
    if not todo.any():
        return out
    # Simulated runs repeat the same (n, k) many times over: solve each pair once.
    pairs, where = np.unique(np.column_stack([n[todo], k[todo]]), axis=0, return_inverse=True)
    n_, k_ = pairs[:, 0], pairs[:, 1]
    mle_ = k_ / n_

    def excess(p, n_, k_):
        # Clipped, so +inf at p = 0 or 1 is a large finite value of the right sign.
        return np.minimum(log_mixture(n_, k_, p, prior, side), _LOG_CAP) - threshold

    lo, hi = (mle_, np.ones_like(mle_)) if upper else (np.zeros_like(mle_), mle_)
    res = elementwise.find_root(
        excess, (lo, hi), args=(n_, k_), tolerances={"xatol": P_TOL, "xrtol": 0.0}, maxiter=200
    )
    xl, xr = res.bracket
    fl, fr = res.f_bracket
    # The end with excess >= 0 is rejected; it lies on the outer side of the root.
    if upper:
        root = np.where(fr >= 0, xr, np.where(fl >= 0, xl, hi))
    else:
        root = np.where(fl >= 0, xl, np.where(fr >= 0, xr, lo))
    if not np.all(res.success):
        bad = np.flatnonzero(~res.success)[0]
        raise RuntimeError(
            f"confidence bound: root finding failed at n = {n_[bad]:g}, k = {k_[bad]:g} (status "
            f"{int(res.status[bad])})"
        )
    out[todo] = root[where.ravel()]
    return out


class Verdict(NamedTuple):
    """Sequential verdicts on P_fail <= delta, one per run (the leading axes of the input).

    outcome:  (...,) int8, UNDECIDED / CERTIFIED / REFUTED (names in ``OUTCOMES``).
    episodes: (...,) int64, episodes used: at the decision, or all of them if undecided.
    batches:  (...,) int64, batches used likewise (the decision follows the last of them).
    lower:    (...,) one-sided lower bound at alpha at that point.
    upper:    (...,) one-sided upper bound at alpha at that point.
    """

    outcome: np.ndarray
    episodes: np.ndarray
    batches: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def sequential_verdict(
    failures_by_batch,
    delta: float,
    alpha: float = 0.05,
    batch_size=1,
    prior=None,
    bounds: bool = True,
) -> Verdict:
    """The first batch after which P_fail <= delta is certified or refuted, each at level alpha.

    failures_by_batch: (..., B) failures in each batch (leading axes: independent runs).
    batch_size: episodes per batch, an int or a (B,) array (the budget is their sum).
    prior: Beta(a, b) over alternatives, or mixture rows (a, b, weight); default
    ``verdict_prior(delta)``.

    Certified at the first check with M^up_n(delta) >= 1/alpha (equivalently upper < delta),
    refuted at the first with M^lo_n(delta) >= 1/alpha (lower > delta), undecided if neither
    happens within the budget. Both cannot hold at once (M^up(delta) > 1 needs k/n < delta,
    M^lo(delta) > 1 needs k/n > delta). P(wrong verdict) <= alpha for every p (module
    docstring). ``bounds=False`` skips the bounds at the stopping point (lower, upper are NaN).
    """
    _check_alpha(alpha)
    if not 0.0 < delta < 1.0:
        raise ValueError(f"delta: must be in (0, 1), got {delta!r}")
    failures = np.asarray(failures_by_batch)
    if failures.ndim == 0 or failures.shape[-1] == 0:
        raise ValueError("failures_by_batch: needs a last axis of at least one batch")
    sizes = np.broadcast_to(np.asarray(batch_size, dtype=np.int64), failures.shape[-1:])
    if (sizes <= 0).any():
        raise ValueError("batch_size: every batch must hold at least one episode")
    if (failures < 0).any() or (failures > sizes).any():
        raise ValueError("failures_by_batch: each batch's failures must lie in 0..batch_size")
    prior = verdict_prior(delta) if prior is None else prior
    n = np.cumsum(sizes)
    k = np.cumsum(failures, axis=-1)
    threshold = np.log(1.0 / alpha)
    runs_shape, n_batches = k.shape[:-1], k.shape[-1]
    k_runs = k.reshape(-1, n_batches)
    outcome = np.full(k_runs.shape[0], UNDECIDED, dtype=np.int8)
    first = np.full(k_runs.shape[0], n_batches - 1)
    open_runs = np.arange(k_runs.shape[0])
    # Batches in chunks, each only for the runs still undecided: a budget well beyond the
    # typical stopping time then costs little.
    for start in range(0, n_batches, VERDICT_CHUNK):
        stop = min(start + VERDICT_CHUNK, n_batches)
        n_chunk, k_chunk = n[start:stop], k_runs[open_runs, start:stop]
        certify, refute = _may_decide(n_chunk, k_chunk, delta, prior, threshold)
        for hits, side in ((certify, "upper"), (refute, "lower")):
            if hits.any():
                n_hit = np.broadcast_to(n_chunk, k_chunk.shape)[hits]
                hits[hits] = log_mixture(n_hit, k_chunk[hits], delta, prior, side) >= threshold
        decided = certify | refute
        hit = decided.any(axis=1)
        at = decided[hit].argmax(axis=1)
        runs = open_runs[hit]
        first[runs] = start + at
        outcome[runs] = np.where(certify[hit, at], CERTIFIED, REFUTED)
        open_runs = open_runs[~hit]
        if open_runs.size == 0:
            break
    outcome, first = outcome.reshape(runs_shape), first.reshape(runs_shape)
    episodes = n[first]
    k_at = np.take_along_axis(k, first[..., None], axis=-1)[..., 0]
    if bounds:
        lower = lower_bound(episodes, k_at, alpha, prior)
        upper = upper_bound(episodes, k_at, alpha, prior)
    else:
        lower = upper = np.full(outcome.shape, np.nan)
    return Verdict(outcome, episodes.astype(np.int64), (first + 1).astype(np.int64), lower, upper)


def _may_decide(n, k, delta: float, prior, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the one-sided tests at delta can reach ``threshold`` at all: a screen, exact in
    the direction that matters (it never drops a decisive check), so that the incomplete betas
    of ``log_mixture``'s one-sided sides are computed only there.

    Component j's one-sided martingale is its two-sided one times I_delta(a + k, b + n - k) /
    I_delta(a, b) (upper side; 1 - I for the lower side); the posterior tail is <= 1, so
    M^up(delta) <= sum_j w_j M_j(delta) / I_delta(a_j, b_j). And M^up(delta) <= 1 where
    k / n >= delta (M^lo where k / n <= delta): certified needs k / n < delta, refuted > delta.
    The bound is compared with a margin of 1e-9 in logs, far above rounding.
    """
    from scipy.special import betainc, betaln, xlog1py, xlogy

    a, b, log_w = _prior(prior)
    n = np.asarray(n, dtype=float)[..., None]
    k = np.asarray(k, dtype=float)[..., None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        two = log_w + betaln(a + k, b + n - k) - betaln(a, b) - xlogy(k, delta) - xlog1py(n - k, -delta)
        mass_below = betainc(a, b, delta)
        bound_up = np.log(np.exp(two - np.log(mass_below)).sum(axis=-1))
        bound_lo = np.log(np.exp(two - np.log1p(-mass_below)).sum(axis=-1))
    rate = k[..., 0] / n[..., 0]
    margin = threshold - 1e-9
    return (rate < delta) & ~(bound_up < margin), (rate > delta) & ~(bound_lo < margin)


def verdict_prior(delta: float, strengths=VERDICT_STRENGTHS) -> np.ndarray:
    """The verdict's default prior: an equal-weight mixture of Betas with mean delta and
    a + b = each strength, rows (a, b, weight).

    The truncated component of strength c spreads over alternatives within about
    sqrt(delta (1 - delta) / c) of delta, so the three cover margins from ~0.01 to ~0.4 of that
    scale. Measured at delta 0.1, alpha 0.05 (200 runs a margin, median episodes to a verdict,
    p = delta - m): one Beta of strength 100 needed 28,080 / 5,310 / 82 episodes at m = 0.005 /
    0.01 / 0.1, strength 10 39,840 / 7,530 / 40, this mixture 28,080 / 5,950 / 45. The mixture
    costs at most log 3 in log M against its best component, whatever the margin.
    """
    c = np.asarray(strengths, dtype=float)
    return np.column_stack([delta * c, (1.0 - delta) * c, np.full(c.size, 1.0 / c.size)])


def clopper_pearson_lower(failures, n, confidence: float = 0.95) -> np.ndarray:
    """One-sided exact lower confidence bound (fixed n): 1 - upper bound of the successes."""
    failures = np.asarray(failures, dtype=float)
    n = np.asarray(n, dtype=float)
    return 1.0 - clopper_pearson_upper(n - failures, n, confidence)


def fixed_n_episodes(p: float, delta: float, alpha: float = 0.05, power: float = 0.5, max_n=10**7) -> int:
    """Smallest n at which a fixed-n one-sided Clopper-Pearson test at level alpha reaches the
    right verdict on P_fail <= delta with probability >= power, for a true P_fail p != delta.

    The baseline a sequential test is compared with: it must know the margin |p - delta| in
    advance and may look only once. Exact: for p < delta, CP upper(k, n) < delta iff
    P(Bin(n, delta) <= k) < alpha, so the test certifies iff k <= k*(n) = ppf(alpha) - 1, and
    its power is P(Bin(n, p) <= k*(n)); symmetrically above delta. Power is not monotone in n
    (the binomial's sawtooth); this is the first n that reaches it. -1 if none up to max_n.
    """
    from scipy.stats import binom

    if p == delta:
        raise ValueError("fixed_n_episodes: p must differ from delta")
    step = 4096
    for start in range(1, int(max_n) + 1, step):
        n = np.arange(start, min(start + step, int(max_n) + 1))
        if p < delta:
            k_max = binom.ppf(alpha, n, delta) - 1  # largest k with cdf(k) < alpha
            reach = binom.cdf(k_max, n, p)
        else:
            k_min = binom.isf(alpha, n, delta) + 1  # smallest k with sf(k - 1) < alpha
            reach = binom.sf(k_min - 1, n, p)
        hit = np.flatnonzero(reach >= power)
        if hit.size:
            return int(n[hit[0]])
    return -1


def _prior(prior) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, log weight), each (m,), of a Beta prior or a mixture of m Betas."""
    arr = np.atleast_2d(np.asarray(prior, dtype=float))
    if arr.ndim != 2 or arr.shape[1] not in (2, 3) or arr.shape[0] == 0:
        raise ValueError(f"prior: (a, b) or rows (a, b[, weight]), got shape {np.shape(prior)}")
    a, b = arr[:, 0], arr[:, 1]
    w = arr[:, 2] if arr.shape[1] == 3 else np.ones(arr.shape[0])
    if not (np.all(a > 0) and np.all(b > 0) and np.all(np.isfinite(arr))):
        raise ValueError(f"prior: Beta(a, b) needs finite a, b > 0, got {prior!r}")
    if arr.shape[1] == 3 and not (np.all(w > 0) and abs(w.sum() - 1.0) < 1e-9):
        raise ValueError(f"prior: mixture weights must be > 0 and sum to 1, got {w.tolist()}")
    if arr.shape[1] == 2:
        w = w / w.size
    return a, b, np.log(w)


def _check_alpha(alpha: float) -> None:
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha: must be in (0, 1), got {alpha!r}")


def _counts(episodes, failures) -> tuple[np.ndarray, np.ndarray]:
    n, k = np.broadcast_arrays(np.asarray(episodes, dtype=float), np.asarray(failures, dtype=float))
    if (n < 0).any() or (k < 0).any() or (k > n).any():
        raise ValueError("counts: need 0 <= failures <= episodes")
    return n.astype(float, copy=True), k.astype(float, copy=True)
