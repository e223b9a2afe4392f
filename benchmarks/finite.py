"""Finite models: the general tabular path against the grid's compiled path, and the exact
solvers at scale on the racetrack and on a 250,000-state model given as arrays.

* Q-learning, TD(0) and MC env steps/s on the paper grid, as a GridModel (its constants: 4
  actions, 3 successors, one start) and as the same arrays in a FiniteModel (counts read from
  the arrays); the racetrack's Q-learning (9 actions, 2 successors, a start distribution).
* `riskrl solve experiments/racetrack-large.yaml --eta-max 2000 --delta 0.01 0.05 0.1`
  (56,378 states; target < 60 s) and `riskrl solve` of a 250,000-state `env.type: finite` model
  read from an .npz (the large track at max_speed 9, written out as arrays; target < 180 s).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from benchmarks.common import Report, best_of
from riskrl.algorithms.common import RewardSpec, TDSpec, TrainSpec
from riskrl.algorithms.mc import mc_grid
from riskrl.algorithms.q_learning import q_learning
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_grid
from riskrl.base import rng
from riskrl.base.config import load_experiment
from riskrl.envs.finite import as_finite
from riskrl.envs.racetrack import build_racetrack
from riskrl.worlds import Runs, world_of

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"racetrack-large": 60.0, "finite-250k": 180.0}


def _rates(report: Report, model, label: str, exp, seeds: int, episodes: int) -> dict[str, float]:
    rewards = RewardSpec.from_config(exp.rewards)
    settings = TrainSpec(gamma=1.0, max_steps=1000, log_every=100)
    td_settings = TDSpec(max_steps=100, timeout_fail=True, log_every=100)
    etas = np.array(exp.rewards.eta, dtype=float)
    runs = Runs(etas, np.arange(seeds))
    values = schedule_values(exp.train.schedule, episodes)
    streams = runs.streams(0, rng.PHASE_TRAIN)
    q, _ = q_learning(model, rewards, runs.eta, values, values, settings, streams)
    policy = q.argmax(axis=-1)
    size = f"{len(etas)} eta x {seeds} seeds x {episodes:,} ep"
    out = {}
    for name, fn in (
        (
            "q_learning",
            lambda: int(
                q_learning(model, rewards, runs.eta, values, values, settings, streams)[1].steps.sum()
            ),
        ),
        (
            "td",
            lambda: td_grid(
                model, policy, values, td_settings, runs.streams(0, rng.PHASE_TD), group=runs.eta
            )[2],
        ),
        (
            "mc",
            lambda: int(
                mc_grid(model, policy, rewards, episodes, 100, runs.streams(0, rng.PHASE_MC)).steps.sum()
            ),
        ),
    ):
        seconds, steps = best_of(fn)
        out[name] = report.add(f"{label} {name}", size, "all", steps, seconds)
    return out


def _solve(args: list[str], cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "riskrl", "-q", "solve", *args, "--force"], check=True, cwd=cwd,
                   capture_output=True)  # fmt: skip
    return time.perf_counter() - t0


def _verdict(name: str, wall: float) -> str:
    target = TARGETS[name]
    return f"{wall:.1f} s wall ({'meets' if wall < target else 'MISSES'} target < {target:g} s)"


def run(report: Report) -> None:
    grid = load_experiment(ROOT / "experiments" / "paper-grid.yaml")
    model = world_of(grid).model
    fast = _rates(report, model, "grid path, paper grid", grid, 10, 100_000)
    general = _rates(report, as_finite(model), "finite path, paper grid", grid, 10, 100_000)
    report.note(
        "the paper grid through the finite-model path / through the grid's compiled path: "
        + ", ".join(f"{k} {general[k] / fast[k]:.2f}x" for k in fast)
        + " (the same kernel source; a GridModel compiles its constants)"
    )
    track = load_experiment(ROOT / "experiments" / "racetrack.yaml")
    _rates(report, world_of(track).model, "racetrack (23,654 states)", track, 4, 20_000)

    with tempfile.TemporaryDirectory(prefix="riskrl-bench-finite-") as tmp:
        tmp = Path(tmp)
        tiny = ROOT / "experiments" / "racetrack-tiny.yaml"
        _solve(
            [str(tiny), "--eta-max", "100", "--delta", "0.05", "--out", str(tmp / "warm")], tmp
        )  # JIT cache
        large = ROOT / "experiments" / "racetrack-large.yaml"
        wall = _solve(
            [str(large), "--eta-max", "2000", "--delta", "0.01", "0.05", "0.1", "--out", str(tmp / "rl")], tmp
        )
        n_bp = len(open(tmp / "rl" / "breakpoints.csv").readlines()) - 1
        report.note(
            f"`riskrl solve racetrack-large.yaml --eta-max 2000 --delta 0.01 0.05 0.1` (56,378 states, "
            f"{n_bp} optimal policies): {_verdict('racetrack-large', wall)}"
        )
        exp = load_experiment(large)
        m, _ = build_racetrack(exp.env.track, 9, exp.env.slip)
        start = np.zeros(m.kind.size)
        start[m.start_states] = m.start_prob
        np.savez(tmp / "big.npz", next_state=m.next_state, prob=m.prob, kind=m.kind, start=start)
        cfg = {
            "name": "finite-250k",
            "env": {"type": "finite", "model": "big.npz"},
            "rewards": exp.rewards.model_dump(mode="json") | {"eta": [30.0]},
            "train": {"algorithm": "q_learning"},
        }
        (tmp / "big.yaml").write_text(yaml.safe_dump(cfg))
        wall = _solve(["big.yaml", "--eta-max", "2000", "--delta", "0.05", "--out", "big"], tmp)
        n_bp = len(open(tmp / "big" / "breakpoints.csv").readlines()) - 1
        report.note(
            f"`riskrl solve` of a {m.kind.size:,}-state env.type finite model from an .npz (the large "
            f"track at max_speed 9 as arrays) --eta-max 2000 --delta 0.05 ({n_bp} optimal policies): "
            f"{_verdict('finite-250k', wall)}"
        )
