"""Report of a racetrack run: the track, P_fail over the start cells, noise-free and noisy drives.

The track is drawn with the grid's map functions (walls as unsafe cells, the finish as the goal);
positions come from ``RacetrackWorld.states``, dynamics from the model arrays and the Monte Carlo
kernel's trajectory form (nothing re-implements the rule). A drive that ends in CRASH or FINISH
is drawn to the cell its last move aims at (``(row + v_row, col + v_col)``, kept on the map).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from riskrl.algorithms.mc import trajectories_grid
from riskrl.envs.finite import start_probs
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, CELL_UNSAFE
from riskrl.exact.breakpoints import optimal_policy
from riskrl.exact.grid import evaluate_policy
from riskrl.report import maps as M
from riskrl.report.data import N_TRAJECTORIES, RunData, Trajectories, split_trajectories
from riskrl.report.grid import noise_free_states
from riskrl.report.panels import PANEL, panels, paths_figure, seeds_text, suptitle, trajectories_figure

START_CHAR = "S"


def track_kind(world) -> tuple[np.ndarray, tuple[int, int]]:
    """(n_rows, n_cols) cell codes (walls unsafe, finish goal, the rest safe) and the first start
    cell (row, col)."""
    chars = world.states.track.chars
    kind = np.full(chars.shape, CELL_SAFE, dtype=np.int64)
    kind[chars == "#"] = CELL_UNSAFE
    kind[chars == "F"] = CELL_GOAL
    st = world.states
    s0 = world.model.start
    return kind, (int(st.row[s0]), int(st.col[s0]))


def _positions(world, states: np.ndarray) -> np.ndarray:
    """(T, 2) row, col of a drive's states; a terminal last state is drawn where the move aims."""
    st = world.states
    states = states[states >= 0]
    safe = states[states < st.crash]
    pts = np.stack([st.row[safe], st.col[safe]], axis=1)
    if states.size > safe.size and safe.size:  # ended in crash / finish: aim of the last move
        last = safe[-1]
        aim = (st.row[last] + st.v_row[last], st.col[last] + st.v_col[last])
        n_rows, n_cols = st.track.n_rows, st.track.n_cols
        aim = (int(np.clip(aim[0], 0, n_rows - 1)), int(np.clip(aim[1], 0, n_cols - 1)))
        pts = np.vstack([pts, aim])
    return pts


def noise_free_drive(world, policy: np.ndarray) -> tuple[np.ndarray, int]:
    """The drive from the first start cell when no acceleration slips (successor 0)."""
    states, outcome = noise_free_states(world.model, policy, world.exp.risk.max_steps)
    return _positions(world, states), outcome


def _start_labels(ax, world) -> None:
    chars = world.states.track.chars
    for r, c in zip(*np.nonzero(chars == START_CHAR), strict=True):
        ax.text(c + 0.5, r + 0.5, "S", ha="center", va="center", fontsize=6, color="0.35", zorder=3)


def fig_world(data: RunData) -> Figure:
    world = data.world
    kind, start = track_kind(world)
    fig, (ax,) = panels(1, (7.0, 6.0))
    M.plot_grid_map(kind, start, ax=ax, legend=True)
    _start_labels(ax, world)
    env = data.exp.env
    ax.set_title(
        f"{data.exp.name}: racetrack, {world.n_states:,} states (position, velocity |v| <= "
        f"{env.max_speed}); walls and the map edge are the failure, F the finish; an acceleration "
        f"is ignored with p = {env.slip:g}",
        fontsize=9,
        wrap=True,
    )
    return fig


def fig_p_fail_starts(data: RunData) -> Figure:
    """Exact P_fail from each start cell: every seed's greedy policy and the optimal policy."""
    policy = data.need("policy")
    world, exp = data.world, data.exp
    model, rw = world.model, exp.rewards
    starts, probs = start_probs(model)
    st = world.states
    labels = [f"{st.col[s]}" for s in starts]
    fig, axes = panels(len(data.groups), PANEL)
    for e, (ax, eta) in enumerate(zip(axes, data.groups, strict=True)):
        rows = range(*data.rows(e).indices(len(policy)))
        learned = np.array([evaluate_policy(model, policy[r]).p_fail[starts] for r in rows])
        x = np.arange(starts.size)
        for i, p in enumerate(learned):
            ax.plot(x, p, marker="o", linestyle="-", alpha=0.7, color=f"C{i % 10}", label=f"seed {i}")
        if data.key == "eta":
            best, _ = optimal_policy(model, rw.step_cost, rw.goal_reward, float(eta))
            ax.plot(x, evaluate_policy(model, best).p_fail[starts], "k--", marker="s", label="exact optimal")
        ax.set_xticks(x, labels)
        ax.set_xlabel("start cell (column on the start line)")
        ax.set_ylabel("P_fail from the cell (exact)")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(
            f"{data.label(eta)}: P_fail from I (mean over S) {float(np.mean(learned @ probs)):.3f}",
            fontsize=9,
        )
        ax.legend(fontsize=7)
    suptitle(fig, f"{exp.name}: exact P_fail of each greedy policy from each start cell ({seeds_text(data)})")
    return fig


def fig_paths(data: RunData) -> Figure:
    policy = data.need("policy")
    world = data.world
    kind, start = track_kind(world)

    def draw(paths, ax):
        M.plot_grid_paths(kind, start, paths, ax=ax)
        _start_labels(ax, world)

    return paths_figure(
        data, lambda r: noise_free_drive(world, policy[r]), draw, "no slips, from the first S; "
    )


def sample_drives(data: RunData, eta_index: int, n_total: int = N_TRAJECTORIES) -> Trajectories:
    exp, runs, policy, world = data.exp, data.need("runs"), data.need("policy"), data.world

    def sample(r: int, k: int, stream: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        states, outcomes = trajectories_grid(world.model, policy[r], k, exp.risk.max_steps, stream)
        return [_positions(world, row) for row in states], outcomes

    return split_trajectories(data, runs, eta_index, n_total, sample)


def fig_trajectories(data: RunData) -> Figure:
    data.need("policy")
    world = data.world
    kind, start = track_kind(world)

    def draw(tr, ax):
        M.plot_grid_trajectories(
            kind, start, tr.points, tr.outcomes, ax=ax, max_steps=data.exp.risk.max_steps
        )

    return trajectories_figure(data, lambda e, n: sample_drives(data, e, n), draw, "; from the S cells drawn")


FIGURES = {
    "world": fig_world,
    "policy": fig_p_fail_starts,
    "paths_noise_free": fig_paths,
    "trajectories_noisy": fig_trajectories,
}
