"""Report computations for continuous runs: greedy action field, noise-free and noisy rollouts.

Uses the world model and features of the continuous pipeline (``riskrl.envs.continuous``,
``riskrl.algorithms.features``, ``trajectories_continuous``); nothing here re-implements the
dynamics. Weights are (A, F) per run, as saved in ``weights.npz``.
"""

from __future__ import annotations

import numpy as np

from riskrl.algorithms.common import OUTCOMES
from riskrl.algorithms.features import build_features, greedy_lattice
from riskrl.envs.continuous import SAFE, build_continuous, classify
from riskrl.report.data import N_TRAJECTORIES, RunData, Trajectories, split_trajectories

LATTICE = 0.005  # spacing of the action-field lattice (the tiles are 0.1 wide)


def lattice(box: np.ndarray, spacing: float = LATTICE) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres covering the box: xs (nx,), ys (ny,)."""
    x0, y0, x1, y1 = box
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    return xs, ys


def safe_mask(data: RunData, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(ny, nx) True where a lattice point is a safe (non-terminal) state."""
    m = build_continuous(data.exp.env)
    out = np.empty((ys.size, xs.size), dtype=bool)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            out[j, i] = classify(m.box, m.obstacles, m.goals, False, x, y, x, y) == SAFE
    return out


def action_field(
    data: RunData, weights: np.ndarray, diverged: np.ndarray | None = None, spacing: float = LATTICE
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Majority greedy action over the non-diverged seeds on a fine lattice.

    weights: (N, A, F) of one eta's seeds. Returns xs (nx,), ys (ny,), actions (ny, nx) majority
    action (-1 at terminal points or when every seed diverged), agreement (ny, nx) seed count.
    """
    spec = build_features(data.exp.features)
    m = build_continuous(data.exp.env)
    xs, ys = lattice(m.box, spacing)
    keep = np.ones(len(weights), dtype=bool) if diverged is None else ~np.asarray(diverged, bool)
    n_actions = weights.shape[1]
    counts = np.zeros((ys.size, xs.size, n_actions), dtype=np.int64)
    for w in weights[keep]:
        acts, _ = greedy_lattice(spec, w, xs, ys)
        for a in range(n_actions):
            counts[..., a] += acts == a
    actions = counts.argmax(axis=2)
    agreement = counts.max(axis=2)
    mask = safe_mask(data, xs, ys) & (agreement > 0)
    return xs, ys, np.where(mask, actions, -1), np.where(mask, agreement, 0)


def noise_free_path(data: RunData, weights: np.ndarray) -> tuple[np.ndarray, int]:
    """Points visited from I by the greedy policy of ``weights`` (A, F) without noise.

    Returns (T, 2) points and the outcome GOAL / FAIL / TIMEOUT (``risk.max_steps`` reached).
    """
    from riskrl.algorithms.mc import trajectories_continuous

    spec = build_features(data.exp.features)
    m = build_continuous(data.exp.env)
    paths, outcomes = trajectories_continuous(m, spec, weights, 1, data.exp.risk.max_steps, noise=False)
    pts = paths[0]
    return pts[np.isfinite(pts[:, 0])], int(outcomes[0])


def sample_trajectories(data: RunData, eta_index: int, n_total: int = N_TRAJECTORIES) -> Trajectories:
    """``n_total`` noisy episodes of eta's greedy policies, split evenly over seeds.

    Seed i draws from its PHASE_VALIDATE stream. Diverged seeds are included (their policy is
    what was learned).
    """
    from riskrl.algorithms.mc import trajectories_continuous

    exp, runs = data.exp, data.need("runs")
    weights = data.need("params")
    spec = build_features(exp.features)
    m = build_continuous(exp.env)

    def sample(r: int, k: int, stream: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        paths, outcomes = trajectories_continuous(m, spec, weights[r], k, exp.risk.max_steps, stream)
        return [p[np.isfinite(p[:, 0])] for p in paths], outcomes

    return split_trajectories(data, runs, eta_index, n_total, sample)


__all__ = ["OUTCOMES", "action_field", "lattice", "noise_free_path", "safe_mask", "sample_trajectories"]
