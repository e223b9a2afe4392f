"""Figures of the exact references (`riskrl solve`, `riskrl frontier`), from their tables.

Every ``plot_*`` function takes the table(s) it draws and an optional matplotlib Axes, and
returns the Axes. No LaTeX, no global rcParams; the Agg backend is used for files.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.cm
import matplotlib.colors
import matplotlib.ticker
import numpy as np
import pandas as pd
from matplotlib.axes import Axes

from riskrl.base.files import (
    BREAKPOINTS_CSV,
    CONSTRAINED_CSV,
    ETA_STEP_PNG,
    EXACT_FRONTIER_PNG,
    FRONTIER_PNG,
)
from riskrl.report.figures import agg_figure
from riskrl.worlds.base import ReferenceKind


def _ax(ax: Axes | None) -> Axes:
    return ax if ax is not None else agg_figure((6, 4)).add_subplot()


def _step(bp: pd.DataFrame, column: str, ax: Axes, etas, ylabel: str) -> Axes:
    for lo, hi, y in zip(bp["eta_low"], bp["eta_high"], bp[column], strict=True):
        ax.plot([lo, hi], [y, y], color="C0", lw=2)
    if len(bp) <= 12:  # more would only clutter (an approximate DP sweep)
        for b in bp["eta_low"].iloc[1:]:
            ax.axvline(b, color="0.6", ls=":", lw=1)
    if etas is not None:
        etas = np.asarray(etas, float)
        etas = etas[etas <= bp["eta_high"].iloc[-1]]
        k = np.searchsorted(bp["eta_low"].to_numpy(), etas, side="right") - 1
        ax.plot(etas, bp[column].to_numpy()[k], "o", color="C3", label="config eta")
        ax.legend(loc="best", fontsize=8)
    ax.set_xlabel("eta (Lagrange multiplier)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    return ax


def plot_eta_pfail(
    bp: pd.DataFrame, ax: Axes | None = None, etas=None, kind: ReferenceKind = ReferenceKind.EXACT
) -> Axes:
    """eta -> P_fail of the optimal policy (breakpoints.csv rows; dotted: breakpoints).

    kind: the world's reference (exact on grids, DP reference on continuous worlds), for the labels.
    """
    ax = _step(bp, "p_fail", _ax(ax), etas, f"P_fail of the optimal policy ({kind.label})")
    ax.set_title(f"eta -> P_fail ({kind.label} step function)")
    return ax


def plot_eta_return(
    bp: pd.DataFrame, ax: Axes | None = None, etas=None, kind: ReferenceKind = ReferenceKind.EXACT
) -> Axes:
    """eta -> travel return E[-lambda steps + R^G 1{goal}] of the optimal policy."""
    ax = _step(bp, "travel_return", _ax(ax), etas, f"travel return ({kind.label})")
    ax.set_title(f"eta -> travel return ({kind.label} step function)")
    return ax


def _hull(bp: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(bp["p_fail"].to_numpy())
    return bp["p_fail"].to_numpy()[order], bp["travel_return"].to_numpy()[order]


def _draw_frontier(
    ax: Axes, bp: pd.DataFrame, constrained: pd.DataFrame | None, kind: ReferenceKind, legend: bool
):
    p, j = _hull(bp)
    exact, label = kind is ReferenceKind.EXACT, kind.label
    line = "concave hull (randomised optimum)" if exact else "eta sweep, joined"
    dots = "deterministic optimal policies" if exact else "optimal policies of the discretised model"
    ax.plot(p, j, "-", color="k", lw=1.2, label=f"{label}: {line}")
    ax.plot(p, j, "s", color="k", ms=5 if exact else 3, label=f"{label}: {dots}")
    if constrained is not None and constrained["feasible"].any():
        ok = constrained[constrained["feasible"].astype(bool)]
        ax.plot(ok["p_fail"], ok["travel_return"], "*", color="C1", ms=11, label="LP optimum at Delta")
    ax.grid(alpha=0.3)


def _annotate(ax: Axes, rows: pd.DataFrame) -> None:
    """Label vertices with their eta interval; right-hand points are labelled to their left."""
    right = rows["p_fail"].min() + 0.7 * (rows["p_fail"].max() - rows["p_fail"].min())
    for n, (_, r) in enumerate(rows.sort_values("p_fail").iterrows()):
        left = len(rows) > 2 and r.p_fail > right
        ax.annotate(
            f"eta {r.eta_low:.4g}-{r.eta_high:.4g}",
            (r.p_fail, r.travel_return),
            textcoords="offset points",
            xytext=(-6, -4 - 9 * (n % 2)) if left else (5, -3),
            ha="right" if left else "left",
            fontsize=7,
            color="0.25",
        )


def plot_exact_frontier(
    bp: pd.DataFrame,
    constrained: pd.DataFrame | None = None,
    ax: Axes | None = None,
    kind: ReferenceKind = ReferenceKind.EXACT,
) -> Axes:
    """Travel return vs P_fail: deterministic optimal policies (vertices) and their concave hull.

    The hull is the exact optimum of Problem 1 over randomised policies (the LP traces it); the
    LP optima of ``constrained`` (feasible rows) are drawn on it as stars. Vertices that crowd
    the safest end (within 3% of the P_fail range) are labelled in a zoomed inset.
    """
    ax = _ax(ax)
    _draw_frontier(ax, bp, constrained, kind, True)
    span = max(float(bp["p_fail"].max() - bp["p_fail"].min()), 1e-12)
    crowd = bp[bp["p_fail"] <= bp["p_fail"].min() + 0.03 * span]
    if len(bp) <= 12:
        _annotate(ax, bp.drop(crowd.index) if len(crowd) > 1 else bp)
    if 1 < len(crowd) <= 12:
        ins = ax.inset_axes([0.5, 0.1, 0.46, 0.42])
        _draw_frontier(ins, bp, constrained, kind, False)
        _annotate(ins, crowd)
        pad_x = 0.15 * max(float(crowd["p_fail"].max() - crowd["p_fail"].min()), 1e-6)
        pad_y = 0.15 * max(float(crowd["travel_return"].max() - crowd["travel_return"].min()), 1e-6)
        ins.set_xlim(crowd["p_fail"].min() - pad_x, crowd["p_fail"].max() + 4 * pad_x)
        ins.set_ylim(crowd["travel_return"].min() - pad_y, crowd["travel_return"].max() + pad_y)
        ins.tick_params(labelsize=7)
        ins.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
        ins.set_title("safest end, zoomed", fontsize=7)
        ax.indicate_inset_zoom(ins, edgecolor="0.5")
    ax.set_xlabel("P_fail")
    ax.set_ylabel("travel return E[-lambda steps + R^G 1{goal}]")
    ax.set_title(f"Frontier of Problem 1 ({kind.label})")
    ax.legend(loc="upper left", fontsize=7)
    return ax


def plot_frontier(
    frontier: pd.DataFrame,
    bp: pd.DataFrame | None = None,
    ax: Axes | None = None,
    kind: ReferenceKind = ReferenceKind.EXACT,
    key: str = "eta",
) -> Axes:
    """Learned policies: one dot per (eta, seed), mean +/- 1 sd crosses, exact hull.

    ``key``: the column of the run groups, ``eta`` or ``delta`` (eta learned online against
    each Delta; a dotted vertical line marks each Delta).

    frontier: frontier.csv rows (eta, seed, p_fail_mc, travel_return_mc, optionally
    start_action, ...). A cross summarises the seeds of one eta with the same greedy action at
    I (one route), so an eta whose seeds split between routes gets a cross per route, not one
    between them where no policy is; those etas' dots are ringed. The P_fail bars are clipped
    to [0, 1]. bp: breakpoints.csv of the exact (grid) or DP (continuous) reference (the hull).
    """
    ax = _ax(ax)
    etas = np.sort(frontier[key].unique())
    n_seeds = frontier.groupby(key)["seed"].nunique().max()
    name = "eta" if key == "eta" else "Delta"
    cmap = matplotlib.colormaps["viridis"]
    top = etas.max() if etas.max() > etas.min() else etas.min() + 1.0
    norm = matplotlib.colors.Normalize(etas.min(), top)
    colours = {e: cmap(norm(e)) for e in etas}
    routes = "start_action" in frontier
    split = frontier.groupby(key)["start_action"].nunique() > 1 if routes else pd.Series(dtype=bool)
    split_etas = set(split.index[split])
    ringed = frontier[key].isin(split_etas)
    ax.scatter(
        frontier["p_fail_mc"],
        frontier["travel_return_mc"],
        c=[colours[e] for e in frontier[key]],
        s=22,
        alpha=0.6,
        lw=0,
        zorder=3,
    )
    if ringed.any():
        ax.scatter(
            frontier.loc[ringed, "p_fail_mc"],
            frontier.loc[ringed, "travel_return_mc"],
            s=70,
            facecolors="none",
            edgecolors="C3",
            lw=0.9,
            zorder=3,
            label=f"seeds of this {name} split on the action at I (a cross per action)",
        )
    cols = ["p_fail_mc", "travel_return_mc"]
    g = frontier.groupby([key, "start_action"] if routes else [key])
    mean, sd = g[cols].mean(), g[cols].std(ddof=1).fillna(0.0)
    for cell in mean.index:
        e = cell[0] if routes else cell
        p, j = mean.loc[cell, "p_fail_mc"], mean.loc[cell, "travel_return_mc"]
        s_p = sd.loc[cell, "p_fail_mc"]
        ax.errorbar(
            p,
            j,
            xerr=[[p - max(p - s_p, 0.0)], [min(p + s_p, 1.0) - p]],
            yerr=sd.loc[cell, "travel_return_mc"],
            color=colours[e],
            lw=1.2,
            capsize=2,
            zorder=4,
        )
    if bp is not None:
        p, j = _hull(bp)
        how = "(hull of optimal policies)" if kind is ReferenceKind.EXACT else "(eta sweep)"
        label = f"{kind.label} optimum {how}"
        ax.plot(p, j, "-s", color="0.55", lw=1, ms=4, zorder=1, label=label)
    if key == "delta":
        for e in etas:
            ax.axvline(e, color=colours[e], linestyle=":", lw=1.2, zorder=1)
    if bp is not None or ringed.any():
        ax.legend(loc="lower right", fontsize=7)
    sm = matplotlib.cm.ScalarMappable(cmap=cmap, norm=norm)
    ax.figure.colorbar(sm, ax=ax, label=name if key == "eta" else "Delta (eta learned online; dotted: Delta)")
    ax.set_xlabel("P_fail (Monte Carlo)")
    ax.set_ylabel("travel return (Monte Carlo)")
    per = f"per {name} and action at I" if routes else f"per {name}"
    seeds = f"{n_seeds} seed{'s' if n_seeds != 1 else ''}"
    ax.set_title(
        f"Learned greedy policies: {seeds} per {name}, crosses = mean +/- 1 sd {per}\n"
        "(P_fail bars clipped to [0, 1])",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    return ax


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def write_solve_figures(
    out: Path, tables: dict[str, pd.DataFrame], etas=None, kind: ReferenceKind = ReferenceKind.EXACT
) -> list[Path]:
    """eta_step.png and exact_frontier.png from the tables of ``riskrl solve``."""
    bp = tables[BREAKPOINTS_CSV]
    fig = agg_figure((11, 4))
    a1, a2 = fig.subplots(1, 2)
    plot_eta_pfail(bp, a1, etas, kind)
    plot_eta_return(bp, a2, etas, kind)
    paths = [Path(out) / ETA_STEP_PNG, Path(out) / EXACT_FRONTIER_PNG]
    _save(fig, paths[0])
    fig = agg_figure((7, 5))
    ax = fig.subplots()
    plot_exact_frontier(bp, tables.get(CONSTRAINED_CSV), ax, kind=kind)
    _save(fig, paths[1])
    return paths


def write_frontier_figure(
    out: Path,
    frontier: pd.DataFrame,
    bp: pd.DataFrame | None,
    kind: ReferenceKind = ReferenceKind.EXACT,
    key: str = "eta",
) -> Path:
    fig = agg_figure((7.5, 5))
    ax = fig.subplots()
    plot_frontier(frontier, bp, ax, kind, key)
    path = Path(out) / FRONTIER_PNG
    _save(fig, path)
    return path
