"""`make reproduce-figures`: run the paper experiments end to end and draw their figures.

Runs each experiment (train, TD(0), Monte Carlo, exact where it applies) into
``results/<name>/`` and then the report. Existing run directories are replaced.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from riskrl.cli import do_estimate_risk, do_train

EXPERIMENTS = [Path("experiments/paper-grid.yaml")]


def main() -> int:
    t0 = time.perf_counter()
    for exp in EXPERIMENTS:
        out = Path("results") / exp.stem
        do_train(exp, out, [], force=True)
        do_estimate_risk(out, None, [])
    print(f"riskrl: reproduce-figures finished in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
