"""Figures of `riskrl benchmark`, from benchmark.csv rows.

``regret_violation.png``: regret J* - J(pi) against violation max(0, P_fail - Delta), one point
per (world, Delta, seed), one colour per method, the method's median over all of them as a large
marker with 95% bootstrap intervals. ``regret_steps.png``: regret against the env steps each
method used, a violating policy as a hollow marker.

With anytime curves (``pipelines.benchmark_anytime``): ``anytime_{world}.png`` per world and
``anytime.png`` over all of them: per method, the median regret over the (Delta, seed) runs at each
budget checkpoint against the budget (log), a filled marker where at least half of those runs are
feasible and a hollow one where fewer are; below it, the fraction of runs feasible.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from riskrl.base.files import ANYTIME_PNG, ANYTIME_WORLD_PNG, REGRET_STEPS_PNG, REGRET_VIOLATION_PNG
from riskrl.base.stats import bootstrap_interval
from riskrl.report.figures import agg_figure
from riskrl.worlds.base import ReferenceKind


def _colours(methods) -> dict[str, str]:
    return {m: f"C{i}" for i, m in enumerate(methods)}


def write_benchmark_figures(frame: pd.DataFrame, out: Path) -> list[Path]:
    """Both figures; methods without a feasible Delta's row (no J*, no regret) get a note."""
    rows = frame[np.isfinite(frame["regret"])]
    # benchmark.csv's reference column holds ReferenceKind labels (read back as text).
    exact = "reference" not in frame or (frame["reference"] == ReferenceKind.EXACT.label).all()
    how = "exact" if exact else "MC vs DP reference where not exact"
    methods = list(dict.fromkeys(frame["method"]))
    colours = _colours(methods)
    paths = []
    n = len(methods)
    cols = min(n, 4)
    nrows = -(-n // cols)
    fig = agg_figure((3.4 * cols, 3.0 * nrows + 0.6), "constrained")
    axes = np.asarray(fig.subplots(nrows, cols, squeeze=False, sharex=True, sharey=True)).ravel()
    for ax, m in zip(axes, methods, strict=False):
        g = rows[rows["method"] == m]
        if g.empty:
            ax.text(
                0.5,
                0.5,
                f"{m}:\nno feasible Delta,\nno regret",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
            ax.set_title(m, fontsize=9)
            continue
        ax.scatter(g["violation"], g["regret"], s=12, alpha=0.4, color=colours[m], lw=0)
        rx, vx = np.median(g["regret"]), np.median(g["violation"])
        rlo, rhi = bootstrap_interval(g["regret"])
        vlo, vhi = bootstrap_interval(g["violation"])
        ax.errorbar(
            vx, rx, xerr=[[vx - vlo], [vhi - vx]], yerr=[[rx - rlo], [rhi - rx]], fmt="o", ms=8,
            color=colours[m], mec="k", capsize=3,
        )  # fmt: skip
        ax.set_title(f"{m}: median {rx:.2f} [{rlo:.2f}, {rhi:.2f}]", fontsize=9)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.grid(alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.supxlabel(f"violation max(0, P_fail - Delta) ({how})", fontsize=9)
    fig.supylabel(f"regret J*(Delta) - J(pi) ({how}, symlog)", fontsize=9)
    fig.suptitle(
        "every (world, Delta, seed) by method: regret against violation; large marker: median "
        "with 95% bootstrap intervals over all of them",
        fontsize=10,
    )
    paths.append(out / REGRET_VIOLATION_PNG)
    fig.savefig(paths[-1], dpi=130)

    fig = agg_figure((7.5, 5.5), "constrained")
    ax = fig.add_subplot()
    for m in methods:
        g = rows[rows["method"] == m]
        ok = g["feasible"].astype(bool).to_numpy()
        ax.scatter(g["env_steps"][ok], g["regret"][ok], s=14, alpha=0.5, color=colours[m], lw=0, label=m)
        ax.scatter(  # a violating policy's regret (maybe negative) is not a result: hollow
            g["env_steps"][~ok], g["regret"][~ok], s=22, facecolors="none", edgecolors=colours[m], lw=0.9
        )
    if rows.empty:
        ax.text(
            0.5, 0.5, "no feasible Delta: no J*, no regret", ha="center", va="center", transform=ax.transAxes
        )
    else:
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("env steps used (training + rollouts)")
    ax.set_ylabel(f"regret J*(Delta) - J(pi) ({how})")
    ax.set_title(
        "what each method spent, and how close it came\nfilled: feasible (P_fail <= Delta); hollow: "
        "violates Delta (its regret is bought with risk)",
        fontsize=10,
    )
    ax.grid(alpha=0.3)
    if not rows.empty:
        ax.legend(fontsize=8)
    paths.append(out / REGRET_STEPS_PNG)
    fig.savefig(paths[-1], dpi=130)
    return paths


def anytime_curves(anytime: pd.DataFrame) -> pd.DataFrame:
    """Per (method, budget) of anytime.csv rows: the median regret over the runs with a regret
    (a feasible Delta), the fraction of those runs feasible, their number; methods in order."""
    rows = anytime[np.isfinite(anytime["regret"].to_numpy(float))]
    out = rows.groupby(["method", "budget"], sort=False).agg(
        regret_median=("regret", "median"), feasible_frac=("feasible", "mean"), runs=("regret", "size")
    )
    return out.reset_index().sort_values(["method", "budget"], kind="stable")


def _anytime_figure(anytime: pd.DataFrame, methods: list[str], title: str, path: Path) -> Path:
    colours = _colours(methods)
    fig = agg_figure((7.0, 6.0), "constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1.3])
    curves = anytime_curves(anytime)
    for m in methods:
        c = curves[curves["method"] == m]
        if c.empty:
            continue
        b, r, f = c["budget"].to_numpy(), c["regret_median"].to_numpy(), c["feasible_frac"].to_numpy()
        top.plot(b, r, color=colours[m], lw=1.2, label=m)
        ok = f >= 0.5
        top.scatter(b[ok], r[ok], s=28, color=colours[m], zorder=3)
        top.scatter(b[~ok], r[~ok], s=34, facecolors="white", edgecolors=colours[m], lw=1.2, zorder=3)
        bottom.plot(b, f, color=colours[m], lw=1.2, marker="o", ms=3)
    if curves.empty:
        top.text(
            0.5, 0.5, "no feasible Delta: no J*, no regret", ha="center", va="center", transform=top.transAxes
        )
    else:
        top.set_xscale("log")
        top.set_yscale("symlog", linthresh=1.0)
        top.legend(fontsize=8)
    runs = int(curves["runs"].max()) if not curves.empty else 0
    top.set_ylabel("median regret J*(Delta) - J(pi)")
    top.set_title(
        f"{title}: each method's output at each budget, median over {runs} (Delta, seed) runs\n"
        "filled: at least half of the runs feasible; hollow: fewer (the median buys return with risk)",
        fontsize=9,
    )
    bottom.set_ylabel("runs feasible")
    bottom.set_ylim(-0.03, 1.03)
    bottom.set_xlabel("training budget (episodes per method and seed)")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=120)
    return path


def write_anytime_figures(anytime: pd.DataFrame, out: Path) -> list[Path]:
    """``anytime_{world}.png`` per world and ``anytime.png`` over every world (module docstring)."""
    methods = list(dict.fromkeys(anytime["method"]))
    paths = [
        _anytime_figure(g, methods, f"world {w}", out / ANYTIME_WORLD_PNG.format(world=w))
        for w, g in anytime.groupby("world", sort=False)
    ]
    paths.append(_anytime_figure(anytime, methods, "every world", out / ANYTIME_PNG))
    return paths
