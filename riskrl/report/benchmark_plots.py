"""Figures of `riskrl benchmark`, from benchmark.csv rows.

``regret_violation.png``: regret J* - J(pi) against violation max(0, P_fail - Delta), one point
per (world, Delta, seed), one colour per method, the method's median over all of them as a large
marker with 95% bootstrap intervals. ``regret_steps.png``: regret against the env steps each
method used.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from riskrl.base.files import REGRET_STEPS_PNG, REGRET_VIOLATION_PNG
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
        ax.scatter(g["env_steps"], g["regret"], s=14, alpha=0.5, color=colours[m], lw=0, label=m)
    if rows.empty:
        ax.text(
            0.5, 0.5, "no feasible Delta: no J*, no regret", ha="center", va="center", transform=ax.transAxes
        )
    else:
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("env steps used (training + rollouts)")
    ax.set_ylabel(f"regret J*(Delta) - J(pi) ({how})")
    ax.set_title("what each method spent, and how close it came", fontsize=10)
    ax.grid(alpha=0.3)
    if not rows.empty:
        ax.legend(fontsize=8)
    paths.append(out / REGRET_STEPS_PNG)
    fig.savefig(paths[-1], dpi=130)
    return paths
