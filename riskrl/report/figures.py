"""Plot functions. Each draws one panel on an optional Axes and returns the Axes.

They take plain arrays / DataFrames computed by ``riskrl.report.data`` (no file reading, no
global matplotlib state: no pyplot, no rcParams). Without ``ax`` a new ``Figure`` (Agg canvas)
is made. Map panels (grid cells, the continuous domain) are in ``riskrl.report.maps``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT

# Colours: map cells, outcomes, and one colour per eta / action (tab10).
FREE = "#fbf7ef"
UNSAFE_COLOR = "#8c1d18"
GOAL_COLOR = "#2e8b57"
OUTCOME_COLORS = {OUTCOME_GOAL: "#1f5fbf", OUTCOME_FAIL: "#d0209b", OUTCOME_TIMEOUT: "#6e6e6e"}
OUTCOME_LABELS = {OUTCOME_GOAL: "goal", OUTCOME_FAIL: "failure", OUTCOME_TIMEOUT: "truncated"}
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


def eta_color(i: int) -> str:
    """The colour of the i-th eta (or Delta) group."""
    return ETA_COLORS[i % len(ETA_COLORS)]


def eta_label(eta: float) -> str:
    return f"η = {eta:g}"


def group_label(key: str, value: float) -> str:
    """``η = 15`` for a fixed-eta group, ``Δ = 0.4`` for a constrained one."""
    return eta_label(value) if key == "eta" else f"Δ = {value:g}"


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


def episode_axis(ax: Axes) -> None:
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
# Curves over episodes


def plot_q_convergence(
    bands: Mapping[str, pd.DataFrame],
    n_seeds: int,
    exact: Mapping[str, float] | None = None,
    ax: Axes | None = None,
    title: str | None = None,
    name: str = "Q(I, {a})",
) -> Axes:
    """Q(I, a) over episodes, mean +/- 1 sd over seeds, per action; exact Q* dashed.

    bands: action name -> DataFrame (episode, mean, sd) from ``data.seed_band``. name: the
    curve's name for action a (the actor-critic's critic: ``V(I)``).
    """
    ax = ax or new_axes()
    colors = {a: ACTION_COLORS.get(a, f"C{i}") for i, a in enumerate(bands)}  # N/W/S/E keep theirs
    for a, band in bands.items():
        plot_band(ax, band, colors[a], f"{name.format(a=a)}, mean ± 1 sd of {seeds_text(_n(band, n_seeds))}")
    refs = []
    for a, q in (exact or {}).items():
        if a in bands and np.isfinite(q):
            ax.axhline(q, color=colors[a], linestyle="--", linewidth=1.3, label=f"Q*(I, {a}) exact = {q:.2f}")
            refs.append(q)
    _robust_ylim(ax, list(bands.values()), refs)
    episode_axis(ax)
    ax.set_ylabel(name.format(a="a"))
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
    label: Callable[[float], str] = eta_label,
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
        color = eta_color(i)
        if eta in seed_traces:
            route_labels += _route_lines(ax, seed_traces[eta], color, label(eta))
        plot_band(
            ax,
            band,
            color,
            f"{label(eta)}: TD(0), mean ± 1 sd of {seeds_text(_n(band, n_seeds))}",
            clip=(0.0, 1.0),
        )
        if exact and np.isfinite(exact.get(eta, np.nan)):
            ax.axhline(
                exact[eta],
                color=color,
                alpha=0.35,
                linewidth=4.5,
                zorder=2,
                label=f"{label(eta)}: exact = {exact[eta]:.3f}",
            )
        if mc and np.isfinite(mc.get(eta, np.nan)):
            ax.axhline(
                mc[eta],
                color=color,
                linestyle=":",
                linewidth=1.6,
                zorder=3,
                label=f"{label(eta)}: Monte Carlo = {mc[eta]:.3f}",
            )
    _label_right(ax, route_labels)
    ax.set_ylim(0, 1.02)
    episode_axis(ax)
    ax.set_ylabel("P_fail of the greedy policy")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    return ax


def _route_lines(ax: Axes, traces: pd.DataFrame, color: str, group: str) -> list[tuple[float, str, str]]:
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
            label=f"{group}: mean of the seeds of each action at I (right)" if k == 0 else None,
        )
        y_end = float(np.median(y[-max(1, len(y) // 10) :]))
        ends.append((y_end, f"{group}: {a} {mine['seed'].nunique()}", color))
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
    episode_axis(ax)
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
            # Wilson's bound at 0 failures can come out 1e-20 above 0: never a negative bar.
            yerr=[[max(g["mc_mean"] - g["mc_low"], 0.0)], [max(g["mc_high"] - g["mc_mean"], 0.0)]],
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
