"""Map plot functions: grid maps (cells) and the continuous domain (rectangles), with policies,
paths and noisy episodes drawn on them. Each draws one panel on an optional Axes and returns it.

Grid maps put cell (row, col) at x = col + 0.5, y = row + 0.5 with row 0 at the top. Colours and
the Agg-canvas helper come from ``riskrl.report.figures``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap, to_rgba
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT
from riskrl.envs.grid import ACTIONS
from riskrl.report.figures import (
    ACTION_COLORS,
    ARROWS,
    FREE,
    GOAL_COLOR,
    OUTCOME_COLORS,
    OUTCOME_LABELS,
    UNSAFE_COLOR,
    new_axes,
)

# --------------------------------------------------------------------------------------------
# Grid maps


def plot_grid_map(
    kind: np.ndarray,
    start: tuple[int, int],
    ax: Axes | None = None,
    legend: bool = False,
    corner_label: bool = False,
) -> Axes:
    """The grid world: unsafe cells, free cells, goal, start I. kind: (n_rows, n_cols).

    corner_label: write I small in the top-left corner of its cell (when arrows fill cells).
    """
    ax = ax or new_axes((5.0, 5.0))
    n_rows, n_cols = kind.shape
    cmap = ListedColormap([FREE, UNSAFE_COLOR, GOAL_COLOR])
    ax.imshow(kind, cmap=cmap, vmin=-0.5, vmax=2.5, extent=(0, n_cols, n_rows, 0), interpolation="nearest")
    ax.vlines(np.arange(n_cols + 1), 0, n_rows, color="0.6", linewidth=0.6)
    ax.hlines(np.arange(n_rows + 1), 0, n_cols, color="0.6", linewidth=0.6)
    ax.set_xticks(np.arange(n_cols) + 0.5, [str(c) for c in range(n_cols)])
    ax.set_yticks(np.arange(n_rows) + 0.5, [str(r) for r in range(n_rows)])
    ax.set_xlabel("column")
    ax.set_ylabel("row")
    ax.tick_params(length=0)
    ax.set_xlim(0, n_cols)
    ax.set_ylim(n_rows, 0)
    ax.set_aspect("equal")
    r, c = start
    if corner_label:  # leave the cell centre to an arrow
        ax.text(c + 0.1, r + 0.08, "I", ha="left", va="top", fontsize=10, fontweight="bold", zorder=6)
    else:
        ax.text(c + 0.5, r + 0.5, "I", ha="center", va="center", fontsize=14, fontweight="bold", zorder=6)
    for gr, gc in zip(*np.nonzero(kind == 2), strict=True):
        ax.text(
            gc + 0.5,
            gr + 0.5,
            "G",
            ha="center",
            va="center",
            fontsize=14,
            color="white",
            fontweight="bold",
            zorder=6,
        )
    if legend:
        ax.legend(
            handles=[
                Patch(facecolor=UNSAFE_COLOR, label="unsafe (terminal, -η)"),
                Patch(facecolor=FREE, edgecolor="0.6", label="free"),
                Patch(facecolor=GOAL_COLOR, label="goal G (+R^G)"),
                Line2D([], [], linestyle="none", marker="$I$", color="k", markersize=9, label="start I"),
            ],
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            frameon=False,
        )
    return ax


def plot_grid_policy(
    kind: np.ndarray,
    start: tuple[int, int],
    majority: np.ndarray,
    count: np.ndarray,
    n_seeds: int,
    ax: Axes | None = None,
) -> Axes:
    """Greedy action arrows on the map, majority over seeds.

    majority, count: (n_rows, n_cols) majority action index and the seeds choosing it (only
    free cells are drawn). Cells where seeds disagree are drawn in orange with the count.
    """
    ax = plot_grid_map(kind, start, ax, corner_label=True)
    free = kind == 0
    rows, cols = np.nonzero(free)
    agree = count[rows, cols] == n_seeds
    for sel, color in ((agree, "#1f3fbf"), (~agree, "#e07b00")):
        if not sel.any():
            continue
        dx = np.array([ARROWS[int(a)][0] for a in majority[rows[sel], cols[sel]]])
        dy = np.array([ARROWS[int(a)][1] for a in majority[rows[sel], cols[sel]]])
        x, y = cols[sel] + 0.5 - 0.25 * dx, rows[sel] + 0.5 - 0.25 * dy
        ax.quiver(
            x,
            y,
            0.5 * dx,
            0.5 * dy,
            angles="xy",
            scale_units="xy",
            scale=1,
            color=color,
            width=0.012,
            headwidth=4,
            headlength=4,
            zorder=5,
        )
    for r, c in zip(rows[~agree], cols[~agree], strict=True):
        ax.text(
            c + 0.95,
            r + 0.95,
            f"{count[r, c]}/{n_seeds}",
            ha="right",
            va="bottom",
            fontsize=7,
            color="#a35400",
            zorder=6,
        )
    ax.legend(
        handles=[
            Line2D(
                [],
                [],
                color="#1f3fbf",
                marker=r"$\rightarrow$",
                linestyle="none",
                markersize=10,
                label=f"all {n_seeds} seeds agree",
            ),
            Line2D(
                [],
                [],
                color="#e07b00",
                marker=r"$\rightarrow$",
                linestyle="none",
                markersize=10,
                label="majority; k/n = seeds choosing it",
            ),
        ],
        loc="upper center",
        bbox_to_anchor=(0.5, -0.12),
        ncol=2,
        frameon=False,
        fontsize=8,
    )
    return ax


def plot_grid_paths(
    kind: np.ndarray,
    start: tuple[int, int],
    paths: Sequence[tuple[str, np.ndarray, int, str, str]],
    ax: Axes | None = None,
) -> Axes:
    """Noise-free paths on the map.

    paths: (label, cells (T, 2) row/col, outcome, colour, linestyle) each; they are offset
    slightly from each other so overlapping routes stay visible.
    """
    ax = plot_grid_map(kind, start, ax)
    offsets = np.linspace(-0.12, 0.12, len(paths)) if len(paths) > 1 else [0.0]
    for (label, cells, outcome, color, style), off in zip(paths, offsets, strict=True):
        x, y = cells[:, 1] + 0.5 + off, cells[:, 0] + 0.5 + off
        ax.plot(
            x, y, color=color, linewidth=2.2, linestyle=style, label=label, zorder=4, solid_capstyle="round"
        )
        if len(x) > 1:
            ax.annotate(
                "",
                xy=(x[-1], y[-1]),
                xytext=(x[-2], y[-2]),
                arrowprops={"arrowstyle": "-|>", "color": color, "lw": 2.2, "mutation_scale": 18},
                zorder=5,
            )
        if outcome != OUTCOME_GOAL:
            ax.plot(x[-1], y[-1], marker="x", color=color, markersize=10, mew=2.5, zorder=5)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), frameon=False, fontsize=8, ncol=1)
    return ax


def plot_grid_trajectories(
    kind: np.ndarray,
    start: tuple[int, int],
    cells: Sequence[np.ndarray],
    outcomes: np.ndarray,
    ax: Axes | None = None,
    max_steps: int | None = None,
) -> Axes:
    """Sampled noisy episodes on the map, coloured by outcome.

    cells: one (T_j, 2) row/col array per episode. Each episode is shifted by a small fixed
    offset (jitter, a plotting device) so that overlapping paths show how many took them.
    """
    ax = plot_grid_map(kind, start, ax)
    jitter = np.random.default_rng(0).uniform(-0.3, 0.3, size=(len(cells), 2))
    for k in (OUTCOME_GOAL, OUTCOME_TIMEOUT, OUTCOME_FAIL):
        for j in np.flatnonzero(outcomes == k):
            c = cells[j]
            ax.plot(
                c[:, 1] + 0.5 + jitter[j, 0],
                c[:, 0] + 0.5 + jitter[j, 1],
                color=OUTCOME_COLORS[k],
                linewidth=0.8,
                alpha=0.45,
                zorder=4,
            )
    _outcome_legend(ax, outcomes, max_steps)
    return ax


def _outcome_legend(ax: Axes, outcomes: np.ndarray, max_steps: int | None) -> None:
    handles = [
        Line2D(
            [],
            [],
            color=OUTCOME_COLORS[k],
            linewidth=2,
            label=f"{OUTCOME_LABELS[k]} {int((outcomes == k).sum())}",
        )
        for k in (OUTCOME_GOAL, OUTCOME_FAIL, OUTCOME_TIMEOUT)
    ]
    cap = f", truncated = still running after {max_steps} steps" if max_steps else ""
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.12),
        ncol=3,
        frameon=False,
        fontsize=8,
        title=f"outcome of {len(outcomes)} episodes{cap}",
        title_fontsize=8,
    )


# --------------------------------------------------------------------------------------------
# Continuous world


def plot_continuous_world(
    box: Sequence[float],
    obstacles: Sequence[Sequence[float]],
    goals: Sequence[Sequence[float]],
    start: Sequence[float],
    ax: Axes | None = None,
    legend: bool = False,
    margin: float = 0.1,
) -> Axes:
    """The continuous domain: open safe box, obstacles, goals, start I (rectangles x0, y0, x1, y1)."""
    ax = ax or new_axes((5.0, 5.0))
    bx0, by0, bx1, by1 = box
    ax.add_patch(
        Rectangle(
            (bx0 - margin, by0 - margin),
            bx1 - bx0 + 2 * margin,
            by1 - by0 + 2 * margin,
            facecolor=UNSAFE_COLOR,
            edgecolor="none",
            zorder=0,
        )
    )
    ax.add_patch(Rectangle((bx0, by0), bx1 - bx0, by1 - by0, facecolor="white", edgecolor="none", zorder=0))
    for x0, y0, x1, y1 in obstacles:
        ax.add_patch(
            Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=UNSAFE_COLOR, edgecolor="none", zorder=1)
        )
    for x0, y0, x1, y1 in goals:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=GOAL_COLOR, edgecolor="none", zorder=1))
        ax.text(
            (x0 + x1) / 2,
            (y0 + y1) / 2,
            "G",
            ha="center",
            va="center",
            fontsize=14,
            color="white",
            fontweight="bold",
            zorder=6,
        )
    ax.plot(*start, "o", color="k", markersize=6, zorder=6)
    ax.annotate(
        "I",
        start,
        xytext=(0, 6),
        textcoords="offset points",
        ha="center",
        va="bottom",
        fontsize=14,
        fontweight="bold",
        zorder=6,
    )
    ax.set_xlim(bx0 - margin, bx1 + margin)
    ax.set_ylim(by0 - margin, by1 + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    if legend:
        ax.legend(
            handles=[
                Patch(facecolor=UNSAFE_COLOR, label="unsafe (outside the\nbox, obstacles)"),
                Patch(facecolor="white", edgecolor="0.6", label="safe box (open)"),
                Patch(facecolor=GOAL_COLOR, label="goal G"),
                Line2D([], [], linestyle="none", marker="o", color="k", label="start I"),
            ],
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            frameon=False,
        )
    return ax


def plot_action_field(
    world: Mapping[str, object],
    xs: np.ndarray,
    ys: np.ndarray,
    actions: np.ndarray,
    agreement: np.ndarray,
    n_seeds: int,
    ax: Axes | None = None,
) -> Axes:
    """Greedy action on a lattice, majority over seeds, as cell colours on the domain.

    world: keyword arguments of ``plot_continuous_world``. xs (nx,), ys (ny,) lattice points;
    actions (ny, nx) majority action index (-1 outside the safe set); agreement (ny, nx) seeds
    choosing it. Cells where fewer than all seeds agree are hatched lighter.
    """
    ax = plot_continuous_world(**world, ax=ax)
    colors = [ACTION_COLORS[a] for a in ACTIONS]
    dx = xs[1] - xs[0] if len(xs) > 1 else 0.01
    dy = ys[1] - ys[0] if len(ys) > 1 else 0.01
    rgba = np.zeros((*actions.shape, 4))
    for a, c in enumerate(colors):
        rgba[actions == a] = to_rgba(c)
    alpha = np.where(actions >= 0, 0.25 + 0.6 * agreement / max(n_seeds, 1), 0.0)
    rgba[..., 3] = alpha
    ax.imshow(
        rgba,
        extent=(xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2),
        origin="lower",
        interpolation="nearest",
        zorder=2,
    )
    # Sparse arrows on top, every few lattice points.
    step = max(1, len(xs) // 12)
    sub = (slice(step // 2, None, step), slice(step // 2, None, step))
    X, Y = np.meshgrid(xs, ys)
    A = actions[sub]
    ok = A >= 0
    U = np.array([ARROWS[int(a)][0] if a >= 0 else 0.0 for a in A.ravel()]).reshape(A.shape)
    V = -np.array([ARROWS[int(a)][1] if a >= 0 else 0.0 for a in A.ravel()]).reshape(A.shape)
    ax.quiver(
        X[sub][ok], Y[sub][ok], U[ok], V[ok], color="k", pivot="middle", scale=30, width=0.004, zorder=3
    )
    handles = [
        Patch(facecolor=ACTION_COLORS[a], alpha=0.85, label=a)
        for a in ACTIONS
        if (actions == ACTIONS.index(a)).any()
    ]
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.12),
        ncol=max(len(handles), 1),
        frameon=False,
        fontsize=8,
        title=f"majority action; paler = fewer of the {n_seeds} seeds agree",
        title_fontsize=8,
    )
    return ax


def plot_continuous_paths(
    world: Mapping[str, object],
    paths: Sequence[tuple[str, np.ndarray, int, str, str]],
    ax: Axes | None = None,
) -> Axes:
    """Noise-free paths in the continuous domain.

    paths: (label, points (T, 2) x/y, outcome, colour, linestyle) each.
    """
    ax = plot_continuous_world(**world, ax=ax)
    # Small offsets keep coinciding routes of different etas apart (at most 0.008, a twelfth of a step).
    offsets = np.linspace(-0.008, 0.008, len(paths)) if len(paths) > 1 else [0.0]
    for (label, pts, outcome, color, style), off in zip(paths, offsets, strict=True):
        pts = pts + off
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            linestyle=style,
            color=color,
            linewidth=2,
            label=label,
            zorder=4,
            marker="o",
            markersize=2.5,
        )
        if len(pts) > 1:
            ax.annotate(
                "",
                xy=pts[-1],
                xytext=pts[-2],
                arrowprops={"arrowstyle": "-|>", "color": color, "lw": 2, "mutation_scale": 16},
                zorder=5,
            )
        if outcome != OUTCOME_GOAL:
            ax.plot(*pts[-1], marker="x", color=color, markersize=10, mew=2.5, zorder=5)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), frameon=False, fontsize=8)
    return ax


def plot_continuous_trajectories(
    world: Mapping[str, object],
    points: Sequence[np.ndarray],
    outcomes: np.ndarray,
    ax: Axes | None = None,
    max_steps: int | None = None,
) -> Axes:
    """Sampled noisy episodes in the continuous domain, coloured by outcome."""
    ax = plot_continuous_world(**world, ax=ax)
    for k in (OUTCOME_GOAL, OUTCOME_TIMEOUT, OUTCOME_FAIL):
        for j in np.flatnonzero(outcomes == k):
            p = points[j]
            ax.plot(p[:, 0], p[:, 1], color=OUTCOME_COLORS[k], linewidth=0.8, alpha=0.5, zorder=4)
    _outcome_legend(ax, outcomes, max_steps)
    return ax
