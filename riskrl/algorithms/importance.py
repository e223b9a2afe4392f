"""Importance sampling of P_fail on a tabular model, with exact likelihood ratios.

The proposal "raises the slip": in every (s, a) row it draws the successor slot k from

    q_k = (1 - beta) p_k + beta / n(s, a)   for p_k > 0 (n(s, a): the size of p's support), else 0,

so q has p's support and the per-step ratio q_k / p_k is exact. Each episode is drawn from the
*defensive mixture* (Hesterberg 1995, "Weighted average importance sampling and defensive mixture
distributions", Technometrics 37(2)): from p with probability eps, else from q. Both log p and
log q of the realised path are tracked whichever generated it, so its weight is

    L = p(tau) / ((1 - eps) q(tau) + eps p(tau)) = 1 / ((1 - eps) exp(log q - log p) + eps) <= 1 / eps,

and X = L * 1{event} lies in [0, 1 / eps] with E[X] = P(event) exactly (the event: failure, or
failure or timeout under ``timeout: fail``). The start state is drawn from the nominal start
distribution (ratio 1). Probabilities are the differences of the model's cdf rows, which is what
``mc.py``'s sampler draws from, so the ratio is exact for the sampler itself.

``beta`` is tuned by the cross-entropy method (Rubinstein & Kroese 2004; de Boer, Kroese, Mannor &
Rubinstein 2005, "A tutorial on the cross-entropy method", Ann. Oper. Res. 134): ``ce_update``
maximises sum_i W_i 1{event_i} sum_steps log q_beta(step) over pilot episodes, which needs only the
weighted slot counts the kernel returns (``ISRollouts.slots``).

Continuous world (``continuous_rollouts``, ``cross_entropy_kappa``): the proposal scales the Gaussian
step noise by kappa >= 1 (exact Gaussian ratio per draw), the same defensive mixture, the CE
update of kappa in closed form. No sure bound below 1 / eps is computed there (an event path with
near-zero noise has q / p ~ kappa^(-2T)), so its X is only known to lie in [0, 1 / eps].

RNG conventions as ``mc.py``: one SFC64 stream per run, advanced in place; one uniform for the
generator of an episode (p or q), one for the start where there are several, one per step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT
from riskrl.algorithms.features import FeatureSpec
from riskrl.algorithms.mc import _greedy_at  # the greedy action of Monte Carlo's continuous kernel
from riskrl.base.jit import jit_parallel
from riskrl.base.rng import ZIG, draw, load, normal, store
from riskrl.envs.continuous import ContinuousModel, classify, move
from riskrl.envs.finite import CELL_GOAL, CELL_SAFE, FiniteModel, as_finite
from riskrl.envs.grid import GridModel

BETA_MAX = 0.999  # the CE search's upper end (beta = 1 is the uniform proposal; kept off it)


class ISRollouts(NamedTuple):
    """Per-run results of ``is_rollouts``.

    x:      (R, E) float64, X_i = L_i * 1{event_i} of episode i, in [0, 1 / eps].
    counts: (R, 3) int64, episodes ending at goal / unsafe / step cap (as sampled, not weighted).
    steps:  (R,) int64 total steps.
    slots:  (S, A, K) float64, sum over runs and event episodes of L_i * (times slot k was drawn
            at (s, a)); zeros unless asked for (the CE update's statistics).
    """

    x: np.ndarray
    counts: np.ndarray
    steps: np.ndarray
    slots: np.ndarray


def nominal_prob(model: GridModel | FiniteModel) -> np.ndarray:
    """(S, A, K) the probabilities the sampler draws with: differences of the cdf rows."""
    m = as_finite(model)
    return np.diff(m.cdf, axis=-1, prepend=0.0)


def proposal(p: np.ndarray, beta: float) -> np.ndarray:
    """(S, A, K) q = (1 - beta) p + beta * uniform over p's support, row by row."""
    support = p > 0
    n = np.maximum(support.sum(axis=-1, keepdims=True), 1)
    return np.where(support, (1.0 - beta) * p + beta / n, 0.0)


@jit_parallel
def _is_rollouts(arrays, policy, eps, event_timeout, max_steps, rng, x, counts, steps, slot_rows):
    """Episodes from the defensive mixture for every run r in parallel (module docstring).

    arrays: (next_state (S, A, K), p_cdf, q_cdf (S, A, K), log_ratio (S, A, K) = log q - log p
    (0 where p = 0), kind (S,), starts (n,), start_cdf (n,)). policy: (R, S) int64.
    rng (R, 4) advanced in place. x (R, E), counts (R, 3), steps (R,): zero, written in place.
    slot_rows: (R, max_steps) int64 scratch when the CE statistics are wanted, else (R, 0); the
    flat slot index (s * A + a) * K + k of each step, to be weighted once the episode ends.
    Returns per-run (R, S * A * K) weighted slot counts (zeros without scratch).
    """
    next_state, p_cdf, q_cdf, log_ratio, kinds, starts, start_cdf = arrays
    n_actions, n_slots = next_state.shape[1], next_state.shape[2]
    track = slot_rows.shape[1] > 0
    n_flat = next_state.shape[0] * n_actions * n_slots if track else 0
    stats = np.zeros((policy.shape[0], n_flat))
    for r in prange(policy.shape[0]):
        pr = policy[r]
        rs = load(rng, r)
        run_steps = 0
        for i in range(x.shape[1]):
            rs, u = draw(rs)
            cdf = p_cdf if u < eps else q_cdf
            s = starts[0]
            if starts.size > 1:
                rs, u = draw(rs)
                j = 0
                while j < starts.size - 1 and u >= start_cdf[j]:
                    j += 1
                s = starts[j]
            log_r = 0.0
            t = 0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                a = pr[s]
                rs, u = draw(rs)
                k = 0
                while k < n_slots - 1 and u >= cdf[s, a, k]:
                    k += 1
                log_r += log_ratio[s, a, k]
                if track:
                    slot_rows[r, t] = (s * n_actions + a) * n_slots + k
                s = next_state[s, a, k]
                t += 1
                kind = kinds[s]
                if kind != CELL_SAFE:
                    outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                    break
            counts[r, outcome] += 1
            run_steps += t
            if outcome == OUTCOME_FAIL or (event_timeout and outcome == OUTCOME_TIMEOUT):
                weight = 1.0 / ((1.0 - eps) * np.exp(log_r) + eps)
                x[r, i] = weight
                if track:
                    for j in range(t):
                        stats[r, slot_rows[r, j]] += weight
        steps[r] = run_steps
        store(rng, r, rs)
    return stats


def is_rollouts(
    model: GridModel | FiniteModel,
    policy: np.ndarray,
    beta: float,
    eps: float,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
    timeout_fails: bool = False,
    ce_stats: bool = False,
) -> ISRollouts:
    """``episodes`` importance-sampled episodes of each run's deterministic policy (R, S).

    beta in [0, 1]: the proposal's slip (0: q = p); eps in (0, 1]: the defensive mixture's share
    of nominal episodes (1: plain Monte Carlo, X the failure indicator). rng (R, 4) (copied).
    ``timeout_fails``: a capped episode counts as the event. ``ce_stats``: fill ``slots``.
    """
    if not (0.0 <= beta <= 1.0) or not (0.0 < eps <= 1.0):
        raise ValueError(f"is_rollouts: beta {beta} must be in [0, 1], eps {eps} in (0, 1]")
    m = as_finite(model)
    p = nominal_prob(m)
    q = proposal(p, beta)
    q_cdf = np.cumsum(q, axis=-1)
    q_cdf[..., -1] = 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        log_ratio = np.where(p > 0, np.log(q) - np.log(p), 0.0)
    policy = np.ascontiguousarray(policy, dtype=np.int64)
    n_runs = policy.shape[0]
    arrays = (
        m.next_state, np.ascontiguousarray(m.cdf), q_cdf, log_ratio, m.kind, m.start_states, m.start_cdf,
    )  # fmt: skip
    x = np.zeros((n_runs, int(episodes)))
    counts = np.zeros((n_runs, 3), dtype=np.int64)
    steps = np.zeros(n_runs, dtype=np.int64)
    scratch = np.zeros((n_runs, int(max_steps) if ce_stats else 0), dtype=np.int64)
    rng = np.array(rng, dtype=np.uint64)
    stats = _is_rollouts(arrays, policy, float(eps), bool(timeout_fails), int(max_steps), rng, x, counts,
                         steps, scratch)  # fmt: skip
    slots = stats.sum(axis=0).reshape(p.shape) if ce_stats else np.zeros(p.shape)
    return ISRollouts(x, counts, steps, slots)


def ce_objective(slots: np.ndarray, p: np.ndarray, beta: float) -> float:
    """sum_{s,a,k} slots * log q_beta(k | s, a): the CE objective (concave in beta)."""
    q = proposal(p, beta)
    used = slots > 0
    return float((slots[used] * np.log(q[used])).sum())


def ce_update(slots: np.ndarray, p: np.ndarray) -> float:
    """The beta in [0, BETA_MAX] that maximises ``ce_objective`` (bounded 1-D search; the
    objective is a sum of logs of functions affine in beta, so concave: one maximum)."""
    if not (slots > 0).any():
        raise ValueError("ce_update: no event in the pilot")
    from scipy.optimize import minimize_scalar  # deferred: scipy.optimize costs ~0.5 s at start

    res = minimize_scalar(
        lambda b: -ce_objective(slots, p, b), bounds=(0.0, BETA_MAX), method="bounded",
        options={"xatol": 1e-6},
    )  # fmt: skip
    return float(res.x)


class CETuning(NamedTuple):
    """The pilot: beta after each iteration (``betas[0]`` the start), the events seen at each."""

    beta: float
    betas: list[float]
    events: list[int]
    episodes: int  # per iteration and run
    runs: int


def cross_entropy(
    model: GridModel | FiniteModel,
    policy: np.ndarray,
    eps: float,
    episodes: int,
    max_steps: int,
    streams: np.ndarray,
    timeout_fails: bool = False,
    beta0: float = 0.9,
) -> CETuning:
    """Tune beta for one policy (S,): I pilot rounds of ``episodes`` episodes on each of
    ``streams`` (I, R, 4): round t draws from the mixture at beta_t and sets beta_{t+1} by
    ``ce_update`` on its event episodes (weights W_i = L_i w.r.t. the nominal model). A round
    with no event raises beta half-way to ``BETA_MAX`` instead (the multilevel idea: push until
    events occur)."""
    policy = np.repeat(np.asarray(policy, dtype=np.int64)[None], streams.shape[1], axis=0)
    p = nominal_prob(model)
    beta, betas, events = float(beta0), [float(beta0)], []
    for t in range(streams.shape[0]):
        got = is_rollouts(model, policy, beta, eps, episodes, max_steps, streams[t], timeout_fails, True)
        n_event = int((got.x > 0).sum())
        events.append(n_event)
        beta = ce_update(got.slots, p) if n_event else 0.5 * (beta + BETA_MAX)
        betas.append(beta)
    return CETuning(beta, betas, events, int(episodes), int(streams.shape[1]))


def max_weight(
    model: GridModel | FiniteModel,
    policy: np.ndarray,
    beta: float,
    eps: float,
    max_steps: int,
    timeout_fails: bool = False,
) -> float:
    """The largest X = L * 1{event} any episode can give: 1 / ((1 - eps) r_min + eps), r_min the
    smallest q(tau) / p(tau) over event paths of at most ``max_steps`` steps from a start state
    (0 when no path reaches the event). A bound that holds surely, often far below 1 / eps (an
    event path must take many raised slips, each with q / p > 1): it is what the betting
    confidence sequence is scaled by.

    Exact min-plus dynamic programming over the remaining steps on (S,) values of log r; the
    result is raised by 1e-9 relative, for the kernel summing the same logs in another order.
    """
    m = as_finite(model)
    p = nominal_prob(m)
    q = proposal(p, beta)
    policy = np.asarray(policy, dtype=np.int64)
    states = np.arange(len(policy))
    rows = (states, policy)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_ratio = np.where(p > 0, np.log(q) - np.log(p), np.inf)[rows]  # (S, K); inf: never drawn
    succ = m.next_state[rows]  # (S, K)
    safe = m.kind == CELL_SAFE
    terminal = np.where(m.kind == CELL_GOAL, np.inf, 0.0)  # entering an unsafe state: the event
    value = np.where(safe, 0.0 if timeout_fails else np.inf, terminal)  # no step left
    for _ in range(int(max_steps)):
        after = np.where(safe, value, terminal)
        value = np.where(safe, (log_ratio + after[succ]).min(axis=1), terminal)
    best = float(value[m.start_states].min())
    if not np.isfinite(best):
        return 0.0
    return (1.0 + 1e-9) / ((1.0 - eps) * np.exp(best) + eps)


# --------------------------------------------------------------------------------------------
# Continuous world: the Gaussian step noise scaled by kappa >= 1


class ContinuousRollouts(NamedTuple):
    """Per-run results of ``continuous_rollouts``: x (R, E), counts (R, 3), steps (R,) as
    ``ISRollouts``; ce (2,): sum over event episodes of L_i * (sum of squared noise draws) and of
    L_i * (number of draws), the CE update's statistics."""

    x: np.ndarray
    counts: np.ndarray
    steps: np.ndarray
    ce: np.ndarray


@jit_parallel
def _continuous_rollouts(
    model, spec, weights, kappa, eps, event_timeout, max_steps, rng, x, counts, steps, ce
):
    """Episodes of the greedy policy of weights[r] from the defensive mixture of the nominal
    noise N(0, noise_std^2) and the proposal N(0, (kappa noise_std)^2) per coordinate, for every
    run r in parallel. The standard-normal draws z become n = z (nominal) or n = kappa z; per
    coordinate log q(n) - log p(n) = -log kappa + n^2 (1 - 1 / kappa^2) / 2. ce (R, 2) zero."""
    box, obstacles, goals, moves = model.box, model.obstacles, model.goals, model.moves
    noise_std, segment = model.noise_std, model.segment
    zig = ZIG
    log_kappa = np.log(kappa)
    half_gap = 0.5 * (1.0 - 1.0 / (kappa * kappa))
    for r in prange(weights.shape[0]):
        wr = weights[r]
        rs = load(rng, r)
        q = np.empty(wr.shape[0])
        run_steps = 0
        for i in range(x.shape[1]):
            rs, u = draw(rs)
            scale = 1.0 if u < eps else kappa
            px = model.start[0]
            py = model.start[1]
            t = 0
            sum_sq = 0.0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                a = _greedy_at(spec, wr, px, py, q)
                rs, z1 = normal(rs, zig)
                rs, z2 = normal(rs, zig)
                n1 = scale * z1
                n2 = scale * z2
                sum_sq += n1 * n1 + n2 * n2
                x2, y2 = move(moves, noise_std, px, py, a, n1, n2)
                kind = classify(box, obstacles, goals, segment, px, py, x2, y2)
                t += 1
                if kind != CELL_SAFE:
                    outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                    break
                px = x2
                py = y2
            counts[r, outcome] += 1
            run_steps += t
            if outcome == OUTCOME_FAIL or (event_timeout and outcome == OUTCOME_TIMEOUT):
                log_r = -2.0 * t * log_kappa + half_gap * sum_sq
                weight = 1.0 / ((1.0 - eps) * np.exp(log_r) + eps)
                x[r, i] = weight
                ce[r, 0] += weight * sum_sq
                ce[r, 1] += weight * 2.0 * t
        steps[r] = run_steps
        store(rng, r, rs)


def continuous_rollouts(
    model: ContinuousModel,
    spec: FeatureSpec,
    weights: np.ndarray,
    kappa: float,
    eps: float,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
    timeout_fails: bool = False,
) -> ContinuousRollouts:
    """``episodes`` importance-sampled episodes of each run's greedy policy (weights (R, A, F)),
    the noise scaled by ``kappa`` >= 1 in proposal episodes; rng (R, 4) (copied). X = L * 1{event}
    in [0, 1 / eps], E[X] = P(event) exactly (module docstring)."""
    if not (kappa >= 1.0) or not (0.0 < eps <= 1.0):
        raise ValueError(f"continuous_rollouts: kappa {kappa} must be >= 1, eps {eps} in (0, 1]")
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    n_runs = weights.shape[0]
    x = np.zeros((n_runs, int(episodes)))
    counts = np.zeros((n_runs, 3), dtype=np.int64)
    steps = np.zeros(n_runs, dtype=np.int64)
    ce = np.zeros((n_runs, 2))
    rng = np.array(rng, dtype=np.uint64)
    args = (float(kappa), float(eps), bool(timeout_fails), int(max_steps))
    _continuous_rollouts(model, spec, weights, *args, rng, x, counts, steps, ce)
    return ContinuousRollouts(x, counts, steps, ce.sum(axis=0))


def cross_entropy_kappa(
    model: ContinuousModel,
    spec: FeatureSpec,
    weights: np.ndarray,
    eps: float,
    episodes: int,
    max_steps: int,
    streams: np.ndarray,
    timeout_fails: bool = False,
    kappa0: float = 2.0,
) -> CETuning:
    """Tune kappa for one policy (weights (A, F)) as ``cross_entropy`` tunes beta: round t draws
    at kappa_t; the CE maximiser of sum_i W_i sum_draws log N(n; 0, kappa^2) is closed-form,
    kappa^2 = sum_i W_i sum n^2 / sum_i W_i (number of draws), kept >= 1. A round with no event
    multiplies kappa by 1.5. ``CETuning.beta`` holds kappa."""
    runs = np.repeat(np.asarray(weights, dtype=np.float64)[None], streams.shape[1], axis=0)
    kappa, kappas, events = float(kappa0), [float(kappa0)], []
    for t in range(streams.shape[0]):
        got = continuous_rollouts(
            model, spec, runs, kappa, eps, episodes, max_steps, streams[t], timeout_fails
        )
        n_event = int((got.x > 0).sum())
        events.append(n_event)
        kappa = max(1.0, float(np.sqrt(got.ce[0] / got.ce[1]))) if n_event else 1.5 * kappa
        kappas.append(kappa)
    return CETuning(kappa, kappas, events, int(episodes), int(streams.shape[1]))
