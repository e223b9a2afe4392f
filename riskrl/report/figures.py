"""Plot functions. Each draws one panel on an optional Axes and returns the Axes.

They take plain arrays / DataFrames computed by ``riskrl.report.data`` (no file reading, no
global matplotlib state: no pyplot, no rcParams). Without ``ax`` a new ``Figure`` (Agg canvas)
is made. Grid maps put cell (row, col) at x = col + 0.5, y = row + 0.5 with row 0 at the top.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FuncFormatter

from riskrl.algorithms.common import FAIL, GOAL, TIMEOUT

# Colours: map cells, outcomes, and one colour per eta / action (tab10).
FREE = "#fbf7ef"
UNSAFE_COLOR = "#8c1d18"
GOAL_COLOR = "#2e8b57"
OUTCOME_COLORS = {GOAL: "#1f5fbf", FAIL: "#d0209b", TIMEOUT: "#6e6e6e"}
OUTCOME_LABELS = {GOAL: "goal", FAIL: "failure", TIMEOUT: "truncated"}
ETA_COLORS = ("C0", "C1", "C2", "C3", "C4", "C5")
ACTION_COLORS = {"N": "C4", "W": "C0", "S": "C3", "E": "C1"}  # N not green: the goal is
# Unit moves (dx, dy) on a map whose y axis points down.
ARROWS = {0: (0.0, -1.0), 1: (-1.0, 0.0), 2: (0.0, 1.0), 3: (1.0, 0.0)}


def agg_figure(figsize: tuple[float, float], layout: str | None = None) -> Figure:
    """A Figure on its own Agg canvas: no pyplot, so no global figure or backend state."""
    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def new_axes(figsize: tuple[float, float] = (6.0, 4.5)) -> Axes:
    return agg_figure(figsize, "constrained").add_subplot()


def eta_label(eta: float) -> str:
    return f"η = {eta:g}"


def seeds_text(n: int) -> str:
    """``1 seed``, ``3 seeds``."""
    return f"{n} seed{'s' if n != 1 else ''}"


def plot_band(
    ax: Axes,
    band: pd.DataFrame,
    color: str,
    label: str,
    x: str = "episode",
    alpha: float = 0.25,
    clip: tuple[float, float] | None = None,
) -> Axes:
    """Mean line and mean +/- 1 sd band. band: columns ``x``, mean, sd.

    clip: (low, high) bounds of the quantity (a probability: (0, 1)); line and band are drawn
    within them (a fraction's sd band may reach past 1, a TD(0) estimate may be 1 + 1e-16).
    """
    xs = band[x].to_numpy()
    m, sd = band["mean"].to_numpy(), band["sd"].to_numpy()
    lo, hi = m - sd, m + sd
    if clip is not None:
        m, lo, hi = (np.clip(v, *clip) for v in (m, lo, hi))
    ax.fill_between(xs, lo, hi, color=color, alpha=alpha, linewidth=0)
    ax.plot(xs, m, color=color, linewidth=1.3, label=label)
    return ax


def _n(band: pd.DataFrame, default: int) -> int:
    """Seeds behind a band (its ``n`` column, at the end of training), else ``default``."""
    return int(band["n"].iloc[-1]) if "n" in band and len(band) else default


def _episode_axis(ax: Axes) -> None:
    ax.set_xlabel("episode")
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:,.0f}"))
    ax.grid(True, alpha=0.3)


def _robust_ylim(ax: Axes, bands: Sequence[pd.DataFrame], refs: Sequence[float], skip: float = 0.05) -> None:
    """Y range of the bands after the first ``skip`` fraction of episodes (early Q is wild)."""
    lo, hi = [], []
    for b in bands:
        late = b[b["episode"] >= skip * b["episode"].max()]
        if len(late):
            lo.append(np.nanmin(late["mean"] - late["sd"]))
            hi.append(np.nanmax(late["mean"] + late["sd"]))
    lo += [r for r in refs if np.isfinite(r)]
    hi += [r for r in refs if np.isfinite(r)]
    if lo and np.all(np.isfinite(lo + hi)):
        span = max(max(hi) - min(lo), 1e-6)
        ax.set_ylim(min(lo) - 0.15 * span, max(hi) + 0.15 * span)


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
        if outcome != GOAL:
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
    for k in (GOAL, TIMEOUT, FAIL):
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
        for k in (GOAL, FAIL, TIMEOUT)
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
# Curves over episodes


def plot_q_convergence(
    bands: Mapping[str, pd.DataFrame],
    n_seeds: int,
    exact: Mapping[str, float] | None = None,
    ax: Axes | None = None,
    title: str | None = None,
) -> Axes:
    """Q(I, a) over episodes, mean +/- 1 sd over seeds, per action; exact Q* dashed.

    bands: action name -> DataFrame (episode, mean, sd) from ``data.seed_band``.
    """
    ax = ax or new_axes()
    for a, band in bands.items():
        plot_band(ax, band, ACTION_COLORS[a], f"Q(I, {a}), mean ± 1 sd of {seeds_text(_n(band, n_seeds))}")
    refs = []
    for a, q in (exact or {}).items():
        if a in bands and np.isfinite(q):
            ax.axhline(
                q, color=ACTION_COLORS[a], linestyle="--", linewidth=1.3, label=f"Q*(I, {a}) exact = {q:.2f}"
            )
            refs.append(q)
    _robust_ylim(ax, list(bands.values()), refs)
    _episode_axis(ax)
    ax.set_ylabel("Q(I, a)")
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8, loc="lower right")
    return ax


def plot_p_fail_td(
    bands: Mapping[float, pd.DataFrame],
    n_seeds: int,
    mc: Mapping[float, float] | None = None,
    exact: Mapping[float, float] | None = None,
    ax: Axes | None = None,
    seed_traces: Mapping[float, pd.DataFrame] | None = None,
) -> Axes:
    """TD(0) P_fail over episodes per eta, mean +/- 1 sd over seeds, with reference lines.

    bands: eta -> DataFrame (episode, mean, sd). mc / exact: eta -> mean over seeds of the MC
    estimate / the exact P_fail of each seed's learned policy (MC dotted on top of a wide pale
    exact line, so the two stay apart where they coincide). seed_traces: eta -> long DataFrame
    (seed, episode, p_fail_td, start_action) of etas whose seeds split between routes: the mean
    of each route's seeds is drawn thinly and labelled (action, seeds) right of the axes (the
    band alone would sit between the routes, where no seed is). Everything is clipped to [0, 1].
    """
    ax = ax or new_axes()
    seed_traces = seed_traces or {}
    route_labels = []
    for i, (eta, band) in enumerate(bands.items()):
        color = ETA_COLORS[i % len(ETA_COLORS)]
        if eta in seed_traces:
            route_labels += _route_lines(ax, seed_traces[eta], color, eta)
        plot_band(
            ax,
            band,
            color,
            f"{eta_label(eta)}: TD(0), mean ± 1 sd of {seeds_text(_n(band, n_seeds))}",
            clip=(0.0, 1.0),
        )
        if exact and np.isfinite(exact.get(eta, np.nan)):
            ax.axhline(
                exact[eta],
                color=color,
                alpha=0.35,
                linewidth=4.5,
                zorder=2,
                label=f"{eta_label(eta)}: exact = {exact[eta]:.3f}",
            )
        if mc and np.isfinite(mc.get(eta, np.nan)):
            ax.axhline(
                mc[eta],
                color=color,
                linestyle=":",
                linewidth=1.6,
                zorder=3,
                label=f"{eta_label(eta)}: Monte Carlo = {mc[eta]:.3f}",
            )
    _label_right(ax, route_labels)
    ax.set_ylim(0, 1.02)
    _episode_axis(ax)
    ax.set_ylabel("P_fail of the greedy policy")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    return ax


def _route_lines(ax: Axes, traces: pd.DataFrame, color: str, eta: float) -> list[tuple[float, str, str]]:
    """Mean over the seeds of each start action (route), thin; returns (y, label, colour) each."""
    ends = []
    for k, (a, mine) in enumerate(traces.groupby("start_action")):
        g = mine.groupby("episode")["p_fail_td"].mean()
        y = np.clip(g.to_numpy(float), 0.0, 1.0)
        ax.plot(
            g.index,
            y,
            color=color,
            linewidth=0.6,
            alpha=0.65,
            zorder=1,
            label=f"{eta_label(eta)}: mean of the seeds of each action at I (right)" if k == 0 else None,
        )
        y_end = float(np.median(y[-max(1, len(y) // 10) :]))
        ends.append((y_end, f"{eta_label(eta)}: {a} {mine['seed'].nunique()}", color))
    return ends


def _label_right(ax: Axes, labels: list[tuple[float, str, str]], gap: float = 0.035) -> None:
    """Texts right of the axes at their y (data units), pushed apart by at least ``gap``."""
    placed: list[float] = []
    for y, text, color in sorted(labels, reverse=True):
        y = min(y, placed[-1] - gap) if placed else y
        placed.append(y)
        ax.annotate(
            text,
            (1.0, y),
            xycoords=("axes fraction", "data"),
            xytext=(4, 0),
            textcoords="offset points",
            ha="left",
            va="center",
            fontsize=7.5,
            color=color,
            annotation_clip=False,
        )


def plot_outcome_rates(
    bands: Mapping[int, pd.DataFrame], n_seeds: int, ax: Axes | None = None, title: str | None = None
) -> Axes:
    """Fractions of training episodes ending at goal / unsafe / step cap, mean +/- 1 sd.

    bands: outcome code -> DataFrame (episode, mean, sd).
    """
    ax = ax or new_axes()
    for k, band in bands.items():
        plot_band(ax, band, OUTCOME_COLORS[k], OUTCOME_LABELS[k], clip=(0.0, 1.0))
    ax.set_ylim(-0.02, 1.02)
    _episode_axis(ax)
    ax.set_ylabel("fraction of episodes")
    if title:
        ax.set_title(title)
    ax.legend(
        fontsize=8,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.16),
        ncol=3,
        frameon=False,
        title=f"mean ± 1 sd over {seeds_text(n_seeds)}",
        title_fontsize=8,
    )
    return ax


# --------------------------------------------------------------------------------------------
# Method comparison


def plot_p_fail_methods(
    per_seed: pd.DataFrame, pooled: Mapping[str, float], ax: Axes | None = None, title: str | None = None
) -> Axes:
    """P_fail of each seed's greedy policy by method, and all seeds together, for one eta.

    per_seed: columns seed, p_fail_td, p_fail_mc, p_fail_mc_low, p_fail_mc_high and optionally
    p_fail_exact (NaN where a method was not run). pooled: td_mean, td_sd, mc_mean, mc_low,
    mc_high, exact_mean, exact_optimal (missing keys or NaN are skipped).
    """
    ax = ax or new_axes()
    x = np.arange(len(per_seed), dtype=float)
    n = len(per_seed)
    xa = n + 0.8
    td = per_seed["p_fail_td"].to_numpy(float)
    if np.isfinite(td).any():
        ax.plot(x - 0.18, td, "o", color="C0", markersize=5, label="TD(0), final V(I)")
    mc = per_seed["p_fail_mc"].to_numpy(float)
    if np.isfinite(mc).any():
        err = np.abs(np.stack([mc - per_seed["p_fail_mc_low"], per_seed["p_fail_mc_high"] - mc]))
        ax.errorbar(
            x + 0.18,
            mc,
            yerr=err,
            fmt="s",
            color="C1",
            markersize=4,
            capsize=3,
            label="Monte Carlo, 95% Wilson interval",
        )
    if "p_fail_exact" in per_seed and np.isfinite(per_seed["p_fail_exact"].to_numpy(float)).any():
        ax.plot(
            x, per_seed["p_fail_exact"], "_", color="k", markersize=16, mew=2, label="exact (learned policy)"
        )
    g = {k: v for k, v in pooled.items() if v is not None and np.isfinite(v)}
    if "td_mean" in g:
        m, sd = g["td_mean"], g.get("td_sd", 0.0)
        ax.errorbar(
            xa - 0.18,
            m,
            yerr=[[m - max(m - sd, 0.0)], [min(m + sd, 1.0) - m]],  # a probability: within [0, 1]
            fmt="o",
            color="C0",
            markersize=7,
            capsize=4,
            elinewidth=2,
            label="TD(0), mean ± 1 sd over seeds",
        )
    if "mc_mean" in g:
        ax.errorbar(
            xa + 0.18,
            g["mc_mean"],
            yerr=[[g["mc_mean"] - g["mc_low"]], [g["mc_high"] - g["mc_mean"]]],
            fmt="D",
            color="C1",
            markersize=6,
            capsize=4,
            elinewidth=2,
            label="MC, mean; pooled 95% Wilson",
        )
    if "exact_mean" in g:
        ax.plot(xa, g["exact_mean"], "_", color="k", markersize=22, mew=2.5)
    if "exact_optimal" in g:
        ax.axhline(
            g["exact_optimal"],
            color="0.35",
            linestyle="--",
            linewidth=1,
            label=f"optimal policy, exact = {g['exact_optimal']:.3f}",
        )
    ax.axvline(n - 0.1, color="0.7", linewidth=0.8)
    ax.set_xticks(np.append(x, xa), [str(s) for s in per_seed["seed"]] + ["all"])
    ax.set_xlabel("seed")
    ax.set_ylabel("P_fail")
    ax.grid(True, axis="y", alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    return ax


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
    from riskrl.envs.grid import ACTIONS

    ax = plot_continuous_world(**world, ax=ax)
    colors = [ACTION_COLORS[a] for a in ACTIONS]
    dx = xs[1] - xs[0] if len(xs) > 1 else 0.01
    dy = ys[1] - ys[0] if len(ys) > 1 else 0.01
    rgba = np.zeros((*actions.shape, 4))
    from matplotlib.colors import to_rgba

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
        if outcome != GOAL:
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
    for k in (GOAL, TIMEOUT, FAIL):
        for j in np.flatnonzero(outcomes == k):
            p = points[j]
            ax.plot(p[:, 0], p[:, 1], color=OUTCOME_COLORS[k], linewidth=0.8, alpha=0.5, zorder=4)
    _outcome_legend(ax, outcomes, max_steps)
    return ax
