"""Modified semi-gradient SARSA (Algorithm 3) in the continuous world, many runs in parallel.

Linear action values ``q(s, a) = w[a] . x(s)`` through :mod:`riskrl.algorithms.features`, so the
gradient is the feature vector and one update touches only the active features. Per step the
run's generator gives the noise (n1, n2) -- two :func:`riskrl.base.rng.normal` (ziggurat) draws --
and then, if the episode goes on, one epsilon-greedy draw (a second when exploring) for A_{t+1}
from S_{t+1}. The state stays in registers (``rng.load`` / ``store``). Hot code is written out
in the kernel rather than called: in Numba a call that passes arrays costs reference counting
(~15 ns here), as much as the arithmetic of a step. An episode capped at ``max_steps``
bootstraps its last update (line 17) and counts as truncated, never as a failure.

Divergence: after every update the touched weights are checked; a non-finite weight or one with
``|w| > max_weight`` stops that run (its later log blocks stay empty) and sets ``diverged[r]``.
The weights are kept as they were after that update (finite, just beyond the bound).
"""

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
    argmax_first,
    empty_log,
)
from riskrl.algorithms.features import (
    FeatureSpec,
    action_value,
    active_features,
    active_index,
    active_value,
    greedy_action,
)
from riskrl.base.jit import jit_parallel
from riskrl.base.rng import ZIG, draw, load, normal, store
from riskrl.envs.continuous import (
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    ContinuousModel,
    classify,
    move,
)


@jit_parallel
def _sarsa(model, spec, rewards, eta, schedule, settings, rng, w, log, diverged):
    """Algorithm 3 for every run r (one eta, one seed) in parallel.

    model: ContinuousModel. spec: FeatureSpec. rewards: RewardSpec. eta: (R,). schedule:
    (2, episodes) epsilon and alpha per episode (alpha is multiplied by spec.alpha_scale).
    settings: TrainSpec. rng: (R, 4) uint64 SFC64 states, advanced in place. w: (R, A, F)
    initial weights, updated in place (A = the model's action count, ``model.moves.shape[0]``).
    log: EpisodeLog written in place. diverged: (R,) bool written in place.
    """
    step_cost = rewards.step_cost
    goal_reward = rewards.goal_reward
    gamma = settings.gamma
    max_weight = settings.max_weight
    max_steps = settings.max_steps
    log_every = settings.log_every
    episodes = schedule.shape[1]
    n_active = spec.n_active
    # Hoist the model's arrays: helpers take arrays, not the NamedTuple (see envs.continuous).
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.moves
    noise_std, segment = model.noise_std, model.segment
    n_actions = beta.shape[0]
    x0 = model.start[0]
    y0 = model.start[1]
    # Bind outputs to locals: Numba (0.68) loses writes made through a NamedTuple attribute
    # inside a prange body.
    counts, steps_log, ret_log, q_start = log.counts, log.steps, log.ret, log.q_start
    zig = ZIG
    for r in prange(w.shape[0]):
        wr = w[r]
        rs = load(rng, r)  # the run's SFC64 state, kept in registers
        # Rows 0 and 1 alternate as S_t and S_{t+1}; row 2 holds the start point I.
        idx = np.empty((3, n_active), dtype=np.int64)
        val = np.empty((3, n_active))
        q = np.empty(n_actions)
        active_features(spec, x0, y0, idx, val, 2)
        block = 0
        in_block = 0
        for ep in range(episodes):
            epsilon = schedule[0, ep]
            alpha = schedule[1, ep] * spec.alpha_scale
            x = x0
            y = y0
            cur = 2
            for b in range(n_actions):
                total = 0.0
                for k in range(n_active):
                    total += wr[b, idx[cur, k]] * val[cur, k]
                q[b] = total
            rs, u = draw(rs)  # line 4, epsilon_greedy written out (see below)
            if u < epsilon:
                rs, u = draw(rs)
                a = int(u * n_actions)
            else:
                a = argmax_first(q)
            t = 0
            ret = 0.0
            outcome = OUTCOME_TIMEOUT
            stop = False
            while t < max_steps:
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
                x2, y2 = move(beta, noise_std, x, y, a, n1, n2)  # line 6
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                q_sa = 0.0
                for k in range(n_active):
                    q_sa += wr[a, idx[cur, k]] * val[cur, k]
                nxt = 1 if cur == 0 else 0
                a2 = a
                if kind == CELL_GOAL:  # line 8
                    step_reward = -step_cost + goal_reward
                    target = step_reward
                    outcome = OUTCOME_GOAL
                elif kind == CELL_UNSAFE:  # line 12
                    step_reward = -step_cost - eta[r]
                    target = step_reward
                    outcome = OUTCOME_FAIL
                else:  # lines 16-17
                    step_reward = -step_cost
                    for k in range(n_active):
                        idx[nxt, k] = active_index(spec, k, x2, y2)
                        val[nxt, k] = active_value(spec, k, x2, y2)
                    for b in range(n_actions):
                        total = 0.0
                        for k in range(n_active):
                            total += wr[b, idx[nxt, k]] * val[nxt, k]
                        q[b] = total
                    # epsilon_greedy, written out: the call costs ~25 ns per step (Numba
                    # reference counting of its array arguments), as much as the rest.
                    rs, u = draw(rs)
                    if u < epsilon:
                        rs, u = draw(rs)
                        a2 = int(u * n_actions)
                    else:
                        a2 = argmax_first(q)
                    target = step_reward + gamma * q[a2]
                delta = alpha * (target - q_sa)
                for k in range(n_active):
                    j = idx[cur, k]
                    wr[a, j] += delta * val[cur, k]
                    if not abs(wr[a, j]) <= max_weight:  # also catches NaN
                        stop = True
                ret += step_reward
                if stop or kind != CELL_SAFE:
                    break
                x = x2
                y = y2
                cur = nxt
                a = a2  # lines 18-19
            if stop:
                diverged[r] = True
                for b in range(n_actions):
                    q_start[r, block, b] = action_value(wr, b, idx, val, 2, n_active)
                break
            counts[r, block, outcome] += 1
            steps_log[r, block] += t
            ret_log[r, block] += ret
            in_block += 1  # counters, not ep // log_every: integer division is slow
            if ep == episodes - 1 or in_block == log_every:
                for b in range(n_actions):
                    q_start[r, block, b] = action_value(wr, b, idx, val, 2, n_active)
                block += 1
                in_block = 0
        store(rng, r, rs)


class SarsaLearner(ChunkedRuns):
    """SARSA runs kept in place between chunks of episodes (as ``q_learning.QLearner``, the
    shared parts in ``common.ChunkedRuns``): weights and divergence flags survive between
    ``run`` calls, and a run that diverged in one chunk is not resumed in the next.
    """

    def __init__(self, model, spec, rewards, epsilon, alpha, settings, rng, group):
        n_actions = model.moves.shape[0]
        super().__init__(rewards, epsilon, alpha, settings, rng, group, n_actions)
        self.model, self.spec = model, spec
        self.w = np.zeros((len(group), n_actions, spec.n_features))
        self.diverged = np.zeros(len(group), dtype=np.bool_)

    def run(self, eta: np.ndarray, first: int, last: int) -> EpisodeLog:
        """Episodes [first, last) of every run at prices ``eta`` (R,); returns their log blocks
        (empty for runs that have diverged)."""
        eta = np.asarray(eta, float)[self.order]
        settings, n_actions = self.settings, self.w.shape[1]
        if first == 0 and last == self.episodes:
            _sarsa(
                self.model, self.spec, self.rewards, eta, self.schedule, settings, self.rng, self.w,
                self.log, self.diverged,
            )  # fmt: skip
            return self.in_run_order(self.log)
        alive = np.flatnonzero(~self.diverged)  # a diverged run stopped for good
        part = empty_log(alive.size, last - first, settings.log_every, n_actions)
        chunk = np.ascontiguousarray(self.schedule[:, first:last])
        sub_rng, sub_w, sub_div = self.rng[alive], self.w[alive], self.diverged[alive]
        _sarsa(
            self.model, self.spec, self.rewards, eta[alive], chunk, settings, sub_rng, sub_w, part, sub_div
        )
        self.rng[alive], self.w[alive], self.diverged[alive] = sub_rng, sub_w, sub_div
        b0 = first // settings.log_every
        whole = empty_log(len(eta), last - first, settings.log_every, n_actions)
        for all_runs, piece, log in zip(whole, part, self.log, strict=True):
            all_runs[alive] = piece
            log[alive, b0 : b0 + piece.shape[1]] = piece
        return self.in_run_order(whole)

    def greedy(self) -> np.ndarray:
        """(R, A, F) a copy of each run's weights now (the greedy policy they define)."""
        return self.w[self.inverse].copy()

    def result(self) -> tuple[np.ndarray, EpisodeLog, np.ndarray]:
        """Weights (R, A, F), the whole EpisodeLog, diverged (R,) bool."""
        inv = self.inverse
        return self.w[inv], self.in_run_order(self.log), self.diverged[inv]


def sarsa(
    model: ContinuousModel,
    spec: FeatureSpec,
    rewards: RewardSpec,
    eta: np.ndarray,
    epsilon: np.ndarray,
    alpha: np.ndarray,
    settings: TrainSpec,
    rng: np.ndarray,
    chunker: Chunker | None = None,
) -> tuple[np.ndarray, EpisodeLog, np.ndarray]:
    """Train ``len(eta)`` runs from w = 0: weights (R, A, F), EpisodeLog, diverged (R,) bool.

    ``rng`` (R, 4) is copied, not advanced. Runs are dealt out over threads by
    ``interleaved(eta)``; the results do not depend on it. ``chunker``: as ``q_learning``'s
    (a run that diverged in one chunk is not resumed in the next).
    """
    eta = np.asarray(eta, float)
    learner = SarsaLearner(model, spec, rewards, epsilon, alpha, settings, rng, eta)
    learner.run_all(eta, chunker)
    return learner.result()


def start_actions(spec: FeatureSpec, weights: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Greedy action at the start point of each run's weights (R, A, F) -> (R,) int64."""
    return np.array([greedy_action(spec, wr, start[0], start[1]) for wr in weights], dtype=np.int64)
