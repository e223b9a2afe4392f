"""Pieces shared by the grid and continuous kernels: action choice and episode logging."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from riskrl.base.jit import jit
from riskrl.base.rng import uniform

# Episode outcomes; the column order of ``EpisodeLog.counts`` and ``mc`` count arrays.
OUTCOME_GOAL = 0
OUTCOME_FAIL = 1
OUTCOME_TIMEOUT = 2
OUTCOMES = ("goal", "fail", "timeout")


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


@jit
def argmax_first(values):
    """Index of the largest value; ties go to the lowest index."""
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
