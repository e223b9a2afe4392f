"""Monte Carlo rollouts of fixed policies: P_fail, P_timeout and travel return."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from riskrl._numba import jit, jit_parallel
from riskrl.algorithms.common import FAIL, GOAL, TIMEOUT
from riskrl.envs.grid import GOAL as GOAL_CELL
from riskrl.envs.grid import SAFE, GridModel, grid_step
from riskrl.rng import uniform


class MCCounts(NamedTuple):
    """Per-run rollout totals.

    counts: (R, 3) int64 episodes ending at goal / unsafe / step cap.
    steps:  (R,) int64 total steps.
    travel: (R, 2) float64 sum and sum of squares of the travel return
            -lambda * steps + R^G * 1{goal} (a capped episode counts its capped steps).
    """

    counts: np.ndarray
    steps: np.ndarray
    travel: np.ndarray

    @property
    def episodes(self) -> np.ndarray:
        return self.counts.sum(axis=1)


def empty_counts(n_runs: int) -> MCCounts:
    return MCCounts(
        np.zeros((n_runs, 3), dtype=np.int64), np.zeros(n_runs, dtype=np.int64), np.zeros((n_runs, 2))
    )


@jit_parallel
def _mc_grid(model, policy, reward, episodes, max_steps, rng, out):
    """Roll out policy[r] ``episodes`` times from I for every run r in parallel.

    reward: float64[2] = (lambda, R^G). out: MCCounts, accumulated in place.
    """
    # Bind the output arrays to locals: Numba (0.68) loses writes made through a NamedTuple
    # attribute inside a prange body (tests/test_kernels.py guards this).
    counts, steps, travel_sums = out.counts, out.steps, out.travel
    next_state, cdf, kinds = model.next_state, model.cdf, model.kind
    start = model.start
    for r in prange(policy.shape[0]):
        pr = policy[r]
        state = rng[r]
        for _ in range(episodes):
            s = start
            t = 0
            outcome = TIMEOUT
            while t < max_steps:
                s2 = grid_step(next_state, cdf, s, pr[s], uniform(state))
                t += 1
                kind = kinds[s2]
                if kind != SAFE:
                    outcome = GOAL if kind == GOAL_CELL else FAIL
                    break
                s = s2
            travel = -reward[0] * t + (reward[1] if outcome == GOAL else 0.0)
            counts[r, outcome] += 1
            steps[r] += t
            travel_sums[r, 0] += travel
            travel_sums[r, 1] += travel * travel


def mc_grid(
    model: GridModel,
    policy: np.ndarray,
    reward: np.ndarray,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
) -> MCCounts:
    policy = np.ascontiguousarray(policy, dtype=np.int64)
    out = empty_counts(policy.shape[0])
    _mc_grid(model, policy, np.asarray(reward, float), int(episodes), int(max_steps), rng.copy(), out)
    return out


@jit
def _trajectories_grid(model, policy, max_steps, state, states, outcomes):
    """Noisy episodes of one policy from I; one uniform per step, in the order of ``_mc_grid``.

    policy: (S,) int64. state: (4,) uint64 SFC64, advanced in place.
    states: (n, max_steps + 1) int64 filled with -1, written in place. outcomes: (n,) int64.
    """
    next_state, cdf, kinds = model.next_state, model.cdf, model.kind
    for i in range(states.shape[0]):
        s = model.start
        states[i, 0] = s
        outcome = TIMEOUT
        for t in range(max_steps):
            s2 = grid_step(next_state, cdf, s, policy[s], uniform(state))
            states[i, t + 1] = s2
            kind = kinds[s2]
            if kind != SAFE:
                outcome = GOAL if kind == GOAL_CELL else FAIL
                break
            s = s2
        outcomes[i] = outcome


def trajectories_grid(
    model: GridModel, policy: np.ndarray, n: int, max_steps: int, rng: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` noisy episodes of one greedy policy from I (for plotting).

    policy: (S,) actions. rng: (4,) uint64 SFC64 state of the run's stream (not modified).
    Returns states (n, max_steps + 1) int64, the visited cells padded with -1 after the episode
    ends, and outcomes (n,) int64 GOAL / FAIL / TIMEOUT. With the PHASE_MC stream the episodes
    are the first ``n`` episodes of ``mc_grid`` for that run.
    """
    policy = np.ascontiguousarray(policy, dtype=np.int64)
    if policy.ndim != 1 or np.asarray(rng).shape != (4,):
        raise ValueError("trajectories_grid takes one policy (S,) and one (4,) rng state")
    states = np.full((int(n), int(max_steps) + 1), -1, dtype=np.int64)
    outcomes = np.empty(int(n), dtype=np.int64)
    _trajectories_grid(model, policy, int(max_steps), np.array(rng, dtype=np.uint64), states, outcomes)
    return states, outcomes
