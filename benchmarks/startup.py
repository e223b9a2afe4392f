"""Start-up: wall time of a warm `riskrl evaluate` and `riskrl certify` on the paper grid
(issue 20's target: under 2 s), and of `import riskrl.gym`, each a fresh process as a user runs
it. Warm: the JIT cache is filled by one run first; best of ``REPEAT`` runs (the machine is
shared, so the best run is the one least disturbed by other load)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks.common import Report
from riskrl.base.config import load_experiment
from riskrl.worlds import world_of

ROOT = Path(__file__).resolve().parent.parent
REPEAT = 5
GYM = "import sys, riskrl.gym; print('pandas' in sys.modules, 'scipy.optimize' in sys.modules)"


def _ran(cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    """cmd run to its end; exit 0, or certify's 3 (refuted / undecided), else an error."""
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env)
    if done.returncode not in (0, 3):
        raise RuntimeError(f"{' '.join(cmd)}: exit {done.returncode}: {done.stderr.strip()}")
    return done


def _best(cmd: Callable[[int], list[str]], cwd: Path, env: dict[str, str]) -> tuple[float, str]:
    """Best wall time of REPEAT runs of cmd(i) after one warm-up run, and its stdout."""
    _ran(cmd(REPEAT), cwd, env)
    best, out = float("inf"), ""
    for i in range(REPEAT):
        t0 = time.perf_counter()
        done = _ran(cmd(i), cwd, env)
        if time.perf_counter() - t0 < best:
            best, out = time.perf_counter() - t0, done.stdout
    return best, out


def run(report: Report) -> None:
    exp = str(ROOT / "experiments/paper-grid.yaml")
    cli = [sys.executable, "-m", "riskrl"]
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        world = world_of(load_experiment(exp))
        np.save(cwd / "west.npy", np.full(world.model.kind.size, 1, dtype=np.int64))  # 1: W
        env = {**os.environ, "PYTHONPATH": f"{cwd}{os.pathsep}{ROOT}"}
        commands = {
            "evaluate": lambda i: [*cli, "evaluate", exp, "west.npy", "--out", f"e{i}"],
            "certify": lambda i: [
                *cli,
                "certify",
                exp,
                "west.npy",
                "--delta",
                "0.5",
                "--out",
                f"c{i}",
            ],
        }
        for name, cmd in commands.items():
            wall, _ = _best(cmd, cwd, env)
            report.note(
                f"warm `riskrl {name}` on the paper grid: {wall:.2f} s wall, best of {REPEAT} (target < 2 s)"
            )
        try:
            import gymnasium  # noqa: F401
        except ModuleNotFoundError:
            return
        wall, out = _best(lambda i: [sys.executable, "-c", GYM], cwd, env)
        pandas, optimize = out.split()
        report.note(
            f"`import riskrl.gym`: {wall:.2f} s wall, best of {REPEAT}; loads pandas: {pandas}, "
            f"scipy.optimize: {optimize}"
        )
