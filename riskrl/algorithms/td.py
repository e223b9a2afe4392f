"""Modified TD(0) risk estimation (Algorithm 2, grid; Algorithm 4, continuous), many runs in parallel.

Reward 1 on entering an unsafe state, 0 otherwise, gamma = 1, so V(I) estimates P_fail (eq. 15).
An episode that reaches ``max_steps`` without terminating is handled by ``timeout_fail``:

* True (``timeout: fail``, the paper's code): the capped step is updated as if it had entered an
  unsafe state. V(I) then estimates P(unsafe or not terminated within max_steps).
* False (``timeout: exclude``): the capped step bootstraps from V(S') as usual and no failure is
  counted; V(I) then estimates the untruncated P_fail (the fixed point of the policy's Bellman
  equation), which truncation only delays.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from riskrl.algorithms.actor_critic import SPEED, speed_of
from riskrl.algorithms.common import Chunker, TDSpec, argmax_first, episode_chunks, interleaved, n_blocks
from riskrl.algorithms.features import (
    TILE,
    FeatureSpec,
    action_value,
    active_index,
    active_value,
    tile_policy_table,
)
from riskrl.base.jit import jit_parallel
from riskrl.base.rng import ZIG, draw, load, normal, store
from riskrl.envs.continuous import ContinuousModel, classify, move, move_heading
from riskrl.envs.finite import (
    FiniteModel,
    kernel_form,
    model_step,
    n_starts,
    start_arrays,
    start_from,
    start_mean,
)
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, CELL_UNSAFE, GridModel


@jit_parallel
def _td_grid(model, policy, alpha, settings, rng, v, log_v, steps):
    """Algorithm 2 for every run r in parallel.

    model: GridModel or FiniteModel in ``kernel_form``. policy: (R, S) int64 actions. alpha:
    (episodes,) step sizes. settings: TDSpec (max_weight unused). rng: (R, 4) uint64, advanced
    in place. v: (R, S) initial V (zero at terminals), updated in place. log_v: (R, L) V(I) at
    the end of each block of ``log_every`` episodes. steps: (R,) int64 total env steps taken,
    written in place. One uniform per step; the RNG state stays in registers (as in
    ``_q_learning``).
    """
    max_steps = settings.max_steps
    timeout_fail = settings.timeout_fail
    log_every = settings.log_every
    episodes = alpha.shape[0]
    next_state, cdf, kinds = model.next_state, model.cdf, model.kind
    start = model.start
    starts, start_cdf, start_prob = start_arrays(model)
    for r in prange(v.shape[0]):
        vr = v[r]
        pr = policy[r]
        rs = load(rng, r)
        run_steps = steps[r]  # continued: a run split into chunks counts as one call
        block = 0
        in_block = 0  # counters, not ep // log_every: integer division is slow
        for ep in range(episodes):
            a_ep = alpha[ep]
            s = start
            if n_starts(model, starts) > 1:  # a start distribution: one draw (a grid has one start)
                rs, u = draw(rs)
                s = start_from(model, starts, start_cdf, u)
            t = 0
            while True:
                rs, u = draw(rs)
                s2 = model_step(model, next_state, cdf, s, pr[s], u)
                t += 1
                kind = kinds[s2]
                if kind == CELL_GOAL:  # line 8
                    target = 0.0
                elif kind == CELL_UNSAFE:  # line 12
                    target = 1.0
                elif t >= max_steps and timeout_fail:
                    target = 1.0
                else:  # line 16
                    target = vr[s2]
                vr[s] += a_ep * (target - vr[s])
                if kind != CELL_SAFE or t >= max_steps:
                    break
                s = s2
            run_steps += t
            in_block += 1
            if in_block == log_every or ep == episodes - 1:
                log_v[r, block] = start_mean(model, starts, start_prob, vr, start)
                block += 1
                in_block = 0
        steps[r] = run_steps
        store(rng, r, rs)


def td_grid(
    model: GridModel | FiniteModel,
    policy: np.ndarray,
    alpha: np.ndarray,
    settings: TDSpec,
    rng: np.ndarray,
    group: np.ndarray | None = None,
    chunker: Chunker | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """TD(0) estimate of each run's P_fail: V (R, S), the V(I) trace (R, L), env steps.

    ``rng`` (R, 4) is copied, not advanced. group: e.g. each run's eta; runs are dealt out over
    threads by ``interleaved(group)`` (speed only: results do not depend on it). ``chunker``: as
    ``q_learning``'s.
    """
    settings = settings.typed()
    model = kernel_form(model)
    policy = np.ascontiguousarray(policy, dtype=np.int64)
    n_runs = policy.shape[0]
    if rng.shape != (n_runs, 4):
        raise ValueError("rng must have one (4,) state per policy")
    v = np.zeros((n_runs, policy.shape[1]))
    log_v = np.zeros((n_runs, n_blocks(len(alpha), settings.log_every)))
    steps = np.zeros(n_runs, dtype=np.int64)
    order = np.arange(n_runs) if group is None else interleaved(group)  # speed only
    policy, alpha, rng = policy[order], np.asarray(alpha, float), rng[order]
    for first, last in episode_chunks(len(alpha), chunker, settings.log_every):
        part = (
            log_v
            if (first, last) == (0, len(alpha))
            else np.zeros((n_runs, n_blocks(last - first, settings.log_every)))
        )
        _td_grid(model, policy, np.ascontiguousarray(alpha[first:last]), settings, rng, v, part, steps)
        if part is not log_v:
            b0 = first // settings.log_every
            log_v[:, b0 : b0 + part.shape[1]] = part
    inverse = np.argsort(order)
    return v[inverse], log_v[inverse], int(steps.sum())


# --------------------------------------------------------------------------------------------
# Continuous world (Algorithm 4)


@jit_parallel
def _td_continuous(model, spec, weights, alpha, settings, rng, v, log_v, steps, diverged):
    """Algorithm 4 (semi-gradient TD(0)) for every run r in parallel.

    The policy is greedy in each run's SARSA weights (R, A, F); v: (R, F) state-value weights
    over the same features, updated in place (alpha is multiplied by spec.alpha_scale).
    settings: TDSpec. rng: (R, 4) uint64. log_v: (R, L) v(I) after each block. steps: (R,)
    int64 env steps. diverged: (R,) bool, set when a weight becomes non-finite or exceeds
    settings.max_weight (the run then stops).
    Per step two rng.normal draws (n1, n2), as in ``_sarsa``.
    """
    max_steps = settings.max_steps
    timeout_fail = settings.timeout_fail
    log_every = settings.log_every
    max_weight = settings.max_weight
    episodes = alpha.shape[0]
    n_active = spec.n_active
    n_actions = weights.shape[1]
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.moves
    noise_std, segment = model.noise_std, model.segment
    x0 = model.start[0]
    y0 = model.start[1]
    zig = ZIG
    for r in prange(v.shape[0]):
        wr = weights[r]
        vr = v[r]
        rs = load(rng, r)
        idx = np.empty((3, n_active), dtype=np.int64)
        val = np.empty((3, n_active))
        q = np.empty(n_actions)
        for k in range(n_active):
            idx[2, k] = active_index(spec, k, x0, y0)
            val[2, k] = active_value(spec, k, x0, y0)
        # The policy is fixed during TD(0); with one tiling it is a table over tiles.
        tabular = spec.kind == TILE and n_active == 1
        table = tile_policy_table(spec, wr)
        stop = False
        block = 0
        in_block = 0
        for ep in range(episodes):
            a_ep = alpha[ep] * spec.alpha_scale
            x = x0
            y = y0
            cur = 2
            t = 0
            while True:
                if tabular:  # line 5: the greedy action
                    a = table[idx[cur, 0]]
                else:
                    for b in range(n_actions):
                        total = 0.0
                        for k in range(n_active):
                            total += wr[b, idx[cur, k]] * val[cur, k]
                        q[b] = total
                    a = argmax_first(q)
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
                x2, y2 = move(beta, noise_std, x, y, a, n1, n2)  # line 6
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                nxt = 1 if cur == 0 else 0
                v_s = 0.0
                for k in range(n_active):
                    v_s += vr[idx[cur, k]] * val[cur, k]
                if kind == CELL_GOAL:  # line 8
                    target = 0.0
                elif kind == CELL_UNSAFE:  # line 12
                    target = 1.0
                elif t >= max_steps and timeout_fail:
                    target = 1.0
                else:  # line 15
                    target = 0.0
                    for k in range(n_active):
                        idx[nxt, k] = active_index(spec, k, x2, y2)
                        val[nxt, k] = active_value(spec, k, x2, y2)
                        target += vr[idx[nxt, k]] * val[nxt, k]
                delta = a_ep * (target - v_s)
                for k in range(n_active):
                    j = idx[cur, k]
                    vr[j] += delta * val[cur, k]
                    if not abs(vr[j]) <= max_weight:  # also catches NaN
                        stop = True
                if stop or kind != CELL_SAFE or t >= max_steps:
                    break
                x = x2
                y = y2
                cur = nxt
            steps[r] += t
            if stop:
                diverged[r] = True
                break
            in_block += 1  # counters, not ep // log_every: integer division is slow
            if ep == episodes - 1 or in_block == log_every:
                v_start = 0.0
                for k in range(n_active):
                    v_start += vr[idx[2, k]] * val[2, k]
                log_v[r, block] = v_start
                block += 1
                in_block = 0
        store(rng, r, rs)


def td_continuous(
    model: ContinuousModel,
    spec: FeatureSpec,
    weights: np.ndarray,
    alpha: np.ndarray,
    settings: TDSpec,
    rng: np.ndarray,
    group: np.ndarray | None = None,
    chunker: Chunker | None = None,
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """Semi-gradient TD(0) estimate of each run's P_fail.

    weights: (R, A, F) SARSA weights defining the greedy policies. Returns the value weights
    (R, F), the v(I) trace (R, L) (NaN after a diverged run stopped), env steps, diverged (R,).
    group: e.g. each run's eta; runs are dealt out over threads by ``interleaved(group)`` (speed
    only: results do not depend on it). ``rng`` is copied, not advanced. ``chunker``: as
    ``q_learning``'s (a run that diverged in one chunk is not resumed in the next).
    """
    return _td_runs(_td_continuous, (model, spec), weights, alpha, settings, rng, group, chunker)


def _td_runs(kernel, fixed, weights, alpha, settings, rng, group, chunker):
    """``kernel(*fixed, weights, alpha, settings, rng, v, log_v, steps, diverged)`` over the
    episode chunks, runs dealt out by ``interleaved(group)``: the continuous TD(0) kernels' one
    wrapper (``td_continuous``, ``td_heading``)."""
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    n_runs = weights.shape[0]
    if rng.shape != (n_runs, 4) or weights.shape[2] != spec_features(fixed):
        raise ValueError("rng must be (R, 4) and weights (R, A, spec.n_features)")
    settings = settings.typed()
    v = np.zeros((n_runs, spec_features(fixed)))
    log_v = np.full((n_runs, n_blocks(len(alpha), settings.log_every)), np.nan)
    steps = np.zeros(n_runs, dtype=np.int64)
    diverged = np.zeros(n_runs, dtype=np.bool_)
    order = np.arange(n_runs) if group is None else interleaved(group)  # speed only
    weights, rng, alpha = weights[order], rng[order], np.asarray(alpha, float)
    for first, last in episode_chunks(len(alpha), chunker, settings.log_every):
        if (first, last) == (0, len(alpha)):
            kernel(*fixed, weights, alpha, settings, rng, v, log_v, steps, diverged)
            continue
        alive = np.flatnonzero(~diverged)  # a diverged run stopped for good
        part = np.full((alive.size, n_blocks(last - first, settings.log_every)), np.nan)
        sub = (rng[alive], v[alive], steps[alive], diverged[alive])
        a = np.ascontiguousarray(alpha[first:last])
        kernel(*fixed, weights[alive], a, settings, *sub[:2], part, *sub[2:])
        rng[alive], v[alive], steps[alive], diverged[alive] = sub
        b0 = first // settings.log_every
        log_v[alive, b0 : b0 + part.shape[1]] = part
    inverse = np.argsort(order)
    v, log_v, steps, diverged = v[inverse], log_v[inverse], steps[inverse], diverged[inverse]
    return v, log_v, int(steps.sum()), diverged


def spec_features(fixed: tuple) -> int:
    """The feature count of a TD kernel's fixed arguments (model, spec, ...)."""
    return fixed[1].n_features


@jit_parallel
def _td_heading(model, spec, std, weights, alpha, settings, rng, v, log_v, steps, diverged):
    """Algorithm 4 for heading policies (the actor-critic's, ``algorithms.actor_critic``):
    weights (R, 2, F), row 0 the mean heading mu(s) = u . x(s) (row 1, the critic, unused); the
    heading is mu(s) (std 0: the greedy policy) or mu(s) + std z (std > 0: the stochastic one,
    one ``normal`` for z before the noise pair). Otherwise as ``_td_continuous``: v (R, F), the
    target 1 on a failure (and at the cap with ``timeout_fail``), 0 at a goal. weights (R, 3, F):
    row 2 the speed head's mean mu_u(s), the speed logistic(mu_u(s)) or, std > 0,
    logistic(mu_u(s) + std z_u), z_u drawn after the heading's (``actor_critic.speed_of``)."""
    speed = weights.shape[1] == 3
    max_steps = settings.max_steps
    timeout_fail = settings.timeout_fail
    log_every = settings.log_every
    max_weight = settings.max_weight
    episodes = alpha.shape[0]
    n_active = spec.n_active
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.step
    noise_std, segment = model.noise_std, model.segment
    x0 = model.start[0]
    y0 = model.start[1]
    zig = ZIG
    for r in prange(v.shape[0]):
        wr = weights[r]
        vr = v[r]
        rs = load(rng, r)
        idx = np.empty((3, n_active), dtype=np.int64)
        val = np.empty((3, n_active))
        for k in range(n_active):
            idx[2, k] = active_index(spec, k, x0, y0)
            val[2, k] = active_value(spec, k, x0, y0)
        stop = False
        block = 0
        in_block = 0
        for ep in range(episodes):
            a_ep = alpha[ep] * spec.alpha_scale
            x = x0
            y = y0
            cur = 2
            t = 0
            while True:
                theta = 0.0
                for k in range(n_active):
                    theta += wr[0, idx[cur, k]] * val[cur, k]
                if std > 0.0:
                    rs, z = normal(rs, zig)
                    theta += std * z
                speed_v = 1.0  # no speed factor: move_heading at v = 1 is move_angle bit for bit
                if speed:
                    u = action_value(wr, SPEED, idx, val, cur, n_active)
                    if std > 0.0:
                        rs, z = normal(rs, zig)
                        u += std * z
                    speed_v = speed_of(u)
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
                x2, y2 = move_heading(beta, noise_std, x, y, theta, speed_v, n1, n2)
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                nxt = 1 if cur == 0 else 0
                v_s = 0.0
                for k in range(n_active):
                    v_s += vr[idx[cur, k]] * val[cur, k]
                if kind == CELL_GOAL:
                    target = 0.0
                elif kind == CELL_UNSAFE:
                    target = 1.0
                elif t >= max_steps and timeout_fail:
                    target = 1.0
                else:
                    target = 0.0
                    for k in range(n_active):
                        idx[nxt, k] = active_index(spec, k, x2, y2)
                        val[nxt, k] = active_value(spec, k, x2, y2)
                        target += vr[idx[nxt, k]] * val[nxt, k]
                delta = a_ep * (target - v_s)
                for k in range(n_active):
                    j = idx[cur, k]
                    vr[j] += delta * val[cur, k]
                    if not abs(vr[j]) <= max_weight:  # also catches NaN
                        stop = True
                if stop or kind != CELL_SAFE or t >= max_steps:
                    break
                x = x2
                y = y2
                cur = nxt
            steps[r] += t
            if stop:
                diverged[r] = True
                break
            in_block += 1
            if ep == episodes - 1 or in_block == log_every:
                v_start = 0.0
                for k in range(n_active):
                    v_start += vr[idx[2, k]] * val[2, k]
                log_v[r, block] = v_start
                block += 1
                in_block = 0
        store(rng, r, rs)


def td_heading(
    model: ContinuousModel,
    spec: FeatureSpec,
    weights: np.ndarray,
    alpha: np.ndarray,
    settings: TDSpec,
    rng: np.ndarray,
    group: np.ndarray | None = None,
    chunker: Chunker | None = None,
    std: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """Semi-gradient TD(0) estimate of P_fail of each run's heading policy (weights (R, 2, F)
    of the actor-critic): the mean heading (std 0) or the Gaussian policy N(mu(s), std^2).
    Returns as ``td_continuous``."""
    return _td_runs(_td_heading, (model, spec, float(std)), weights, alpha, settings, rng, group, chunker)
