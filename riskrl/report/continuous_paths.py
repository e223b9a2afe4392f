"""The noise-free paths figure of a free-heading run (``env.actions: {type: continuous}``, the
actor-critic): one panel per eta, each seed's mean-heading path thin in the eta's colour (a
failure's end marked x), a short legend per eta (how many seeds reach G and their median steps,
how many fail or run out of steps), and the noise-free path of the DP optimum at that eta over the
reference's K headings (``worlds.continuous.dp_reference``: ``reference_headings``; with a speed
factor its K x S moves), thick and dashed, labelled with its DP P_fail.

The DP path is :func:`cell_policy_path`: from I the solution's start action, then at each point
the action of the cell it lies in (the cell index of ``exact.continuous_dp``'s Monte Carlo),
moving by the action's noise-free step (``envs.continuous.move`` with zero draws), until goal,
unsafe or ``risk.max_steps``. Compass and K-heading runs keep ``report.continuous.fig_paths``.
A run whose groups are Deltas (``constraint:``) has no fixed eta to solve at: its panels show
the seeds' paths only, and say so.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT
from riskrl.envs.continuous import CELL_GOAL, CELL_SAFE, ContinuousModel, classify, move
from riskrl.report import figures as F
from riskrl.report import maps as M
from riskrl.report.data import RunData
from riskrl.report.panels import PANEL, panels, suptitle

RESOLUTION: int | None = None  # DP cells per axis of the paths figure (None: the reference's default)


def cell_index(box: np.ndarray, n: int, x: float, y: float) -> tuple[int, int]:
    """The DP cell (i, j) of point (x, y) on an n x n grid of the box, clamped to the grid (the
    index ``exact.continuous_dp._mc_cell_policy`` acts by)."""
    hx, hy = (box[2] - box[0]) / n, (box[3] - box[1]) / n
    i = min(max(int(math.floor((x - box[0]) / hx)), 0), n - 1)
    j = min(max(int(math.floor((y - box[1]) / hy)), 0), n - 1)
    return i, j


def cell_policy_path(
    model: ContinuousModel, policy: np.ndarray, start_action: int, max_steps: int
) -> tuple[np.ndarray, int]:
    """The noise-free path from I of a DP cell policy: ``policy`` (N, N) actions [i, j] of the
    box's cells, ``start_action`` I's; each step moves by ``model.moves[a]`` (a K-heading or
    K x S speed reference model). Returns (T + 1, 2) points and OUTCOME_GOAL / OUTCOME_FAIL /
    OUTCOME_TIMEOUT (``max_steps`` steps taken without an end)."""
    box, n = model.box, policy.shape[0]
    x, y = float(model.start[0]), float(model.start[1])
    a = int(start_action)
    pts = [(x, y)]
    for _ in range(int(max_steps)):
        x2, y2 = move(model.moves, 0.0, x, y, a, 0.0, 0.0)
        kind = classify(box, model.obstacles, model.goals, model.segment, x, y, x2, y2)
        pts.append((x2, y2))
        if kind != CELL_SAFE:
            return np.array(pts), OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
        x, y = x2, y2
        i, j = cell_index(box, n, x, y)
        a = int(policy[i, j])
    return np.array(pts), OUTCOME_TIMEOUT


def dp_paths(data: RunData, progress: Callable[[str], None] | None = None) -> list[dict]:
    """The DP optimum's noise-free path at each eta of the run (an empty list for Delta groups):
    one dict per eta with ``eta``, ``points``, ``outcome``, ``p_fail_dp`` (the DP model's P_fail
    from I) and ``k`` (the reference's actions: ``64 headings``, ``64 headings x 4 speeds``)."""
    if data.key != "eta":
        return []
    world, rw, acts = data.world, data.exp.rewards, data.exp.env.actions
    ref = world.dp_reference(RESOLUTION)
    k = f"{acts.reference_headings} headings" + (f" x {acts.reference_speeds} speeds" if acts.speed else "")
    out = []
    for eta in data.groups:
        if progress is not None:
            progress(f"report: the DP optimum's path at eta = {eta:g} ({k}, {ref.grid.n} cells per axis)")
        sol = ref.solve(rw.step_cost, rw.goal_reward, float(eta))
        pts, outcome = cell_policy_path(ref.grid.model, sol.policy, sol.start_action, data.exp.risk.max_steps)
        p_fail = ref.evaluate(sol)["p_fail_dp"]
        out.append({"eta": float(eta), "points": pts, "outcome": outcome, "p_fail_dp": p_fail, "k": k})
    return out


def _seed_legend(
    label: str, outcomes: np.ndarray, steps: np.ndarray, color: str, p_fail: float | None = None
) -> list[Line2D]:
    """The legend of one eta's seeds: how many reach G (median steps), fail (x), time out;
    ``p_fail``: the seeds' mean Monte Carlo P_fail (risk_summary.csv), if estimated."""
    n = len(outcomes)
    goal = outcomes == OUTCOME_GOAL
    text = f"{label}: {int(goal.sum())}/{n} seeds reach G"
    if goal.any():
        text += f", median {np.median(steps[goal]):g} steps"
    if p_fail is not None:
        text += f"\n(with noise: MC P_fail {p_fail:.3f}, mean over seeds)"
    handles = [Line2D([], [], color=color, lw=1.2, label=text)]
    n_fail = int((outcomes == OUTCOME_FAIL).sum())
    if n_fail:
        handles.append(
            Line2D([], [], color=color, lw=0, marker="x", mew=2, ms=7, label=f"{n_fail}/{n} unsafe (x)")
        )
    n_cap = int((outcomes == OUTCOME_TIMEOUT).sum())
    if n_cap:
        handles.append(
            Line2D(
                [],
                [],
                color=color,
                lw=0,
                marker="o",
                mfc="none",
                ms=6,
                label=f"{n_cap}/{n} no end within the cap (o)",
            )
        )
    return handles


def plot_free_angle_paths(
    world: Mapping[str, object],
    seed_paths: list[tuple[np.ndarray, int]],
    color: str,
    label: str,
    dp: dict | None = None,
    ax: Axes | None = None,
    p_fail: float | None = None,
) -> Axes:
    """One eta's panel: each seed's path (points (T, 2), outcome) thin in ``color``, the DP
    optimum's path ``dp`` (``dp_paths``' dict) thick, black and dashed, and a short legend
    (``p_fail``: the seeds' mean MC P_fail, if known)."""
    ax = M.plot_continuous_world(**world, ax=ax)
    for pts, outcome in seed_paths:
        ax.plot(pts[:, 0], pts[:, 1], color=color, lw=0.9, alpha=0.55, zorder=4)
        if outcome == OUTCOME_FAIL:
            ax.plot(*pts[-1], marker="x", color=color, ms=7, mew=2, zorder=5)
        elif outcome == OUTCOME_TIMEOUT:
            ax.plot(*pts[-1], marker="o", mfc="none", color=color, ms=6, zorder=5)
    outcomes = np.array([o for _, o in seed_paths], dtype=np.int64)
    steps = np.array([len(p) - 1 for p, _ in seed_paths], dtype=np.int64)
    handles = _seed_legend(label, outcomes, steps, color, p_fail)
    if dp is not None:
        pts = dp["points"]
        ax.plot(pts[:, 0], pts[:, 1], color="k", lw=2.4, ls="--", zorder=6, marker="o", ms=2.5)
        if dp["outcome"] != OUTCOME_GOAL:
            ax.plot(*pts[-1], marker="x", color="k", ms=10, mew=2.5, zorder=7)
        end = {OUTCOME_GOAL: f"G in {len(pts) - 1} steps", OUTCOME_FAIL: "unsafe", OUTCOME_TIMEOUT: "no end"}
        text = f"DP optimum ({dp['k']}): DP P_fail {dp['p_fail_dp']:.3f} ({end[dp['outcome']]})"
        handles.append(Line2D([], [], color="k", lw=2.4, ls="--", label=text))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), frameon=False, fontsize=8)
    return ax


def _mc_p_fail(data: RunData, group: float) -> float | None:
    """The mean over the group's seeds of risk_summary.csv's Monte Carlo P_fail (None without)."""
    rs = data.risk_summary
    if rs is None or "p_fail_mc" not in rs:
        return None
    values = data.frame(rs, group)["p_fail_mc"].to_numpy(float)
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else None


def fig_paths(
    data: RunData,
    world: Mapping[str, object],
    noise_free: Callable[[int], tuple[np.ndarray, int]],
    progress: Callable[[str], None] | None = None,
) -> Figure:
    """The free-angle paths figure: ``noise_free(r)`` is run r's mean-heading path (points,
    outcome); the DP paths are :func:`dp_paths`."""
    runs = data.need("runs")
    dps = {d["eta"]: d for d in dp_paths(data, progress)}
    fig, axes = panels(len(data.groups), PANEL)
    for e, (ax, g) in enumerate(zip(axes, data.groups, strict=True)):
        rows = range(*data.rows(e).indices(runs.n))
        seeds = [noise_free(r) for r in rows]
        plot_free_angle_paths(
            world, seeds, F.eta_color(e), data.label(g), dps.get(float(g)), ax, _mc_p_fail(data, g)
        )
        ax.set_title(data.label(g), fontsize=11)
    dp_text = (
        "the DP optimum's path at the same eta (dashed)" if dps else "no DP path (Delta groups: no fixed eta)"
    )
    suptitle(
        fig,
        f"{data.exp.name}: noise-free path from I of each seed's mean-heading policy (thin), and {dp_text}",
        fontsize=10,
    )
    return fig


__all__ = ["cell_index", "cell_policy_path", "dp_paths", "fig_paths", "plot_free_angle_paths"]
