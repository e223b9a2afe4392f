"""Entry point of `make bench`: every section, one run, one table (also written to a file)."""

from __future__ import annotations

import importlib
import os
import platform
import sys
from pathlib import Path

import numba

from benchmarks.common import Report

SECTIONS = [
    "benchmarks.grid",
    "benchmarks.probe",
    "benchmarks.continuous",
    "benchmarks.chunking",
    "benchmarks.online",
    "benchmarks.gym",
    "benchmarks.sweep",
    "benchmarks.solve_large",
    "benchmarks.finite",
    "benchmarks.certify",
    "benchmarks.certify_speed",
    "benchmarks.importance",
    "benchmarks.startup",
]


def main() -> int:
    report = Report()
    print(
        f"riskrl bench: {os.cpu_count()} cores, numba {numba.__version__}, "
        f"threading layer threads={numba.config.NUMBA_NUM_THREADS}, Python {platform.python_version()}"
    )
    for name in SECTIONS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
            print(f"  (section {name} not present)")
            continue
        print(f"[{name}]", flush=True)
        module.run(report)
    out = Path(os.environ.get("RISKRL_BENCH_OUT", "/tmp/riskrl-bench.md"))
    out.write_text(report.markdown() + "\n")
    print(f"table written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
