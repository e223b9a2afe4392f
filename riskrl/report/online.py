"""Figures of constrained runs (eta learned online, ``constraint:`` in the experiment).

* ``multiplier_eta``: each Delta's eta over training, mean +/- 1 sd over seeds, beside the
  constrained optimum's multiplier eta* (the occupancy-measure LP's dual) where it is known.
* ``multiplier_p_fail``: P_fail of the greedy policy after each update (mean +/- 1 sd over seeds)
  against its Delta, with the cost signal the multiplier saw (the failure fraction of the
  training episodes, behaviour policy, exploration included) and, at the end, the snapshot
  mixture's P_fail.

Both read ``multiplier.csv`` / ``multiplier_summary.csv`` (written by ``riskrl train``).
"""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.figure import Figure

from riskrl.base.multiplier_methods import method_of
from riskrl.report import figures as F
from riskrl.report.data import RunData, seed_band
from riskrl.report.panels import panels, seeds_text, suptitle


def fig_multiplier_eta(data: RunData) -> Figure:
    log = data.need("multiplier")
    summary = data.multiplier_summary
    con = data.exp.constraint
    fig, (ax,) = panels(1, (7.5, 5.2))
    top = []
    for e, delta in enumerate(data.groups):
        band = seed_band(data.frame(log, delta), "eta", "delta")
        F.plot_band(ax, band, F.eta_color(e), f"{data.label(delta)}: eta, mean ± 1 sd of {seeds_text(data)}")
        top.append(float((band["mean"] + band["sd"]).max()))
        star = float(data.frame(summary, delta)["eta_star"].iloc[0]) if summary is not None else np.nan
        if np.isfinite(star):
            ax.axhline(
                star,
                color=F.eta_color(e),
                linestyle="--",
                linewidth=1.3,
                label=f"{data.label(delta)}: LP eta* = {star:.2f}",
            )
            top.append(star)
    ax.set_ylim(0, 1.1 * max([*top, 1.0]))
    F.episode_axis(ax)
    ax.set_ylabel("eta (the price of failure)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    gains = method_of(con.method).gains_text(con)
    ref = (
        "dashed: the constrained optimum's multiplier eta* (the LP's dual)"
        if data.world.reference_kind.exact
        else "no eta* line: the optimum's multiplier is not known exactly in this world"
    )
    head = (
        f"{data.exp.name}: eta learned online ({con.method}, {gains}, an update every "
        f"{con.update_every:,} episodes)"
    )
    ax.set_title(textwrap.fill(head, 95) + "\n" + ref, fontsize=10)
    return fig


def fig_multiplier_p_fail(data: RunData) -> Figure:
    log = data.need("multiplier")
    summary = data.multiplier_summary
    n = len(data.groups)
    fig, axes = panels(n, (5.6, 4.4))
    last_episode = float(log["episode"].max())
    for e, (ax, delta) in enumerate(zip(axes, data.groups, strict=True)):
        mine = data.frame(log, delta)
        color = F.eta_color(e)
        greedy = seed_band(mine, "p_fail_greedy", "delta")
        F.plot_band(ax, greedy, color, "greedy policy after each update, mean ± 1 sd", clip=(0.0, 1.0))
        cost = seed_band(mine, "fail_frac", "delta")
        ax.plot(cost["episode"], cost["mean"], color="0.45", linewidth=0.8, linestyle="-.",
                label="training episodes' failure fraction (the cost signal), mean")  # fmt: skip
        ax.axhline(delta, color="k", linestyle=":", linewidth=1.4, label=data.label(delta))
        if summary is not None and "p_fail_mixture" in summary:
            k = int(summary["snapshots"].iloc[0])
            mix = data.frame(summary, delta)["p_fail_mixture"]
            ax.errorbar(
                [last_episode], [mix.mean()], yerr=[[mix.mean() - mix.min()], [mix.max() - mix.mean()]],
                fmt="D", color=color, markeredgecolor="k", capsize=3, zorder=5,
                label=f"mixture of the last {k} snapshots: mean {mix.mean():.3f} (range over seeds)",
            )  # fmt: skip
        ax.set_ylim(0, 1.02)
        F.episode_axis(ax)
        ax.set_ylabel("P_fail")
        star = data.frame(summary, delta)["eta_star"] if summary is not None else None
        infeasible = data.world.reference_kind.exact and star is not None and not np.isfinite(star).any()
        ax.set_title(
            data.label(delta) + (" (infeasible: no policy meets it)" if infeasible else ""), fontsize=10
        )
        ax.legend(fontsize=7, loc="upper right")
    track = "exact (uncapped)" if data.world.reference_kind.exact else (
        f"Monte Carlo ({data.exp.constraint.eval_episodes:,} rollouts per update)"
    )  # fmt: skip
    suptitle(
        fig,
        f"{data.exp.name}: P_fail of the current greedy policy over training, {track}, "
        f"{seeds_text(data)}; the multiplier sees the training episodes (exploring), not the greedy "
        "policy",
        fontsize=10,
    )
    return fig


FIGURES = {"multiplier_eta": fig_multiplier_eta, "multiplier_p_fail": fig_multiplier_p_fail}
