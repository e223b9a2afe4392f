"""The figure of a sweep directory: P_fail and travel return against each swept key.

Reads ``sweep.csv`` (the swept keys beside every column of each cell's risk_summary.csv or
frontier.csv). For each swept key, one column of two panels: Monte Carlo P_fail and travel return
of the greedy policies, mean ± 1 sd over seeds (and over the other swept keys, pooled), one line
per eta, with the 95% Wilson interval of all their rollouts pooled as a thin bar.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pandas as pd

from riskrl.base.stats import wilson_interval
from riskrl.report.figures import agg_figure, eta_color, group_label


def _numeric(values: pd.Series) -> tuple[np.ndarray, list[str]]:
    """x positions and tick labels of a swept key's values (numbers stay numbers)."""
    labels = [str(v) for v in pd.unique(values)]
    try:
        xs = np.array([float(v) for v in labels])
        order = np.argsort(xs)
        return xs[order], [labels[i] for i in order]
    except ValueError:
        return np.arange(len(labels), dtype=float), labels


def write_sweep_figure(sweep: pd.DataFrame, keys: list[str], path: Path, name: str) -> Path | None:
    """sweep.png, or None when the table has no Monte Carlo columns (e.g. a tune-eta sweep)."""
    if not keys or "p_fail_mc" not in sweep or "travel_return_mc" not in sweep:
        return None
    fig = agg_figure((max(7.0, 4.6 * len(keys)), 7.4), "constrained")
    axes = np.asarray(fig.subplots(2, len(keys), squeeze=False))
    group = "delta" if "delta" in sweep else "eta"  # eta learned online: its Delta is the group
    etas = sorted(sweep[group].unique()) if group in sweep else [None]
    for j, key in enumerate(keys):
        xs, labels = _numeric(sweep[key].astype(str))
        for e, eta in enumerate(etas):
            mine = sweep if eta is None else sweep[sweep[group] == eta]
            colour = eta_color(e)
            for row, column in enumerate(("p_fail_mc", "travel_return_mc")):
                g = mine.groupby(mine[key].astype(str))[column]
                mean = np.array([g.mean().get(lab, np.nan) for lab in labels])
                sd = np.array([g.std(ddof=1).get(lab, np.nan) for lab in labels])
                ax = axes[row, j]
                label = group_label(group, eta) if eta is not None else None
                ax.plot(xs, mean, "o-", color=colour, label=label)
                ax.fill_between(
                    xs, mean - np.nan_to_num(sd), mean + np.nan_to_num(sd), color=colour, alpha=0.2
                )
                if column == "p_fail_mc" and "mc_episodes" in mine:
                    n = mine.groupby(mine[key].astype(str))["mc_episodes"].sum()
                    k = (mine["p_fail_mc"] * mine["mc_episodes"]).groupby(mine[key].astype(str)).sum()
                    lo, hi = wilson_interval(
                        np.round([k.get(lab, 0) for lab in labels]),
                        np.array([n.get(lab, 1) for lab in labels]),
                    )
                    ax.vlines(xs, lo, hi, color=colour, lw=3, alpha=0.8)
        axes[0, j].set_ylim(-0.02, 1.02)
        axes[0, j].set_ylabel("P_fail (Monte Carlo)")
        axes[1, j].set_ylabel("travel return (Monte Carlo)")
        for ax in axes[:, j]:
            ax.set_xticks(xs, labels)
            ax.set_xlabel(key)
            ax.grid(alpha=0.3)
        axes[0, j].legend(fontsize=8)
    text = (
        f"{name}: greedy policies' P_fail and travel return against each swept key; mean ± 1 sd over "
        "seeds (band; other swept keys pooled), 95% Wilson interval of the pooled rollouts (bar)"
    )
    fig.suptitle(textwrap.fill(text, int(fig.get_figwidth() * 12)), fontsize=10)
    fig.savefig(path, dpi=130)
    return Path(path)
