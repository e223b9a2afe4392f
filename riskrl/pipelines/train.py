"""`riskrl train`, `riskrl estimate-risk` and `riskrl run`: experiment -> run directory."""

from __future__ import annotations

import time
from pathlib import Path

from riskrl import io
from riskrl.base.config import load_experiment
from riskrl.base.errors import BadInput, RiskInterrupted, interrupt_code, interrupt_name
from riskrl.pipelines.common import Progress, default_out, guard_memory, quiet
from riskrl.worlds import World, world_of
from riskrl.worlds.base import trained_risk_keys
from riskrl.worlds.risk import estimate_risk as estimate_runs
from riskrl.worlds.risk import parse_methods
from riskrl.worlds.training import train as train_runs


def train(
    experiment: Path, out: Path | None = None, overrides: list[str] = (), force: bool = False,
    progress: Progress = quiet, memory_check: bool = True, risk_follows: bool = False,
) -> Path:  # fmt: skip
    """Load, train every (eta, seed) run, write a run directory; returns its path.

    Refuses, before allocating, a run whose arrays would not fit in memory (``memory_check``;
    ``risk_follows``: count the risk phase of ``run`` too)."""
    exp = load_experiment(experiment, list(overrides))
    world = world_of(exp)
    guard_memory(world, train=True, risk=risk_follows, check=memory_check)
    out = out or default_out(exp.name)
    with io.staged_dir(out, force) as tmp:
        t0 = time.perf_counter()
        result = train_runs(world, progress=progress)
        io.write_train(tmp, world, result, time.perf_counter() - t0)
    progress(f"wrote {out}")
    return out


def estimate_risk(
    run: Path,
    methods: str | None = None,
    overrides: list[str] = (),
    progress: Progress = quiet,
    memory_check: bool = True,
) -> None:
    """Estimate P_fail of every policy of a run directory by the chosen methods (comma list)."""
    for item in overrides:
        if not item.startswith("risk."):
            raise BadInput(f"--set {item}: estimate-risk only overrides risk.* keys")
    io.check_run_dir(run)
    config = (Path(run) / io.CONFIG).read_bytes()
    exp = io.read_config(run, list(overrides))
    world = world_of(exp)
    refuse_trained_overrides(run, world, list(overrides))  # before the run is touched (its lock)
    with io.locked(run, "run estimate-risk"):  # from the first read to the last write
        io.check_writable(run)
        if (Path(run) / io.CONFIG).read_bytes() != config:  # replaced meanwhile: read it again
            exp = io.read_config(run, list(overrides))
            world = world_of(exp)
            refuse_trained_overrides(run, world, list(overrides))
        chosen = parse_methods(world, methods)
        io.read_manifest(run)
        io.check_params(run, world)
        io.check_previous_risk(run, exp)
        guard_memory(world, train=False, risk=True, check=memory_check)
        runs = io.read_runs(run, world)
        policy = io.read_policy(run, world)
        t0 = time.perf_counter()
        res = estimate_runs(world, runs, policy, chosen, progress=progress)
        for note in io.write_risk(run, world, res, time.perf_counter() - t0):
            progress(note)
    progress(f"wrote {run / io.RISK_SUMMARY_CSV}")


def refuse_trained_overrides(run: Path, world: World, overrides: list[str]) -> None:
    """BadInput for a --set item that changes a risk key the run's training read
    (``World.risk_keys_trained``): config.yaml, which estimate-risk rewrites with its overrides,
    must go on reproducing the training. An item that leaves the value as trained passes."""
    read = trained_risk_keys(world)
    if not overrides or not read:
        return
    trained = io.read_config(run).risk
    for key, why in read.items():
        name = key.removeprefix("risk.")
        if getattr(world.exp.risk, name) == getattr(trained, name):
            continue
        item = next((i for i in reversed(overrides) if i.partition("=")[0].strip() in (key, "risk")), key)
        raise BadInput(
            f"--set {item}: training of this constrained run read {key} ({why}) and "
            f"{run / io.CONFIG} must keep it to reproduce the run; retrain with it instead"
        )


def run(
    experiment: Path, out: Path | None = None, overrides: list[str] = (), force: bool = False,
    progress: Progress = quiet, memory_check: bool = True,
) -> Path:  # fmt: skip
    """Train, then estimate risk by every method that applies. A KeyboardInterrupt during the
    risk phase is re-raised as ``RiskInterrupted`` naming the finished run directory."""
    path = train(experiment, out, overrides, force, progress, memory_check, risk_follows=True)
    try:
        estimate_risk(path, None, [], progress, memory_check=False)  # counted above
    except KeyboardInterrupt as e:  # Ctrl-C, SIGTERM, SIGHUP: say that training is complete
        raise RiskInterrupted(path, interrupt_code(e), interrupt_name(e)) from None
    return path
