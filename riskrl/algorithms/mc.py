"""Monte Carlo rollouts of fixed policies: P_fail, P_timeout and travel return."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from riskrl._numba import jit_parallel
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
