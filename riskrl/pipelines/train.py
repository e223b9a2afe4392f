"""`riskrl train`, `riskrl estimate-risk` and `riskrl run`: experiment -> run directory."""

from __future__ import annotations

import time
from pathlib import Path

from riskrl import io
from riskrl.base.config import load_experiment
from riskrl.base.errors import BadInput, RiskInterrupted
from riskrl.pipelines.common import Progress, default_out, quiet
from riskrl.worlds import world_of


def train(
    experiment: Path, out: Path | None = None, overrides: list[str] = (), force: bool = False,
    progress: Progress = quiet,
) -> Path:  # fmt: skip
    """Load, train every (eta, seed) run, write a run directory; returns its path."""
    exp = load_experiment(experiment, list(overrides))
    world = world_of(exp)
    out = out or default_out(exp.name)
    with io.staged_dir(out, force) as tmp:
        t0 = time.perf_counter()
        result = world.train(progress=progress)
        io.write_train(tmp, world, result, time.perf_counter() - t0)
    progress(f"wrote {out}")
    return out


def estimate_risk(
    run: Path, methods: str | None = None, overrides: list[str] = (), progress: Progress = quiet
) -> None:
    """Estimate P_fail of every policy of a run directory by the chosen methods (comma list)."""
    for item in overrides:
        if not item.startswith("risk."):
            raise BadInput(f"--set {item}: estimate-risk only overrides risk.* keys")
    exp = io.read_config(run, list(overrides))
    world = world_of(exp)
    chosen = world.parse_methods(methods)
    with io.locked(run, "run estimate-risk"):
        io.read_manifest(run)
        runs = io.read_runs(run, world)
        policy = io.read_policy(run, world)
        t0 = time.perf_counter()
        res = world.estimate_risk(runs, policy, chosen, progress=progress)
        for note in io.write_risk(run, world, res, time.perf_counter() - t0):
            progress(note)
    progress(f"wrote {run / io.RISK_SUMMARY_CSV}")


def run(
    experiment: Path, out: Path | None = None, overrides: list[str] = (), force: bool = False,
    progress: Progress = quiet,
) -> Path:  # fmt: skip
    """Train, then estimate risk by every method that applies. A KeyboardInterrupt during the
    risk phase is re-raised as ``RiskInterrupted`` naming the finished run directory."""
    path = train(experiment, out, overrides, force, progress)
    try:
        estimate_risk(path, None, [], progress)
    except KeyboardInterrupt:
        raise RiskInterrupted(path) from None
    return path
