"""Anytime curves of `riskrl benchmark`: each method's output at fixed budget checkpoints.

A suite with an ``anytime:`` section (``checkpoints: N``, ``first: F``; off without it, so a
suite without the key writes what it wrote before) judges every method at N training budgets,
log-spaced from ``F * budget`` to ``budget`` (rounded down to whole episodes). The **output of a
method at budget b** is what the method returns when it is run from the same seed with ``budget
= b`` and everything else of the suite unchanged: fixed-eta trained on its eta grid with ``b /
len(etas)`` episodes per eta and its MC selection, tune-eta's search with ``b / trials``
episodes per trial, an online method's one run of ``b`` episodes (its last iterate and its
snapshot mixture). It is not a snapshot of the longer run: every method's schedules (epsilon,
alpha) and splits depend on the budget, so a prefix of the full run is not what the method would
have returned. The last checkpoint is the benchmark's own run (its benchmark.csv row, not a
re-run), so the curve ends at the final judgement bit for bit. Each output is judged by the
world's judge exactly as the final one (``Outcome.judgement``: exact on grids, Monte Carlo with
a Wilson interval in continuous worlds, from the replica's judging streams).

``anytime.csv`` has one row per (world, Delta, method, seed, checkpoint). The scalars per
benchmark.csv row are ``regret_auc`` and ``violation_auc``: the area under the regret (violation)
curve over log budget, trapezoidal, divided by the log-budget range (so a mean regret per
decade of budget, in regret's units; one checkpoint: its regret). A violating policy's regret is
taken as it is (it may be negative): read ``regret_auc`` beside ``violation_auc``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Annotated, Any

import numpy as np
import pandas as pd
from pydantic import BaseModel, ConfigDict, Field

from riskrl.base.config import Float, Int
from riskrl.pipelines.benchmark_external import method_rows
from riskrl.pipelines.benchmark_methods import Outcome

KEYS = ["world", "delta", "method", "seed"]


class Anytime(BaseModel):
    """The suite's ``anytime:`` section."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    checkpoints: Annotated[Int, Field(gt=0)] = 10
    first: Annotated[Float, Field(gt=0.0, le=1.0)] = 0.01  # the first checkpoint, a fraction of budget


def checkpoints(budget: int, anytime: Anytime) -> list[int]:
    """The training budgets of the checkpoints: ``anytime.checkpoints`` log-spaced budgets from
    ``first * budget`` to ``budget``, rounded down (the last is ``budget``)."""
    n = anytime.checkpoints
    first = math.log(anytime.first * budget)
    points = [math.exp(first + (math.log(budget) - first) * i / (n - 1)) for i in range(n)] if n > 1 else []
    return [*(int(math.floor(b + 1e-9)) for b in points[:-1]), int(budget)]


def check(budget: int, anytime: Anytime, min_budget: int) -> None:
    """ValueError (naming the key) unless the checkpoints are distinct and each covers
    ``min_budget`` (every eta / trial of every method gets an episode)."""
    b = checkpoints(budget, anytime)
    if any(x >= y for x, y in zip(b, b[1:], strict=False)):
        raise ValueError(f"anytime: checkpoints {b} are not distinct: fewer checkpoints or a smaller first")
    if b[0] < max(1, min_budget):
        raise ValueError(
            f"anytime.first: the first checkpoint ({b[0]} episodes) must give every eta / trial at least "
            f"one episode ({min_budget})"
        )


def anytime_rows(
    suite: Any, suite_world: Any, j_star: Callable[[float], float], outcomes: dict
) -> list[dict[str, Any]]:
    """anytime.csv's rows of one world from its cells' outcomes (``benchmark.run_cell``: keyed by
    (Delta, method, row name, master seed, budget); the last checkpoint, the suite's budget, is the
    benchmark's own run), in the order Delta, method, seed, row, checkpoint."""
    budgets = checkpoints(suite.budget, suite.anytime)
    rows = []
    for d in suite_world.deltas:
        for method, names in method_rows(suite).items():
            for s in range(suite.seeds):
                for name in names:
                    for c, b in enumerate(budgets):
                        out: Outcome = outcomes[(d, method, name, s, b)]
                        rows.append(
                            {
                                "world": suite_world.name,
                                "delta": d,
                                "method": name,
                                "seed": s,
                                "checkpoint": c,
                                "budget": b,
                                "train_episodes": out.train_episodes,
                                "env_steps": out.env_steps,
                                **out.judgement(d, j_star(d)),
                                "train_failures": out.train_failures,
                            }
                        )
    return rows


def areas(anytime: pd.DataFrame) -> pd.DataFrame:
    """Per (world, Delta, method, seed): ``regret_auc`` and ``violation_auc`` (module docstring)."""
    out = []
    for key, g in anytime.groupby(KEYS, sort=False):
        g = g.sort_values("checkpoint")
        x = np.log(g["budget"].to_numpy(float))
        row = dict(zip(KEYS, key, strict=True))
        for name in ("regret", "violation"):
            y = g[name].to_numpy(float)
            if len(x) == 1:
                row[f"{name}_auc"] = float(y[0])
            else:
                row[f"{name}_auc"] = float(np.sum((y[1:] + y[:-1]) / 2 * np.diff(x)) / (x[-1] - x[0]))
        out.append(row)
    return pd.DataFrame(out, columns=[*KEYS, "regret_auc", "violation_auc"])


__all__ = ["Anytime", "anytime_rows", "areas", "check", "checkpoints"]
