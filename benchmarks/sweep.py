"""Sweep engines: tasks per second and per-task overhead, in-process vs a LocalCluster of 1 and 2
workers, on the same sweep (experiments/sweep-noise.yaml), in one run.

Overhead per task = (wall time - the tasks' own compute time / workers) / tasks: what the engine
adds (start-up of the cluster included, amortised over the tasks).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from benchmarks.common import Report
from riskrl.pipelines.sweep import sweep

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "experiments" / "sweep-noise.yaml"


def run(report: Report) -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        report.note("sweep: dask.distributed not installed (pip install 'riskrl[dist]'); skipped")
        return
    tmp = Path(tempfile.mkdtemp(prefix="riskrl-bench-sweep-"))
    try:
        sweep(SPEC, tmp / "warm")  # JIT cache warm for every engine
        for label, workers in (("in-process", None), ("1 worker", 1), ("2 workers", 2)):
            t0 = time.perf_counter()
            res = sweep(SPEC, tmp / label.replace(" ", "-"), workers=workers)
            wall = time.perf_counter() - t0
            n = len(res.statuses)
            compute = sum(s["seconds"] for s in res.statuses)
            overhead = (wall - compute / (workers or 1)) / n
            report.note(
                f"sweep {SPEC.name} ({n} tasks) {label}: {wall:.2f} s, {n / wall:.2f} tasks/s, "
                f"task compute {compute / n:.3f} s, overhead {overhead * 1000:.0f} ms per task"
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
