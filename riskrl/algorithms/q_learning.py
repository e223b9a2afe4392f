"""Modified Q-learning (Algorithm 1) on the grid world, many runs in parallel."""

from __future__ import annotations

import numpy as np
from numba import prange

from riskrl.algorithms.common import (
    OUTCOME_FAIL,
    OUTCOME_GOAL,
    OUTCOME_TIMEOUT,
    ChunkedRuns,
    Chunker,
    EpisodeLog,
    RewardSpec,
    TrainSpec,
    copy_blocks,
    empty_log,
)
from riskrl.base.jit import jit_parallel
from riskrl.base.rng import draw, load, store
from riskrl.envs.finite import (
    FiniteModel,
    kernel_form,
    model_step,
    n_actions,
    n_starts,
    start_arrays,
    start_from,
)
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, GridModel


@jit_parallel
def _q_learning(model, rewards, eta, schedule, settings, rng, q, log):
    """Algorithm 1 for every run r (one eta, one seed) in parallel.

    model: GridModel or FiniteModel in ``envs.finite.kernel_form``. rewards: RewardSpec. eta: (R,) per run.
    schedule: (2, episodes) epsilon and alpha per episode. settings: TrainSpec (max_weight
    unused). rng: (R, 4) uint64 SFC64 states, advanced in place. q: (R, S, A) initial
    Q (zero at terminal states), updated in place. log: EpisodeLog written in place.

    Speed (episodes average ~5 steps, so per-episode work counts as much as per-step work):
    for a grid the action count is the constant 4 and the successor draw is written out for 3
    successors (``envs.finite``'s helpers, compiled per model type); the
    RNG state and the current log block's totals stay in registers, written once per block.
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
    starts, start_cdf, _ = start_arrays(model)
    for r in prange(q.shape[0]):
        n_act = n_actions(model, next_state)  # in the loop: a constant for a grid (unrolled argmax)
        qr = q[r]
        rs = load(rng, r)
        eta_r = eta[r]
        block = 0
        in_block = 0  # counters, not ep // log_every: integer division is slow
        n_goal = 0
        n_fail = 0
        n_timeout = 0
        block_steps = 0
        block_ret = 0.0
        for ep in range(episodes):
            epsilon = schedule[0, ep]
            alpha = schedule[1, ep]
            s = start
            if n_starts(model, starts) > 1:  # a start distribution: one draw (a grid has one start)
                rs, u = draw(rs)
                s = start_from(model, starts, start_cdf, u)
            t = 0
            ret = 0.0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                # Line 5, epsilon-greedy with the draws of common.epsilon_greedy. The argmax is
                # written out here: as a call it costs ~20% of the step (measured, make bench).
                rs, u = draw(rs)
                if u < epsilon:
                    rs, u = draw(rs)
                    a = int(u * n_act)
                else:
                    a = 0
                    best = qr[s, 0]
                    for b in range(1, n_act):
                        if qr[s, b] > best:
                            a = b
                            best = qr[s, b]
                rs, u = draw(rs)
                s2 = model_step(model, next_state, cdf, s, a, u)  # line 6
                t += 1
                kind = kinds[s2]
                if kind == CELL_SAFE:  # line 16
                    step_reward = -step_cost
                    best = qr[s2, 0]
                    for b in range(1, n_act):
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
            if outcome == OUTCOME_GOAL:
                n_goal += 1
            elif outcome == OUTCOME_FAIL:
                n_fail += 1
            else:
                n_timeout += 1
            block_steps += t
            block_ret += ret  # the same sum, in the same order, as adding to ret_log[r, block]
            in_block += 1
            if in_block == log_every or ep == episodes - 1:
                counts[r, block, OUTCOME_GOAL] = n_goal
                counts[r, block, OUTCOME_FAIL] = n_fail
                counts[r, block, OUTCOME_TIMEOUT] = n_timeout
                steps_log[r, block] = block_steps
                ret_log[r, block] = block_ret
                for b in range(n_act):
                    q_start[r, block, b] = qr[start, b]
                block += 1
                in_block = 0
                n_goal = 0
                n_fail = 0
                n_timeout = 0
                block_steps = 0
                block_ret = 0.0
        store(rng, r, rs)


class QLearner(ChunkedRuns):
    """Q-learning runs kept in place between chunks of episodes: every run's Q table, random
    stream and schedule position survive from one ``run`` call to the next, so any chunking
    gives the same results as one call. Used by ``q_learning`` (progress display) and by the
    online multipliers (``algorithms.multipliers``: eta changes between chunks).

    ``rng`` (R, 4) is copied, not advanced. Runs are dealt out over threads by
    ``interleaved(group)``; the results do not depend on it. Arrays in and out are in run order.
    """

    def __init__(self, model, rewards, epsilon, alpha, settings, rng, group):
        self.model = kernel_form(model)
        n_states, n_actions = self.model.next_state.shape[:2]
        super().__init__(rewards, epsilon, alpha, settings, rng, group, n_actions)
        self.q = np.zeros((len(group), n_states, n_actions))

    def run(self, eta: np.ndarray, first: int, last: int) -> EpisodeLog:
        """Episodes [first, last) of every run at prices ``eta`` (R,); returns their log
        blocks (``first`` a multiple of ``log_every``)."""
        eta = np.ascontiguousarray(np.asarray(eta, float)[self.order])
        if first == 0 and last == self.episodes:
            _q_learning(
                self.model, self.rewards, eta, self.schedule, self.settings, self.rng, self.q, self.log
            )
            return self.in_run_order(self.log)
        part = empty_log(len(eta), last - first, self.settings.log_every, self.n_actions)
        chunk = np.ascontiguousarray(self.schedule[:, first:last])  # C layout: one specialisation
        _q_learning(self.model, self.rewards, eta, chunk, self.settings, self.rng, self.q, part)
        copy_blocks(self.log, part, first // self.settings.log_every)
        return self.in_run_order(part)

    def greedy(self) -> np.ndarray:
        """(R, S) the greedy policy of each run now."""
        return greedy_policy(self.q[self.inverse])

    def result(self) -> tuple[np.ndarray, EpisodeLog, np.ndarray]:
        """Q tables (R, S, A), the whole EpisodeLog, diverged (R,) (never: Q-learning is bounded)."""
        inv = self.inverse
        return self.q[inv], self.in_run_order(self.log), np.zeros(len(inv), dtype=bool)


def q_learning(
    model: GridModel | FiniteModel,
    rewards: RewardSpec,
    eta: np.ndarray,
    epsilon: np.ndarray,
    alpha: np.ndarray,
    settings: TrainSpec,
    rng: np.ndarray,
    chunker: Chunker | None = None,
) -> tuple[np.ndarray, EpisodeLog]:
    """Train ``len(eta)`` runs; returns Q of shape (R, S, A) and the EpisodeLog.

    ``rng`` (R, 4) is copied, not advanced. Runs are dealt out over threads by
    ``interleaved(eta)``; the results do not depend on it. ``chunker`` runs the episodes in
    chunks (progress display); the results do not depend on it either.
    """
    eta = np.asarray(eta, float)
    learner = QLearner(model, rewards, epsilon, alpha, settings, rng, eta)
    learner.run_all(eta, chunker)
    q, log, _ = learner.result()
    return q, log


def greedy_policy(q: np.ndarray) -> np.ndarray:
    """Greedy actions (ties to the lowest index), shape q.shape[:-1]."""
    return np.argmax(q, axis=-1)
