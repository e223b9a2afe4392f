"""Pieces shared by the grid and continuous kernels: action choice and episode logging."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import NamedTuple, Protocol

import numpy as np

from riskrl.base.jit import jit, jit_inline
from riskrl.base.rng import uniform

# Episode outcomes; the column order of ``EpisodeLog.counts`` and ``mc`` count arrays.
OUTCOME_GOAL = 0
OUTCOME_FAIL = 1
OUTCOME_TIMEOUT = 2
OUTCOMES = ("goal", "fail", "timeout")


# Kernel settings: NamedTuples of scalars (like features.FeatureSpec), read by name in the kernels
# at no cost in the hot loop. The wrappers pass them through ``typed()``, so every call compiles
# to the one cached specialisation whatever Python or NumPy scalar types the caller used.


class RewardSpec(NamedTuple):
    """The travel part of the Lagrangian reward; the risk price eta is per run, an array beside it.

    step_cost:   lambda, paid on every step.
    goal_reward: R^G, received on entering a goal state.
    """

    step_cost: float
    goal_reward: float

    @classmethod
    def from_config(cls, rewards) -> RewardSpec:
        """From a validated ``rewards:`` block (``base.config.Rewards``)."""
        return cls(float(rewards.step_cost), float(rewards.goal_reward))

    def typed(self) -> RewardSpec:
        return RewardSpec(float(self.step_cost), float(self.goal_reward))


class TrainSpec(NamedTuple):
    """Settings of a learner (Q-learning, SARSA).

    gamma:      discount factor.
    max_steps:  step cap per training episode (a capped episode is truncated, not failed).
    log_every:  episodes per row of the EpisodeLog.
    max_weight: SARSA stops a run when a weight is non-finite or exceeds this in absolute value
                (Q-learning ignores it).
    """

    gamma: float
    max_steps: int
    log_every: int
    max_weight: float = math.inf

    @classmethod
    def from_config(cls, train) -> TrainSpec:
        """From a validated ``train:`` block (``base.config.Train``)."""
        return cls(train.gamma, train.max_steps, train.log_every, train.max_weight).typed()

    def typed(self) -> TrainSpec:
        if self.max_steps < 1 or self.log_every < 1:
            raise ValueError(f"max_steps and log_every must be >= 1, got {self}")
        return TrainSpec(float(self.gamma), int(self.max_steps), int(self.log_every), float(self.max_weight))


class TDSpec(NamedTuple):
    """Settings of TD(0) risk estimation (Algorithms 2 and 4).

    max_steps:    step cap per episode.
    timeout_fail: a capped episode's last update counts as a failure (``risk.timeout: fail``);
                  else it bootstraps (``exclude``); see ``algorithms.td``.
    log_every:    episodes per logged V(I).
    max_weight:   the continuous kernel stops a run when a value weight is non-finite or exceeds
                  this in absolute value (the grid kernel ignores it).
    """

    max_steps: int
    timeout_fail: bool
    log_every: int
    max_weight: float = math.inf

    @classmethod
    def from_config(cls, risk, max_weight: float = math.inf) -> TDSpec:
        """From a validated ``risk:`` block (``base.config.Risk``) and the weight bound."""
        return cls(risk.max_steps, risk.timeout == "fail", risk.log_every, max_weight).typed()

    def typed(self) -> TDSpec:
        if self.max_steps < 1 or self.log_every < 1:
            raise ValueError(f"max_steps and log_every must be >= 1, got {self}")
        return TDSpec(
            int(self.max_steps), bool(self.timeout_fail), int(self.log_every), float(self.max_weight)
        )


class EpisodeLog(NamedTuple):
    """Training log, one row per block of ``log_every`` episodes.

    counts:  (R, L, 3) int64 episodes ending at goal / unsafe / step cap in the block.
    steps:   (R, L) int64 total steps in the block.
    ret:     (R, L) float64 total Lagrangian return (step costs, R^G, -eta) in the block.
    q_start: (R, L, A) float64 Q(I, a) at the end of the block.
    """

    counts: np.ndarray
    steps: np.ndarray
    ret: np.ndarray
    q_start: np.ndarray


def interleaved(group: np.ndarray) -> np.ndarray:
    """A run order that deals each group (e.g. each eta) out evenly over the threads.

    ``prange`` hands each thread a contiguous chunk of runs, and runs of different etas differ in
    cost (the eta = 50 route is longer), so the natural eta-major order leaves one thread idle.
    Returns ``order`` such that ``group[order]`` cycles through the groups; results never depend
    on the order, only the speed does.
    """
    group = np.asarray(group)
    _, codes = np.unique(group, return_inverse=True)
    rank = np.zeros(len(group), dtype=np.int64)
    for c in np.unique(codes):
        rank[codes == c] = np.arange((codes == c).sum())
    return np.lexsort((codes, rank))


def n_blocks(episodes: int, log_every: int) -> int:
    return -(-episodes // log_every)


def empty_log(n_runs: int, episodes: int, log_every: int, n_actions: int) -> EpisodeLog:
    n = n_blocks(episodes, log_every)
    return EpisodeLog(
        np.zeros((n_runs, n, 3), dtype=np.int64),
        np.zeros((n_runs, n), dtype=np.int64),
        np.zeros((n_runs, n)),
        np.zeros((n_runs, n, n_actions)),
    )


@jit_inline
def argmax_first(values):
    """Index of the largest value; ties go to the lowest index (inlined: ``values`` is an array)."""
    best = 0
    best_value = values[0]
    for a in range(1, values.shape[0]):
        if values[a] > best_value:
            best = a
            best_value = values[a]
    return best


@jit
def epsilon_greedy(values, epsilon, state):
    """With probability epsilon a uniformly random action (greedy one included), else greedy.

    Draws one uniform, and a second only when exploring. This is the contract every kernel
    follows; the hot kernels write it out inline (a call costs ~20% of a grid step) and are
    tested draw for draw against tests/naive.py.
    """
    if uniform(state) < epsilon:
        return int(uniform(state) * values.shape[0])
    return argmax_first(values)


class Chunker(Protocol):
    """Splits a kernel's episodes into chunks, for progress display (``base.progress.Ticker``).

    ``next(done, total)`` is called before each chunk with the episodes done so far and returns
    how many to run next. The kernels keep every run's state (tables, weights, random stream,
    counters) in place between chunks, so the results are bit-identical whatever the chunking.
    """

    def next(self, done: int, total: int) -> int: ...


def episode_chunks(total: int, chunker: Chunker | None, align: int = 1) -> Iterator[tuple[int, int]]:
    """[first, last) episode ranges: one if ``chunker`` is None, else as it asks, each boundary
    a multiple of ``align`` (the log interval, so logged blocks never straddle two chunks)."""
    if chunker is None:
        yield 0, total
        return
    done = 0
    while done < total:
        n = max(1, int(chunker.next(done, total)))
        n = -(-n // align) * align  # n >= 1: at least one interval
        yield done, min(done + n, total)
        done = min(done + n, total)
    chunker.next(total, total)  # the last report: all done


def copy_blocks(whole: EpisodeLog, part: EpisodeLog, first_block: int) -> None:
    """Write a chunk's log into the run's log from block ``first_block`` on."""
    for w, p in zip(whole, part, strict=True):
        w[:, first_block : first_block + p.shape[1]] = p


class ChunkedRuns:
    """What the in-place learners (``q_learning.QLearner``, ``sarsa.SarsaLearner``) share: runs
    dealt out over threads by ``interleaved(group)`` (``order`` / ``inverse``; the results do not
    depend on it), the typed settings, the schedule (2, episodes) of epsilon and alpha, the
    whole EpisodeLog and the random streams (``rng`` (R, 4) copied, not advanced), kept in
    thread order between ``run`` calls. A subclass adds its params and its ``run``."""

    def __init__(self, rewards, epsilon, alpha, settings, rng, group, n_actions: int):
        n_runs = len(group)
        if rng.shape != (n_runs, 4) or epsilon.shape != alpha.shape:
            raise ValueError("rng must be (R, 4) and epsilon, alpha of equal length")
        self.settings = settings.typed()
        self.rewards = rewards.typed()
        self.episodes = len(epsilon)
        self.n_actions = n_actions
        self.log = empty_log(n_runs, self.episodes, self.settings.log_every, n_actions)
        self.schedule = np.ascontiguousarray(np.stack([epsilon, alpha]), dtype=np.float64)
        self.order = interleaved(np.asarray(group))
        self.inverse = np.argsort(self.order)
        self.rng = np.ascontiguousarray(rng[self.order])

    def run(self, eta: np.ndarray, first: int, last: int) -> EpisodeLog:
        raise NotImplementedError

    def run_all(self, eta: np.ndarray, chunker: Chunker | None = None) -> None:
        """Every episode at the fixed prices ``eta`` (R,), in the chunks ``chunker`` asks for."""
        for first, last in episode_chunks(self.episodes, chunker, self.settings.log_every):
            self.run(eta, first, last)

    def in_run_order(self, log: EpisodeLog) -> EpisodeLog:
        return EpisodeLog(*(a[self.inverse] for a in log))
