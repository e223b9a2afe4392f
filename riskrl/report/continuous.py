"""Report of a continuous run: its domain, greedy action field, noise-free and noisy rollouts
(a free heading angle, the actor-critic: its mean-heading field, ``report.continuous_headings``,
the mean-heading policy's rollouts, and its paths beside the DP optimum's,
``report.continuous_paths``).

Computations use the world's model and features (``riskrl.envs.continuous``,
``riskrl.algorithms.features``, ``trajectories_continuous``); nothing here re-implements the
dynamics. Weights are (A, F) per run, as saved in ``weights.npz``. ``FIGURES`` names the
world-specific figures ``build_report`` draws beside the shared ones.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from riskrl.algorithms.features import greedy_lattice
from riskrl.algorithms.heading_paths import trajectories_mean_heading
from riskrl.algorithms.mc import trajectories_continuous
from riskrl.envs.continuous import ACTIONS, CELL_SAFE, classify_many, free_angle
from riskrl.report import continuous_headings as heading
from riskrl.report import continuous_paths as free_paths
from riskrl.report import maps as M
from riskrl.report.data import (
    N_TRAJECTORIES,
    RunData,
    Trajectories,
    split_trajectories,
)
from riskrl.report.panels import PANEL, panels, paths_figure, seeds_text, suptitle, trajectories_figure

LATTICE = 0.005  # spacing of the action-field lattice (the tiles are 0.1 wide)


def lattice(box: np.ndarray, spacing: float = LATTICE) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres covering the box: xs (nx,), ys (ny,)."""
    x0, y0, x1, y1 = box
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    return xs, ys


def safe_mask(data: RunData, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(ny, nx) True where a lattice point is a safe (non-terminal) state."""
    m = data.world.model
    x, y = (np.ascontiguousarray(a.ravel()) for a in np.meshgrid(xs, ys))  # row j: ys[j]
    kinds = classify_many(m.box, m.obstacles, m.goals, False, x, y, x, y)  # one kernel call
    return (kinds == CELL_SAFE).reshape(ys.size, xs.size)


def action_field(
    data: RunData, weights: np.ndarray, diverged: np.ndarray | None = None, spacing: float = LATTICE
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Majority greedy action over the non-diverged seeds on a fine lattice.

    weights: (N, A, F) of one eta's seeds. Returns xs (nx,), ys (ny,), actions (ny, nx) majority
    action (-1 at terminal points or when every seed diverged), agreement (ny, nx) seed count.
    """
    spec = data.world.spec
    m = data.world.model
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

    Returns (T, 2) points and the outcome OUTCOME_GOAL / OUTCOME_FAIL / OUTCOME_TIMEOUT
    (``risk.max_steps`` reached).
    """
    spec = data.world.spec
    m = data.world.model
    paths, outcomes = _rollouts(data)(m, spec, weights, 1, data.exp.risk.max_steps, noise=False)
    pts = paths[0]
    return pts[np.isfinite(pts[:, 0])], int(outcomes[0])


def sample_trajectories(data: RunData, eta_index: int, n_total: int = N_TRAJECTORIES) -> Trajectories:
    """``n_total`` noisy episodes of eta's greedy policies, split evenly over seeds.

    Seed i draws from its PHASE_VALIDATE stream. Diverged seeds are included (their policy is
    what was learned).
    """
    exp, runs = data.exp, data.need("runs")
    weights = data.need("params")
    spec, m = data.world.spec, data.world.model

    def sample(r: int, k: int, stream: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        paths, outcomes = _rollouts(data)(m, spec, weights[r], k, exp.risk.max_steps, stream)
        return [p[np.isfinite(p[:, 0])] for p in paths], outcomes

    return split_trajectories(data, runs, eta_index, n_total, sample)


# --------------------------------------------------------------------------------------------
# Figures


def _world_kwargs(data: RunData) -> dict:
    env = data.exp.env
    return {"box": env.box, "obstacles": env.obstacles, "goals": env.goals, "start": env.start}


def fig_world(data: RunData) -> Figure:
    env = data.exp.env
    fig, (ax,) = panels(1, (7.9, 5.4))
    M.plot_continuous_world(**_world_kwargs(data), ax=ax, legend=True)
    moves = f"({env.step[0]:g}, {env.step[1]:g})"
    if data.world.action_names != ACTIONS:
        n = len(data.world.action_names)
        moves = f"(beta1 cos theta, beta2 sin theta), beta = {moves}, {n} headings theta,"
    ax.set_title(
        f"{data.exp.name}: continuous domain\na step moves {moves} plus "
        f"N(0, {env.noise_std**2:.2g}) noise per coordinate",
        fontsize=10,
    )
    return fig


def plot_heading_field(
    world: Mapping[str, object],
    xs: np.ndarray,
    ys: np.ndarray,
    actions: np.ndarray,
    agreement: np.ndarray,
    n_seeds: int,
    headings: np.ndarray,
    names: tuple[str, ...],
    ax: Axes | None = None,
) -> Axes:
    """``maps.plot_action_field`` for K headings: each heading's colour from a cyclic colour map
    by its angle, arrows along its unit move ``headings`` (K, 2); the legend lists the headings
    the field uses."""
    ax = M.plot_continuous_world(**world, ax=ax)
    k = headings.shape[0]
    cmap = colormaps["twilight_shifted"]
    colors = [cmap(i / k) for i in range(k)]
    dx = xs[1] - xs[0] if len(xs) > 1 else 0.01
    dy = ys[1] - ys[0] if len(ys) > 1 else 0.01
    rgba = np.zeros((*actions.shape, 4))
    for a, c in enumerate(colors):
        rgba[actions == a] = c
    rgba[..., 3] = np.where(actions >= 0, 0.25 + 0.6 * agreement / max(n_seeds, 1), 0.0)
    extent = (xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2)
    ax.imshow(rgba, extent=extent, origin="lower", interpolation="nearest", zorder=2)
    step = max(1, len(xs) // 12)
    sub = (slice(step // 2, None, step), slice(step // 2, None, step))
    X, Y = np.meshgrid(xs, ys)
    A = actions[sub]
    ok = A >= 0
    U, V = headings[A[ok], 0], headings[A[ok], 1]  # the plot's y axis points up
    ax.quiver(X[sub][ok], Y[sub][ok], U, V, color="k", pivot="middle", scale=30, width=0.004, zorder=3)
    used = [a for a in range(k) if (actions == a).any()]
    handles = [Patch(facecolor=colors[a], alpha=0.85, label=names[a]) for a in used]
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.12),
        ncol=max(min(len(handles), 4), 1),
        frameon=False,
        fontsize=7,
        title=f"majority heading; paler = fewer of the {n_seeds} seeds agree",
        title_fontsize=8,
    )
    return ax


def fig_policy(data: RunData) -> Figure:
    if free_angle(data.world.model):
        return heading.fig_heading_field(data, _world_kwargs(data))
    params = data.need("params")
    fig, axes = panels(len(data.groups), PANEL)
    for e, (ax, eta) in enumerate(zip(axes, data.groups, strict=True)):
        # Every seed's final policy, as in the P_fail columns (diverged ones included).
        xs, ys, actions, agreement = action_field(data, params[data.rows(e)])
        n_bad = int(data.diverged[data.rows(e)].sum()) if data.diverged is not None else 0
        names, field = data.world.action_names, (xs, ys, actions, agreement, data.n_seeds)
        if names == ACTIONS:
            M.plot_action_field(_world_kwargs(data), *field, ax=ax)
        else:
            plot_heading_field(_world_kwargs(data), *field, data.world.model.headings, names, ax)
        bad = f" ({n_bad} diverged in training)" if n_bad else ""
        ax.set_title(f"{data.label(eta)}: majority of {seeds_text(data)}{bad}", fontsize=10)
    suptitle(
        fig,
        f"{data.exp.name}: greedy action of each seed's final weights on a {len(xs)} x {len(ys)} lattice, "
        "majority over seeds",
        fontsize=11,
    )
    return fig


def _rollouts(data: RunData):
    """The greedy policy's episodes of the world's learner: SARSA's greedy actions, or the
    actor-critic's mean heading (``algorithms.heading_paths``)."""
    return trajectories_mean_heading if free_angle(data.world.model) else trajectories_continuous


def fig_paths(data: RunData) -> Figure:
    params = data.need("params")
    if free_angle(data.world.model):  # the seeds' paths per eta beside the DP optimum's
        return free_paths.fig_paths(
            data, _world_kwargs(data), lambda r: noise_free_path(data, params[r]), data.progress
        )

    def draw(paths, ax):
        M.plot_continuous_paths(_world_kwargs(data), paths, ax=ax)

    return paths_figure(data, lambda r: noise_free_path(data, params[r]), draw)


def fig_trajectories(data: RunData) -> Figure:
    data.need("params")

    def draw(tr, ax):
        M.plot_continuous_trajectories(
            _world_kwargs(data), tr.points, tr.outcomes, ax=ax, max_steps=data.exp.risk.max_steps
        )

    note = " (the mean heading, unsampled)" if free_angle(data.world.model) else ""
    return trajectories_figure(data, lambda e, n: sample_trajectories(data, e, n), draw, note)


FIGURES = {
    "world": fig_world,
    "policy": fig_policy,
    "paths_noise_free": fig_paths,
    "trajectories_noisy": fig_trajectories,
}
