"""Exact solver on large random grid maps: wall time of `riskrl solve` (warm JIT cache).

Maps from ``benchmarks.maps`` (12% hazards, seed 0): 64x64 with ``--eta-max 1000`` (the issue's
first measurement), then 64x64, 128x128 and 256x256 with ``--eta-max 2000 --delta 0.3``. The
256x256 map takes under a minute: it runs unless ``RISKRL_BENCH_SKIP_256=1``.

Also the choice behind ``exact.grid.evaluate_policy``: its sparse LU (P_fail, P_goal and steps
of every state) against Gauss-Seidel sweeps for P_fail alone to 1e-12, on the 128x128 map.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import Report
from benchmarks.maps import experiment, write_experiment
from riskrl.base.config import validate
from riskrl.base.jit import jit
from riskrl.envs.grid import CELL_SAFE, CELL_UNSAFE, build_grid

# side -> seconds asked for `--eta-max 2000 --delta 0.3` (issue 13)
TARGETS = {128: 20.0, 256: 180.0}


def _solve(path: Path, out: Path, args: list[str]) -> float:
    cmd = [sys.executable, "-m", "riskrl.cli", "solve", str(path), *args, "--out", str(out), "--force"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t0


@jit
def _gauss_seidel_p_fail(next_state, prob, policy, kind, p, tol, max_sweeps):
    """P_fail (S,) of a deterministic policy in place by Gauss-Seidel sweeps; sweeps, or -1."""
    n_out = next_state.shape[2]
    for sweep in range(max_sweeps):
        diff = 0.0
        for s in range(kind.size):
            if kind[s] == CELL_SAFE:
                a = policy[s]
                acc = 0.0
                for k in range(n_out):
                    t = next_state[s, a, k]
                    after = 1.0 if kind[t] == CELL_UNSAFE else (p[t] if kind[t] == CELL_SAFE else 0.0)
                    acc += prob[s, a, k] * after
                diff = max(diff, abs(acc - p[s]))
                p[s] = acc
        if diff < tol:
            return sweep + 1
    return -1


def _evaluation_methods(report: Report) -> None:
    from riskrl.exact.breakpoints import GridSolver
    from riskrl.exact.grid import evaluate_policy

    model, _ = build_grid(validate(experiment(128), "bench").env)
    policy = GridSolver(model, 1.0, 5.0).policy(2000.0)
    for fn in (
        lambda: evaluate_policy(model, policy),
        lambda: _gauss_seidel_p_fail(
            model.next_state, model.prob, policy, model.kind, np.zeros(model.kind.size), 1e-12, 10**6
        ),
    ):
        fn()  # compiled / warm
    t0 = time.process_time()
    ev = evaluate_policy(model, policy)
    t_lu = time.process_time() - t0
    p = np.zeros(model.kind.size)
    t0 = time.process_time()
    sweeps = _gauss_seidel_p_fail(model.next_state, model.prob, policy, model.kind, p, 1e-12, 10**6)
    t_gs = time.process_time() - t0
    err = np.abs(p - ev.p_fail)[model.kind == CELL_SAFE].max()
    report.note(
        f"policy evaluation, 128x128 map, optimal policy at eta 2000: sparse LU (P_fail, P_goal, steps) "
        f"{t_lu * 1e3:.0f} ms CPU; Gauss-Seidel (P_fail only, to 1e-12) {sweeps} sweeps, "
        f"{t_gs * 1e3:.0f} ms CPU, max error {err:.0e}"
    )


def run(report: Report) -> None:
    sizes = [64, 128] + ([] if os.environ.get("RISKRL_BENCH_SKIP_256") == "1" else [256])
    with tempfile.TemporaryDirectory(prefix="riskrl-bench-solve-") as tmp:
        tmp = Path(tmp)
        warm = write_experiment(tmp / "warm.yaml", 16)
        _solve(warm, tmp / "warm", ["--eta-max", "200", "--delta", "0.3"])  # JIT cache loaded / built
        runs = [(64, ["--eta-max", "1000"])] + [(n, ["--eta-max", "2000", "--delta", "0.3"]) for n in sizes]
        for n, args in runs:
            path = write_experiment(tmp / f"grid{n}.yaml", n)
            wall = _solve(path, tmp / f"out{n}", args)
            peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
            target = TARGETS.get(n) if "--delta" in args else None
            verdict = (
                "" if target is None else f" ({'meets' if wall < target else 'MISSES'} target < {target:g} s)"
            )
            report.note(
                f"`riskrl solve` {n}x{n} map (12% hazards) {' '.join(args)}: {wall:.1f} s wall{verdict}; "
                f"peak RSS so far {peak_mb:,.0f} MB"
            )
        if len(sizes) == 2:
            report.note("256x256 skipped (RISKRL_BENCH_SKIP_256=1)")
    _evaluation_methods(report)
