"""Episodes of a learned heading policy for plotting: the actor-critic's greedy, mean-heading
policy theta = mu(s) (``algorithms.actor_critic``: row ``ACTOR`` of a run's weights (2, F)),
(with a speed head, row ``SPEED`` of (3, F), at the greedy speed logistic(mu_u(s))),
noise-free or noisy, with every visited point (``trajectories_mean_heading``; the compass /
K-heading counterpart is ``mc.trajectories_continuous``).

The noisy episodes draw as ``actor_critic.mc_mean_heading`` does (two ziggurat normals per step,
no heading draw), so from a run's Monte Carlo stream they are the first n episodes of its Monte
Carlo (tests/test_angle_policies.py checks the outcomes)."""

from __future__ import annotations

import numpy as np

from riskrl.algorithms.actor_critic import ACTOR, SPEED, speed_of
from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT
from riskrl.algorithms.features import FeatureSpec, action_value, active_features
from riskrl.base.jit import jit
from riskrl.base.rng import ZIG, normal
from riskrl.envs.continuous import CELL_GOAL, CELL_SAFE, ContinuousModel, classify, move_heading


@jit
def _trajectories_mean_heading(model, spec, w, max_steps, noise, state, paths, outcomes):
    """Episodes of one mean-heading policy from I; paths (n, max_steps + 1, 2) NaN-filled in place."""
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.step
    n_active = spec.n_active
    idx = np.empty((1, n_active), dtype=np.int64)
    val = np.empty((1, n_active))
    zig = ZIG
    rs = (state[0], state[1], state[2], state[3])
    for i in range(paths.shape[0]):
        x = model.start[0]
        y = model.start[1]
        paths[i, 0, 0] = x
        paths[i, 0, 1] = y
        outcome = OUTCOME_TIMEOUT
        for t in range(max_steps):
            active_features(spec, x, y, idx, val, 0)
            mu = action_value(w, ACTOR, idx, val, 0, n_active)
            v = 1.0
            if w.shape[0] == 3:
                v = speed_of(action_value(w, SPEED, idx, val, 0, n_active))
            n1 = 0.0
            n2 = 0.0
            if noise:
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
            x2, y2 = move_heading(beta, model.noise_std, x, y, mu, v, n1, n2)
            kind = classify(box, obstacles, goals, model.segment, x, y, x2, y2)
            paths[i, t + 1, 0] = x2
            paths[i, t + 1, 1] = y2
            if kind != CELL_SAFE:
                outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                break
            x = x2
            y = y2
        outcomes[i] = outcome


def trajectories_mean_heading(
    model: ContinuousModel,
    spec: FeatureSpec,
    weights: np.ndarray,
    n: int,
    max_steps: int,
    rng: np.ndarray | None = None,
    noise: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` episodes of one run's mean-heading policy from I, as ``mc.trajectories_continuous``
    (weights (2, F); rng (4,) SFC64 state, not modified, needed with ``noise``): paths
    (n, max_steps + 1, 2) NaN after the end, outcomes (n,) int64. Weights (3, F): with the speed
    head."""
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    if weights.ndim != 2 or weights.shape[1] != spec.n_features:
        raise ValueError(f"trajectories_mean_heading takes one run's weights (2, {spec.n_features})")
    if rng is None:
        if noise:
            raise ValueError("trajectories_mean_heading: noisy episodes need an rng state (4,)")
        rng = np.zeros(4, dtype=np.uint64)
    if np.asarray(rng).shape != (4,):
        raise ValueError("rng must be one (4,) uint64 SFC64 state")
    paths = np.full((int(n), int(max_steps) + 1, 2), np.nan)
    outcomes = np.empty(int(n), dtype=np.int64)
    _trajectories_mean_heading(
        model, spec, weights, int(max_steps), bool(noise), np.array(rng, dtype=np.uint64), paths, outcomes
    )
    return paths, outcomes


__all__ = ["trajectories_mean_heading"]
