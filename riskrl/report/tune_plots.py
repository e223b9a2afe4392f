"""Figures of `riskrl tune-eta`: the eta search drawn on the frontier, and eta -> P_fail.

Every ``plot_*`` function takes the tables it draws (``tune.csv`` rows, the exact reference's
``breakpoints.csv`` rows, the ``certificate.json`` dict) and an optional Axes, and returns the
Axes. No LaTeX, no global rcParams; the Agg backend is used for files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.cm
import matplotlib.colors
import numpy as np
import pandas as pd
from matplotlib.axes import Axes

from riskrl.report.figures import agg_figure
from riskrl.worlds.base import ReferenceKind


def _ax(ax: Axes | None) -> Axes:
    return ax if ax is not None else agg_figure((7, 5)).add_subplot()


def _order_colours(trace: pd.DataFrame):
    steps = np.sort(trace["step"].unique())
    cmap = matplotlib.colormaps["viridis"]
    return {s: cmap(i / max(1, len(steps) - 1)) for i, s in enumerate(steps)}, cmap, steps


def plot_tune_search(
    trace: pd.DataFrame,
    reference: pd.DataFrame | None = None,
    cert: dict[str, Any] | None = None,
    ax: Axes | None = None,
    kind: ReferenceKind = ReferenceKind.EXACT,
) -> Axes:
    """Travel return vs P_fail of every policy the search tried, on top of the frontier.

    trace: tune.csv rows (one per eta tried and seed): search-set estimates as dots coloured by
    the order tried; certified candidates' validation estimates as circles with a bar to their
    certified upper bound. reference: breakpoints.csv of the exact step function (grids), drawn
    as its concave hull (the randomised optimum). cert: certificate.json (Delta, choice, mixture).
    """
    ax = _ax(ax)
    colours, cmap, steps = _order_colours(trace)
    if reference is not None and len(reference):
        order = np.argsort(reference["p_fail"].to_numpy())
        p = reference["p_fail"].to_numpy()[order]
        j = reference["travel_return"].to_numpy()[order]
        label = f"{kind.optimum_label} (hull)"
        ax.plot(p, j, "-s", color="0.55", lw=1, ms=4, zorder=1, label=label)
    ax.scatter(
        trace["p_fail_search"],
        trace["travel_return_search"],
        c=[colours[s] for s in trace["step"]],
        s=16,
        alpha=0.7,
        lw=0,
        zorder=3,
        label="search set (dot per eta and seed)",
    )
    cand = trace[trace["candidate"].astype(bool)]
    if len(cand):
        pv = cand["p_fail_val"].to_numpy(float)
        up = cand["p_fail_val_upper"].to_numpy(float)
        jv = cand["travel_return_val"].to_numpy(float)
        ok = cand["certified"].astype(bool).to_numpy()
        ax.errorbar(
            pv,
            jv,
            xerr=[np.zeros_like(pv), up - pv],
            fmt="none",
            ecolor="C0",
            lw=0.8,
            capsize=2,
            zorder=4,
        )
        ax.plot(pv[ok], jv[ok], "o", mfc="none", color="C0", ms=6, zorder=5, label="certified (validation)")
        ax.plot(pv[~ok], jv[~ok], "x", color="C0", ms=5, zorder=5, label="not certified (validation)")
    if cert is not None:
        ax.axvline(cert["delta"], color="C3", ls="--", lw=1, label=f"Delta = {cert['delta']:g}")
        ch = cert.get("chosen")
        if ch:
            ax.plot(
                ch["p_fail"],
                ch["travel_return"],
                "*",
                color="C3",
                ms=14,
                zorder=6,
                label=f"chosen: eta {ch['eta']:.4g}, seed {ch['seed']}",
            )
        mix = cert.get("mixture")
        if mix:
            a, b = mix["safe"], mix["risky"]
            ax.plot(
                [a["p_fail"], b["p_fail"]],
                [a["travel_return"], b["travel_return"]],
                ":",
                color="C1",
                lw=1,
                zorder=5,
            )
            ax.plot(
                mix["p_fail"],
                mix["travel_return"],
                "D",
                color="C1",
                ms=8,
                zorder=6,
                label=f"mixture q = {mix['q_safe']:.3f} (bound {mix['upper_bound']:.3f})",
            )
    sm = matplotlib.cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(0, max(1, len(steps) - 1)))
    ax.figure.colorbar(sm, ax=ax, label="order tried (eta step)")
    n_seeds = trace.groupby("step")["seed"].nunique().max()
    conf = f" at confidence {cert['confidence']:g}" if cert else ""
    ax.set_title(
        f"tune-eta search: {len(steps)} eta{'s' if len(steps) != 1 else ''} x "
        f"{n_seeds} seed{'s' if n_seeds != 1 else ''}\n"
        f"bars: validation P_fail to its certified bound{conf}",
        fontsize=9,
    )
    ax.set_xlabel("P_fail (no goal within the step cap)")
    ax.set_ylabel("travel return E[-lambda steps + R^G 1{goal}]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)
    return ax


def plot_tune_eta(
    trace: pd.DataFrame,
    reference: pd.DataFrame | None = None,
    delta: float | None = None,
    ax: Axes | None = None,
    kind: ReferenceKind = ReferenceKind.EXACT,
) -> Axes:
    """eta -> P_fail of every seed tried (search set, with its bound), beside the exact step function.

    The eta axis is symmetric-log so eta = 0 and the bisection near a breakpoint both show.
    """
    ax = _ax(ax)
    colours, _, _ = _order_colours(trace)
    if reference is not None and len(reference):
        for lo, hi, y in zip(reference["eta_low"], reference["eta_high"], reference["p_fail"], strict=True):
            ax.plot([lo, hi], [y, y], color="0.55", lw=2, zorder=1)
        ax.plot([], [], color="0.55", lw=2, label=f"{kind.optimal_label} P_fail")
    ax.scatter(
        trace["eta"],
        trace["p_fail_search"],
        c=[colours[s] for s in trace["step"]],
        s=14,
        alpha=0.7,
        lw=0,
        zorder=3,
        label="seed (search set)",
    )
    best = trace.groupby("eta")["p_fail_search_upper"].min()
    ax.plot(best.index, best.to_numpy(), "_", color="k", ms=10, zorder=4, label="best seed's bound")
    if delta is not None:
        ax.axhline(delta, color="C3", ls="--", lw=1, label=f"Delta = {delta:g}")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlim(0.0, max(2.0, 2.0 * float(trace["eta"].max())))
    ax.set_xlabel("eta (symlog)")
    ax.set_ylabel("P_fail (no goal within the step cap)")
    ax.set_title("eta tried -> P_fail of each seed's greedy policy", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7)
    return ax


def write_tune_figure(
    path: Path,
    trace: pd.DataFrame,
    reference: pd.DataFrame | None,
    cert: dict[str, Any],
    kind: ReferenceKind = ReferenceKind.EXACT,
) -> Path:
    """tune.png: the search on the frontier (left) and eta -> P_fail (right)."""
    fig = agg_figure((13, 5))
    a1, a2 = fig.subplots(1, 2)
    plot_tune_search(trace, reference, cert, a1, kind)
    plot_tune_eta(trace, reference, cert["delta"], a2, kind)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return Path(path)
