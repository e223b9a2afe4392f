"""Anytime-valid tests and confidence sequences for the mean of a bounded variable, by betting.

Waudby-Smith & Ramdas (2024), "Estimating means of bounded random variables by betting", JRSS-B
86(1): for X_i in [0, B] with mean mu, scaled to y_i = X_i / B in [0, 1] and m' = m / B,

    K+_t(m) = prod_{i <= t} (1 + lam+_i (y_i - m'))    (a supermartingale when mu <= m)
    K-_t(m) = prod_{i <= t} (1 - lam-_i (y_i - m'))    (a supermartingale when mu >= m)

with *predictable* bets (lam_i fixed by y_1 .. y_{i-1}): by Ville's inequality each crosses 1 / alpha
at some t with probability <= alpha under its null, whenever one looks. So at m = delta:
K- >= 1 / alpha certifies mu < delta, K+ >= 1 / alpha refutes mu <= delta (each wrong with
probability <= alpha). The bets are WSR's predictable plug-in (their eq. 26, with log(1 / alpha)
for a one-sided test): lam_t = sqrt(2 log(1 / alpha) / (sigma2_{t-1} t log(1 + t))), sigma2 the
running variance about the running mean (priors 1/4 and 1/2), truncated at ``C`` / (1 - m') for
K- and ``C`` / m' for K+ (so no factor reaches 0).

The bound B must hold surely: it sets the pace. A test at m can never grow faster than by a
factor 1 + C m' / (1 - m') per observation, so certifying mu < delta takes at least
~ B log(1 / alpha) / (C (delta - mu)) observations, however small the variance.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange

from riskrl.base.confseq import CERTIFIED, REFUTED, UNDECIDED  # the verdict codes, as there
from riskrl.base.jit import jit_parallel

C = 0.75  # WSR's truncation of the bets (they suggest 1/2 or 3/4)
NEVER = -1


@jit_parallel
def _crossings(x, bound, m, log_level, c, first):
    """First index t at which K-_t(m_r) (column 0) and K+_t(m_r) (column 1) reach exp(log_level),
    for every run r in parallel; NEVER where they do not. x (R, n) in [0, bound[r]]; m (R,).
    A null m >= bound (mu >= m is impossible): K- at index 0; m <= 0 (mu <= m is only mu = 0):
    K+ never rejects it."""
    for r in prange(x.shape[0]):
        first[r, 0] = NEVER
        first[r, 1] = NEVER
        b = bound[r]
        if m[r] >= b:
            first[r, 0] = 0
        mm = m[r] / b if b > 0 else 1.0
        cap_minus = c / (1.0 - mm) if mm < 1.0 else 0.0
        cap_plus = c / mm if mm > 0.0 else 0.0
        log_minus = 0.0
        log_plus = 0.0
        total = 0.0
        sq = 0.25
        for t in range(x.shape[1]):
            sigma2 = sq / (t + 1)
            lam = math.sqrt(2.0 * log_level / (sigma2 * (t + 1) * math.log(t + 2.0)))
            y = x[r, t] / b if b > 0 else 0.0
            if first[r, 0] == NEVER:
                lm = min(lam, cap_minus)
                log_minus += math.log1p(-lm * (y - mm))
                if log_minus >= log_level:
                    first[r, 0] = t
            if first[r, 1] == NEVER:
                lp = min(lam, cap_plus)
                log_plus += math.log1p(lp * (y - mm))
                if log_plus >= log_level:
                    first[r, 1] = t
            total += y
            mean = (0.5 + total) / (t + 2)
            sq += (y - mean) * (y - mean)


def crossings(x: np.ndarray, bound, m, alpha: float, c: float = C) -> np.ndarray:
    """(R, 2) int64: the first episode index at which the test of mu >= m (column 0, certifies
    mu < m) and of mu <= m (column 1, refutes) rejects at level alpha, NEVER (-1) if not.
    x: (R, n) or (n,) observations in [0, bound]; bound, m: scalars or (R,)."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    n_runs = x.shape[0]
    bound = np.broadcast_to(np.asarray(bound, dtype=np.float64), (n_runs,)).copy()
    m = np.broadcast_to(np.asarray(m, dtype=np.float64), (n_runs,)).copy()
    if (x < 0).any() or (x > bound[:, None]).any():
        raise ValueError("betting: an observation lies outside [0, bound]")
    first = np.empty((n_runs, 2), dtype=np.int64)
    _crossings(np.ascontiguousarray(x), bound, m, float(math.log(1.0 / alpha)), float(c), first)
    return first


class BetVerdict(NamedTuple):
    """Per run: ``outcome`` 0 undecided / 1 certified / 2 refuted (``confseq``'s codes) and
    ``index`` the deciding episode (NEVER if undecided)."""

    outcome: np.ndarray
    index: np.ndarray


def verdict(x: np.ndarray, bound, delta: float, alpha: float, c: float = C) -> BetVerdict:
    """The sequential verdict on mu <= delta: the first of the two tests at m = delta to reject
    (certified: mu >= delta rejected; refuted: mu <= delta rejected). Both at the same episode
    cannot happen (the factors move in opposite directions)."""
    first = crossings(x, bound, delta, alpha, c)
    big = np.iinfo(np.int64).max
    cert = np.where(first[:, 0] == NEVER, big, first[:, 0])
    ref = np.where(first[:, 1] == NEVER, big, first[:, 1])
    outcome = np.where(cert < ref, CERTIFIED, np.where(ref < cert, REFUTED, UNDECIDED)).astype(np.int8)
    index = np.where(outcome == UNDECIDED, NEVER, np.minimum(cert, ref))
    return BetVerdict(outcome, index)


def bounds(x: np.ndarray, bound: float, alpha: float, c: float = C, tol: float = 1e-4) -> tuple[float, float]:
    """(lower, upper) of the confidence sequence after all of x (n,): the m that K+ resp. K- has
    rejected at some time, found by bisection over m in [0, bound] to a relative ``tol`` of the
    bracket (each side at level alpha). The rejected sets are taken to be intervals [0, lower)
    and (upper, bound] (bisection's assumption; WSR find the roots the same way)."""
    x = np.asarray(x, dtype=np.float64)[None]

    def rejected(m: float, side: int) -> bool:
        return bool(crossings(x, bound, m, alpha, c)[0, side] != NEVER)

    lo, hi = 0.0, float(bound)  # lower bound: largest m rejected by K+
    if not rejected(1e-12 * bound, 1):  # not even m ~ 0: the lower bound is 0
        lower = 0.0
    else:
        while hi - lo > tol * max(lo, 1e-300) and hi - lo > 1e-300:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if rejected(mid, 1) else (lo, mid)
        lower = lo
    lo, hi = 0.0, float(bound)  # upper bound: smallest m rejected by K-
    if not rejected(hi * (1.0 - 1e-12), 0):
        return lower, float(bound)
    while hi - lo > tol * max(hi, 1e-300) and hi - lo > 1e-300:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if rejected(mid, 0) else (mid, hi)
    return lower, hi
