"""Modified Q-learning (Algorithm 1) on the grid world, many runs in parallel."""

from __future__ import annotations

import numpy as np
from numba import prange

from riskrl.algorithms.common import (
    OUTCOME_FAIL,
    OUTCOME_GOAL,
    OUTCOME_TIMEOUT,
    EpisodeLog,
    RewardSpec,
    TrainSpec,
    empty_log,
    interleaved,
)
from riskrl.base.jit import jit_parallel
from riskrl.base.rng import draw, load, store
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, GridModel, grid_step


@jit_parallel
def _q_learning(model, rewards, eta, schedule, settings, rng, q, log):
    """Algorithm 1 for every run r (one eta, one seed) in parallel.

    model: GridModel. rewards: RewardSpec. eta: (R,) per run. schedule: (2, episodes) epsilon
    and alpha per episode. settings: TrainSpec (max_weight unused). rng: (R, 4) uint64 SFC64
    states, advanced in place. q: (R, S, A) initial Q (zero at terminal states), updated in
    place. log: EpisodeLog written in place.
    """
    step_cost = rewards.step_cost
    goal_reward = rewards.goal_reward
    gamma = settings.gamma
    max_steps = settings.max_steps
    log_every = settings.log_every
    episodes = schedule.shape[1]
    # Bind outputs to locals: Numba (0.68) loses writes made through a NamedTuple attribute
    # inside a prange body (tests/test_grid_kernels.py guards this).
    counts, steps_log, ret_log, q_start = log.counts, log.steps, log.ret, log.q_start
    start = model.start
    next_state, cdf, kinds = model.next_state, model.cdf, model.kind
    n_actions = q.shape[2]
    for r in prange(q.shape[0]):
        qr = q[r]
        rs = load(rng, r)
        eta_r = eta[r]
        for ep in range(episodes):
            epsilon = schedule[0, ep]
            alpha = schedule[1, ep]
            s = start
            t = 0
            ret = 0.0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                # Line 5, epsilon-greedy with the draws of common.epsilon_greedy. The argmax is
                # written out here: as a call it costs ~20% of the step (measured, make bench).
                rs, u = draw(rs)
                if u < epsilon:
                    rs, u = draw(rs)
                    a = int(u * n_actions)
                else:
                    a = 0
                    best = qr[s, 0]
                    for b in range(1, n_actions):
                        if qr[s, b] > best:
                            a = b
                            best = qr[s, b]
                rs, u = draw(rs)
                s2 = grid_step(next_state, cdf, s, a, u)  # line 6
                t += 1
                kind = kinds[s2]
                if kind == CELL_SAFE:  # line 16
                    step_reward = -step_cost
                    best = qr[s2, 0]
                    for b in range(1, n_actions):
                        best = max(best, qr[s2, b])
                    target = step_reward + gamma * best
                elif kind == CELL_GOAL:  # line 8
                    step_reward = -step_cost + goal_reward
                    target = step_reward
                    outcome = OUTCOME_GOAL
                else:  # line 12: entered an unsafe state
                    step_reward = -step_cost - eta_r
                    target = step_reward
                    outcome = OUTCOME_FAIL
                qr[s, a] += alpha * (target - qr[s, a])
                ret += step_reward
                if kind != CELL_SAFE:
                    break
                s = s2
            block = ep // log_every
            counts[r, block, outcome] += 1
            steps_log[r, block] += t
            ret_log[r, block] += ret
            if ep == episodes - 1 or (ep + 1) % log_every == 0:
                for b in range(n_actions):
                    q_start[r, block, b] = qr[start, b]
        store(rng, r, rs)


def q_learning(
    model: GridModel,
    rewards: RewardSpec,
    eta: np.ndarray,
    epsilon: np.ndarray,
    alpha: np.ndarray,
    settings: TrainSpec,
    rng: np.ndarray,
) -> tuple[np.ndarray, EpisodeLog]:
    """Train ``len(eta)`` runs; returns Q of shape (R, S, A) and the EpisodeLog.

    ``rng`` (R, 4) is copied, not advanced. Runs are dealt out over threads by
    ``interleaved(eta)``; the results do not depend on it.
    """
    n_runs = len(eta)
    if rng.shape != (n_runs, 4) or epsilon.shape != alpha.shape:
        raise ValueError("rng must be (R, 4) and epsilon, alpha of equal length")
    n_states, n_actions = model.next_state.shape[:2]
    q = np.zeros((n_runs, n_states, n_actions))
    settings = settings.typed()
    log = empty_log(n_runs, len(epsilon), settings.log_every, n_actions)
    schedule = np.ascontiguousarray(np.stack([epsilon, alpha]))
    eta = np.asarray(eta, float)
    order = interleaved(eta)
    _q_learning(model, rewards.typed(), eta[order], schedule, settings, rng[order], q, log)
    inverse = np.argsort(order)
    q, log = q[inverse], EpisodeLog(*(a[inverse] for a in log))
    return q, log


def greedy_policy(q: np.ndarray) -> np.ndarray:
    """Greedy actions (ties to the lowest index), shape q.shape[:-1]."""
    return np.argmax(q, axis=-1)
