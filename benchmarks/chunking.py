"""Progress chunking: training the paper grid (10 seeds x 100,000 episodes, both etas) with the
progress display on (the kernel runs in chunks sized from its speed) against off (one call),
best of 6 alternating calls each, same run; the results are the same bytes (tests/test_chunks.py)."""

from __future__ import annotations

import io
import time
from pathlib import Path

from benchmarks.common import Report
from riskrl.base import progress
from riskrl.base.config import load_experiment
from riskrl.worlds import world_of
from riskrl.worlds.training import train

ROOT = Path(__file__).resolve().parents[1]


def run(report: Report) -> None:
    world = world_of(load_experiment(ROOT / "experiments" / "paper-grid.yaml"))
    train(world)  # warm
    best = {}
    for _ in range(6):  # alternate, one call each: both see the same machine load
        for label, on in (("off", False), ("on", True)):
            progress.configure(on, io.StringIO())
            t0 = time.perf_counter()
            res = train(world)
            best[label] = min(best.get(label, float("inf")), time.perf_counter() - t0)
    progress.configure(False)
    steps = res.env_steps
    report.add("q_learning, progress off", "paper grid 2 eta x 10 seeds", "all", steps, best["off"])
    report.add("q_learning, progress on", "paper grid 2 eta x 10 seeds", "all", steps, best["on"])
    report.note(f"progress chunking at the paper's size: {100 * (best['on'] / best['off'] - 1):+.1f}% time")
