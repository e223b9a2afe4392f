"""The leaderboard of a benchmark (issue 21): methods ranked by paired statistics over the
(world, Delta) cells and seeds of benchmark.csv rows.

The score of a run (one method, world, Delta and seed) is its **relative regret**, so that cells
of different return scales (a 64x64 map's J* ~ 150, the paper grid's ~ -4) weigh alike: the
regret J*(Delta) - J(pi) of a feasible policy (P_fail <= Delta) divided by the cell's scale
max(``MIN_SCALE``, |J*(Delta)|), capped at ``CAP`` = 1; a violating policy, or one that never
reaches the goal (non-finite regret), scores ``CAP``: as bad as a feasible policy that loses the
whole of |J*|, never better (a violating policy's raw regret can be negative: it buys return
with risk). Lower is better; 0 is the optimum (a feasible policy may score below 0 against the
continuous worlds' approximate DP reference). (Until 2026-12-18 the score was the raw regret with
the cell's largest finite regret as the penalty: one looping policy's regret of 10^5 then
dominated every aggregate.)

Cells are tasks (a cell whose Delta is infeasible has no J* and no regret, and is left out),
seeds are runs: every method must have the same seeds in every cell (methods
share seeds: common random numbers), which the paired statistics use (``base.paired``):

* per method: the interquartile mean (IQM) of the score with its stratified-bootstrap 95%
  interval, the mean, and the fraction of feasible runs;
* per pair of methods: the probability of improvement P(a < b) and the paired IQM difference;
* the performance profile: the fraction of runs that are feasible with regret <= tau, per tau
  (``profiles.png``);
* beside the ranking (not part of the score): each method's training failures, the mean over
  its runs in the ranked cells of benchmark.csv's ``train_fail_frac`` (``--`` for a
  benchmark.csv written before the column existed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from riskrl.base import paired
from riskrl.base.files import LEADERBOARD_MD, PROFILES_PNG

MIN_SCALE = 1.0  # a cell's scale: max(MIN_SCALE, |J*|) (J* near 0 would blow relative regret up)
CAP = 1.0  # the score of a violating or never-finishing run, and the largest any run scores
KEYS = ("world", "delta")


def score_tables(frame: pd.DataFrame) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], list]:
    """Per method, (tasks, seeds) arrays of scores (relative regret, module docstring) and of
    feasibility, and the tasks' (world, Delta) keys in order. ValueError when the methods' seeds
    differ in some cell."""
    f = frame.copy()
    posed = f.groupby(list(KEYS), sort=False)["regret"].transform(lambda r: r.notna().any())
    f = f[posed.astype(bool)]  # an infeasible Delta has no J*, so no regret: not a task
    regret = f["regret"].to_numpy(float)
    finite = np.isfinite(regret)
    scale = np.maximum(MIN_SCALE, np.abs(f["j_star"].to_numpy(float)))
    ok = f["feasible"].astype(bool).to_numpy() & finite
    f["score"] = np.where(ok, np.minimum(CAP, np.where(finite, regret, 0.0) / scale), CAP)
    f["ok"] = ok
    tasks = list(dict.fromkeys(zip(f["world"], f["delta"], strict=True)))
    methods = list(dict.fromkeys(f["method"]))
    scores, feas = {}, {}
    seeds = None
    for m in methods:
        g = f[f["method"] == m].sort_values(["seed"], kind="stable")
        rows_s, rows_f = [], []
        for t in tasks:
            cell = g[(g["world"] == t[0]) & (g["delta"] == t[1])]
            s = tuple(cell["seed"])
            if seeds is None:
                seeds = s
            if s != seeds:
                raise ValueError(
                    f"method {m} has seeds {list(s)} in cell {t}, other cells or methods {list(seeds)}: "
                    "paired statistics need the same seeds everywhere"
                )
            rows_s.append(cell["score"].to_numpy(float))
            rows_f.append(cell["ok"].to_numpy(bool))
        scores[m], feas[m] = np.array(rows_s), np.array(rows_f)
    return scores, feas, tasks


def training_failures(frame: pd.DataFrame, tasks: list) -> dict[str, float]:
    """Per method, the mean over its runs in ``tasks`` of ``train_fail_frac`` (the fraction of
    its training episodes that failed); empty for a benchmark.csv without the column."""
    if "train_fail_frac" not in frame:
        return {}
    cells = set(tasks)
    f = frame[[(w, d) in cells for w, d in zip(frame["world"], frame["delta"], strict=True)]]
    return {m: float(g["train_fail_frac"].mean()) for m, g in f.groupby("method", sort=False)}


def _pct(x: float) -> str:
    return f"{x:.1%}" if np.isfinite(x) else "--"


def _ci(e: paired.Estimate, digits: int = 3) -> str:
    return f"{e.value:.{digits}f} [{e.low:.{digits}f}, {e.high:.{digits}f}]"


def leaderboard_markdown(frame: pd.DataFrame, seed: int = 0) -> str:
    """The leaderboard page (module docstring) as markdown, methods ranked by IQM score."""
    scores, feas, tasks = score_tables(frame)
    iqms = {m: paired.iqm(s, seed=seed) for m, s in scores.items()}
    methods = sorted(scores, key=lambda m: iqms[m].value)
    n_seeds = next(iter(scores.values())).shape[1]
    lines = [
        "# Leaderboard",
        "",
        f"{len(methods)} methods, {len(tasks)} (world, Delta) cells, {n_seeds} shared seeds each. Score: the "
        "relative regret (J*(Delta) - J) / max(1, |J*|) of a feasible policy, capped at 1; a violating "
        "policy (or one that never reaches the goal) scores 1. Lower is better; 0 is the optimum. "
        "Intervals: 95% "
        "stratified bootstrap over seeds within cells (2,000 resamples, seed "
        f"{seed}).",
        "",
        "Training failures (not part of the score): the fraction of the method's training episodes "
        "that failed, benchmark.csv's train_fail_frac, mean over its runs in these cells.",
        "",
        "| rank | method | IQM score | mean score | feasible runs | training failures |",
        "|---|---|---|---|---|---|",
    ]
    failed = training_failures(frame, tasks)
    for rank, m in enumerate(methods, 1):
        lines.append(
            f"| {rank} | {m} | {_ci(iqms[m])} | "
            f"{_ci(paired.mean(scores[m], seed=seed))} | {feas[m].mean():.0%} | "
            f"{_pct(failed.get(m, np.nan))} |"
        )
    if len(methods) > 1:
        lines += [
            "",
            "## Probability of improvement",
            "",
            "P(row < column): on a cell drawn at random, a run of the row method scores lower (better) "
            "than a run of the column method.",
            "",
            "| | " + " | ".join(methods) + " |",
            "|---" * (len(methods) + 1) + "|",
        ]
        for a in methods:
            cells = [
                "" if a == b else _ci(paired.probability_of_improvement(scores[a], scores[b], seed=seed), 2)
                for b in methods
            ]
            lines.append(f"| {a} | " + " | ".join(cells) + " |")
        best = methods[0]
        lines += [
            "",
            f"## Paired differences against {best}",
            "",
            f"IQM of (method - {best}) over runs paired by (world, Delta, seed): above 0, worse than {best}.",
            "",
            "| method | paired IQM difference |",
            "|---|---|",
        ]
        for m in methods[1:]:
            lines.append(
                f"| {m} | {_ci(paired.paired_difference(scores[m], scores[best], 'iqm', seed=seed))} |"
            )
    return "\n".join(lines) + "\n"


def write_profiles(frame: pd.DataFrame, path: Path, seed: int = 0) -> Path:
    """profiles.png: per method, the fraction of runs feasible with score <= tau, with its band."""
    from riskrl.report.figures import agg_figure

    scores, feas, _ = score_tables(frame)
    taus = np.linspace(0.0, CAP, 101)
    fig = agg_figure((5.5, 3.6), "constrained")
    ax = fig.subplots()
    for i, (m, s) in enumerate(scores.items()):
        v, lo, hi = paired.performance_profile(s, taus, feas[m], seed=seed)
        ax.plot(taus, v, color=f"C{i}", label=m)
        ax.fill_between(taus, lo, hi, color=f"C{i}", alpha=0.2, lw=0)
    ax.set_xlabel("relative regret tau")
    ax.set_ylabel("fraction of runs feasible, score <= tau")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8)
    ax.set_title("Performance profiles (95% bootstrap bands)", fontsize=9)
    fig.savefig(path, dpi=120)
    return path


def write_leaderboard(frame: pd.DataFrame, out: Path, seed: int = 0) -> list[Path]:
    """leaderboard.md and profiles.png in ``out``."""
    md = Path(out) / LEADERBOARD_MD
    md.write_text(leaderboard_markdown(frame, seed))
    return [md, write_profiles(frame, Path(out) / PROFILES_PNG, seed)]


__all__ = [
    "CAP", "MIN_SCALE", "leaderboard_markdown", "score_tables", "training_failures", "write_leaderboard",
    "write_profiles",
]  # fmt: skip
