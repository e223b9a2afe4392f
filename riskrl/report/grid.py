"""Report of a grid run: its map, greedy policy, noise-free paths and noisy episodes.

Computations (``grid_map``, ``noise_free_path``, ``sample_trajectories``) use the world's model
arrays and the Monte Carlo kernel's trajectory form; nothing re-implements the dynamics.
``FIGURES`` names the world-specific figures ``build_report`` draws beside the shared ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT
from riskrl.algorithms.mc import trajectories_grid
from riskrl.envs.grid import ACTIONS, CELL_SAFE, CELL_UNSAFE
from riskrl.report import maps as M
from riskrl.report.data import (
    N_TRAJECTORIES,
    RunData,
    Trajectories,
    policy_agreement,
    split_trajectories,
    start_actions,
)
from riskrl.report.panels import PANEL, panels, paths_figure, seeds_text, suptitle, trajectories_figure
from riskrl.worlds import GridWorld


@dataclass(frozen=True)
class GridMap:
    kind: np.ndarray  # (n_rows, n_cols) CELL_SAFE / CELL_UNSAFE / OUTCOME_GOAL
    start: tuple[int, int]  # (row, col)


def grid_map(world: GridWorld) -> GridMap:
    model, shape = world.model, world.shape
    return GridMap(model.kind.reshape(shape), divmod(model.start, shape.n_cols))


def noise_free_path(world: GridWorld, policy: np.ndarray) -> tuple[np.ndarray, int]:
    """Cells visited from I when every move goes where intended (no slips).

    policy: (S,) actions. Returns (T, 2) (row, col) and the outcome OUTCOME_GOAL / OUTCOME_FAIL,
    or OUTCOME_TIMEOUT if the path loops or reaches ``risk.max_steps``.
    """
    cells, outcome = noise_free_states(world.model, policy, world.exp.risk.max_steps)
    n_cols = world.shape.n_cols
    return np.stack([cells // n_cols, cells % n_cols], axis=1), outcome


def noise_free_states(model, policy: np.ndarray, max_steps: int) -> tuple[np.ndarray, int]:
    """States visited from the (first) start when every move takes successor 0 (a grid's
    intended move, a racetrack's unslipped one), and the outcome: OUTCOME_GOAL / OUTCOME_FAIL,
    or OUTCOME_TIMEOUT if the path loops or reaches ``max_steps``."""
    s = model.start
    path = [s]
    seen = {s}
    outcome = OUTCOME_TIMEOUT
    for _ in range(max_steps):
        s = int(model.next_state[s, policy[s], 0])
        path.append(s)
        if model.kind[s] != CELL_SAFE:
            outcome = OUTCOME_FAIL if model.kind[s] == CELL_UNSAFE else OUTCOME_GOAL
            break
        if s in seen:
            break
        seen.add(s)
    return np.array(path), outcome


def sample_trajectories(data: RunData, eta_index: int, n_total: int = N_TRAJECTORIES) -> Trajectories:
    """``n_total`` noisy episodes of eta's greedy policies, split evenly over seeds.

    Seed i draws from its PHASE_VALIDATE stream (independent of training, TD and MC).
    """
    exp, runs = data.exp, data.need("runs")
    policy = data.need("policy")
    model, shape = data.world.model, data.world.shape

    def sample(r: int, k: int, stream: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        states, outcomes = trajectories_grid(model, policy[r], k, exp.risk.max_steps, stream)
        cells = [row[row >= 0] for row in states]
        return [np.stack([c // shape.n_cols, c % shape.n_cols], axis=1) for c in cells], outcomes

    return split_trajectories(data, runs, eta_index, n_total, sample)


# --------------------------------------------------------------------------------------------
# Figures


def fig_world(data: RunData) -> Figure:
    gm = grid_map(data.world)
    fig, (ax,) = panels(1, (7.0, 5.0))
    M.plot_grid_map(gm.kind, gm.start, ax=ax, legend=True)
    p = data.exp.env.success_prob
    ax.set_title(
        f"{data.exp.name}: grid world; a move succeeds with p = {p:g}, else slips to a\n"
        f"diagonal neighbour beside it ({(1 - p) / 2:g} each)",
        fontsize=10,
    )
    return fig


def fig_policy(data: RunData) -> Figure:
    policy = data.need("policy")
    gm = grid_map(data.world)
    starts = start_actions(data)
    fig, axes = panels(len(data.groups), PANEL)
    for e, (ax, eta) in enumerate(zip(axes, data.groups, strict=True)):
        majority, count = policy_agreement(policy[data.rows(e)])
        M.plot_grid_policy(
            gm.kind,
            gm.start,
            majority.reshape(gm.kind.shape),
            count.reshape(gm.kind.shape),
            data.n_seeds,
            ax=ax,
        )
        mine = starts[data.rows(e)]
        at_i = ", ".join(f"{a} {int((mine == a).sum())}" for a in ACTIONS if (mine == a).any())
        ax.set_title(f"{data.label(eta)}: action at I: {at_i} (of {data.n_seeds})", fontsize=10)
    suptitle(fig, f"{data.exp.name}: greedy policy, majority action over {seeds_text(data)}", fontsize=11)
    return fig


def fig_paths(data: RunData) -> Figure:
    policy = data.need("policy")
    gm = grid_map(data.world)

    def draw(paths, ax):
        M.plot_grid_paths(gm.kind, gm.start, paths, ax=ax)

    return paths_figure(
        data, lambda r: noise_free_path(data.world, policy[r]), draw, "every move as intended; "
    )


def fig_trajectories(data: RunData) -> Figure:
    data.need("policy")
    gm = grid_map(data.world)

    def draw(tr, ax):
        M.plot_grid_trajectories(
            gm.kind, gm.start, tr.points, tr.outcomes, ax=ax, max_steps=data.exp.risk.max_steps
        )

    return trajectories_figure(
        data, lambda e, n: sample_trajectories(data, e, n), draw, "; paths jittered within cells"
    )


FIGURES = {
    "world": fig_world,
    "policy": fig_policy,
    "paths_noise_free": fig_paths,
    "trajectories_noisy": fig_trajectories,
}
