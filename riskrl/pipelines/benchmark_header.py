"""benchmark.csv's columns (the results schema) and benchmark.json, the results header.

``COLUMNS`` is the schema of benchmark.csv, in file order, with what each column holds
(docs/benchmark-suites.md lists it; ``tests/test_benchmark_cells.py`` checks the file against
it). Every column is reproducible: the same benchmark gives the same bytes in process, on
``--workers N`` or a scheduler, resumed or not. What never is (wall times, the machine, the
command line) lives in benchmark_timings.csv and benchmark.json.
"""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import riskrl
from riskrl.base.config_envs import file_digest

COLUMNS: dict[str, str] = {
    "world": "the world's name (the benchmark file's worlds, or the suite's)",
    "delta": "Delta, the bound on P_fail of Problem 1",
    "method": "the method's row (fixed-eta, tune-eta, tune-eta-mixture, dual, dual-mix, pid, pid-mix)",
    "seed": "the master seed of the replica (train.seed = seed, one run): not a seed index",
    "reference": "what J* is: exact (the LP optimum over randomised policies) or DP reference",
    "j_star": "J*(Delta): the optimum's travel return (a suite's: its optima.csv, not re-solved)",
    "eta_star": "the optimum's multiplier eta* (grids: the LP's dual; continuous: the hull's slope)",
    "travel_return": "J(pi) of the returned policy (exact on grids, Monte Carlo in continuous worlds)",
    "p_fail": "P_fail(pi) of the returned policy (same judge)",
    "p_fail_low": "the judge's 95% interval's lower end (exact: p_fail itself)",
    "p_fail_high": "its upper end",
    "regret": "j_star - travel_return",
    "violation": "max(0, p_fail - delta)",
    "feasible": "p_fail <= delta (+1e-9)",
    "eta": "the eta the policy was (last) trained at (a mixture: of its safer part)",
    "train_episodes": "training episodes the method used",
    "env_steps": "env steps the method used (training, selection and certificate rollouts)",
    "train_failures": "failed training episodes, from the training logs (unsafe, or capped with "
    "risk.timeout: fail); blank where a method's training is not logged (an external method)",
    "train_fail_frac": "train_failures over the training episodes the logs hold",
    "cum_violation": "online multipliers: the sum over updates of max(0, the update's training failure "
    "fraction - delta); blank for the others",
    "note": "why a row is special (not certified, no eta met Delta, the mixture's weight)",
    "regret_auc": "with anytime: the area under the regret curve over log budget, over the log-budget "
    "range (pipelines.benchmark_anytime); absent without anytime:",
    "violation_auc": "the same for violation",
}

ANYTIME_COLUMNS = ("regret_auc", "violation_auc")  # only with an ``anytime:`` section
PACKAGES = ("numpy", "numba", "scipy", "pandas")


def columns(anytime: bool) -> list[str]:
    """benchmark.csv's columns, in file order, of a benchmark with (or without) ``anytime:``."""
    return [c for c in COLUMNS if anytime or c not in ANYTIME_COLUMNS]


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def results_header(
    suite_settings: dict[str, Any],
    benchmark_file: Path,
    suite: dict[str, str] | None,
    engine: str,
    argv: list[str] | None = None,
) -> dict[str, Any]:
    """benchmark.json: what the results are of (the suite's name and version, or the benchmark
    file's SHA-256), with which code (riskrl's and the numeric packages' versions, Python), on
    what machine, with which settings (the benchmark file, validated, every default filled in),
    by which command line and engine, and the schema of benchmark.csv."""
    path = Path(benchmark_file)
    return {
        "benchmark": suite_settings["name"],
        "suite": suite,  # None: the benchmark file lists its worlds
        "benchmark_file": str(path),
        "benchmark_file_sha256": None if path.is_dir() else file_digest(path.resolve()),
        "riskrl_version": riskrl.__version__,
        "packages": {"python": platform.python_version(), **{p: _version(p) for p in PACKAGES}},
        "machine": {
            "platform": platform.platform(),
            "machine": platform.machine(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
        },
        "settings": suite_settings,
        "engine": engine,
        "command": list(sys.argv if argv is None else argv),
        "columns": columns(suite_settings.get("anytime") is not None),
        "timings": "benchmark_timings.csv: wall_seconds per row of benchmark.csv (not reproducible)",
    }
