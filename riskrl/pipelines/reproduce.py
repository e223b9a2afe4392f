"""`make reproduce-figures`: run the paper experiments end to end and draw their figures.

Runs each experiment (train, TD(0), Monte Carlo, exact where it applies) into
``results/<name>/`` and then the report (``results/<name>/figures/``, ``summary.md``).
Existing run directories are replaced. Progress: a line when each stage starts ("[k/n] name: stage ...")
and one with its time and the running total when it ends.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from riskrl.base.files import SUMMARY_MD
from riskrl.pipelines.report import report_run
from riskrl.pipelines.train import estimate_risk, train

EXPERIMENTS = [Path("experiments/paper-grid.yaml"), Path("experiments/paper-continuous.yaml")]
STAGES = ("train", "estimate risk", "report")


def _print(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _say(msg: str) -> None:
    _print(f"riskrl: {msg}")


@contextlib.contextmanager
def stage(label: str, t_start: float) -> Iterator[None]:
    """Announce a stage, then say how long it took and the running total.

    Plain lines, no live counter: the kernels' own progress lines come in between, and a log
    file (CI) reads the same as a terminal.
    """
    _print(f"{label} ...")
    t0 = time.perf_counter()
    yield
    now = time.perf_counter()
    _print(f"  done: {label} in {now - t0:.1f} s (total {now - t_start:.1f} s)")


def reproduce(experiments: list[Path], results: Path = Path("results")) -> list[str]:
    """Run every experiment and its report; returns the experiments that could not run."""
    t_start = time.perf_counter()
    failed = []
    n = len(experiments) * len(STAGES)
    for i, exp in enumerate(experiments):
        out = results / exp.stem

        def label(j: int, what: str, exp=exp, i=i) -> str:
            return f"[{i * len(STAGES) + j + 1}/{n}] {exp.stem}: {what}"

        if not exp.exists():
            _print(f"riskrl: skipped {exp.stem}: {exp} not found")
            failed.append(exp.stem)
            continue
        with stage(label(0, "train"), t_start):
            train(exp, out, [], force=True, progress=_say)
        with stage(label(1, "estimate risk (TD, MC, exact where it applies)"), t_start):
            estimate_risk(out, None, [], progress=_say)
        with stage(label(2, "report"), t_start):
            rep = report_run(out)
        for line in rep.missing_lines():
            _print(f"riskrl: {line}")
        for name, err in rep.errors.items():
            _print(f"riskrl: error: {exp.stem}: figure {name} failed: {err}")
            failed.append(f"{exp.stem}/{name}")
        _print(f"riskrl: {exp.stem}: figures in {out / 'figures'}, table in {out / SUMMARY_MD}")
    _print(f"riskrl: reproduce-figures finished in {time.perf_counter() - t_start:.1f} s")
    return failed


def main() -> int:
    failed = reproduce(EXPERIMENTS)
    if failed:
        _print(f"riskrl: error: not reproduced: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
