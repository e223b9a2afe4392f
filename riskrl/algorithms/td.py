"""Modified TD(0) risk estimation (Algorithm 2, grid), many runs in parallel.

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

from riskrl._numba import jit_parallel
from riskrl.algorithms.common import n_blocks
from riskrl.envs.grid import GOAL, SAFE, UNSAFE, GridModel, grid_step
from riskrl.rng import uniform


@jit_parallel
def _td_grid(model, policy, alpha, max_steps, timeout_fail, log_every, rng, v, log_v, steps):
    """Algorithm 2 for every run r in parallel.

    policy: (R, S) int64 actions. alpha: (episodes,) step sizes. rng: (R, 4) uint64.
    v: (R, S) initial V (zero at terminals), updated in place.
    log_v: (R, L) V(I) at the end of each block of ``log_every`` episodes.
    steps: (R,) int64 total env steps taken, written in place.
    """
    episodes = alpha.shape[0]
    next_state, cdf, kinds = model.next_state, model.cdf, model.kind
    start = model.start
    for r in prange(v.shape[0]):
        vr = v[r]
        pr = policy[r]
        state = rng[r]
        for ep in range(episodes):
            a_ep = alpha[ep]
            s = start
            t = 0
            while True:
                s2 = grid_step(next_state, cdf, s, pr[s], uniform(state))
                t += 1
                kind = kinds[s2]
                if kind == GOAL:  # line 8
                    target = 0.0
                elif kind == UNSAFE:  # line 12
                    target = 1.0
                elif t >= max_steps and timeout_fail:
                    target = 1.0
                else:  # line 16
                    target = vr[s2]
                vr[s] += a_ep * (target - vr[s])
                if kind != SAFE or t >= max_steps:
                    break
                s = s2
            steps[r] += t
            if ep == episodes - 1 or (ep + 1) % log_every == 0:
                log_v[r, ep // log_every] = vr[start]


def td_grid(
    model: GridModel,
    policy: np.ndarray,
    alpha: np.ndarray,
    max_steps: int,
    timeout_fail: bool,
    log_every: int,
    rng: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
    """TD(0) estimate of each run's P_fail: V (R, S), the V(I) trace (R, L), env steps."""
    policy = np.ascontiguousarray(policy, dtype=np.int64)
    n_runs = policy.shape[0]
    if rng.shape != (n_runs, 4):
        raise ValueError("rng must have one (4,) state per policy")
    v = np.zeros((n_runs, policy.shape[1]))
    log_v = np.zeros((n_runs, n_blocks(len(alpha), log_every)))
    steps = np.zeros(n_runs, dtype=np.int64)
    _td_grid(
        model, policy, np.asarray(alpha, float), int(max_steps), bool(timeout_fail),
        int(log_every), rng.copy(), v, log_v, steps,
    )
    return v, log_v, int(steps.sum())
