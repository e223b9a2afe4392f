"""Grid kernels: Q-learning and TD(0) env steps/s, 1 thread and all threads, vs tests/naive.py."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

from benchmarks.common import Report, best_of, thread_counts
from riskrl.algorithms.common import RewardSpec, TDSpec, TrainSpec
from riskrl.algorithms.q_learning import q_learning
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_grid
from riskrl.base import rng
from riskrl.base.config import load_experiment
from riskrl.envs.grid import build_grid
from riskrl.worlds import Runs
from tests import naive

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"q_learning": 100e6, "td": 150e6}


def run(report: Report) -> None:
    exp = load_experiment(ROOT / "experiments" / "paper-grid.yaml")
    model, _ = build_grid(exp.env)
    rewards = RewardSpec.from_config(exp.rewards)
    settings = TrainSpec(gamma=1.0, max_steps=1000, log_every=100)
    td_settings = TDSpec(max_steps=100, timeout_fail=True, log_every=100)
    etas = np.array(exp.rewards.eta)
    best: dict[str, float] = {}
    kernel_1t: dict[str, float] = {}
    for seeds, episodes in ((10, 100_000), (1000, 5_000)):
        size = f"{len(etas)} eta x {seeds} seeds x {episodes:,} ep"
        runs = Runs(etas, np.arange(seeds))
        values = schedule_values(exp.train.schedule, episodes)
        streams = runs.streams(0, rng.PHASE_TRAIN)
        q, _ = q_learning(model, rewards, runs.eta, values, values, settings, streams)
        policy = q.argmax(axis=-1)
        td_streams = runs.streams(0, rng.PHASE_TD)
        for threads in thread_counts():
            numba.set_num_threads(threads)

            def train(runs=runs, values=values, streams=streams) -> int:
                log = q_learning(model, rewards, runs.eta, values, values, settings, streams)[1]
                return int(log.steps.sum())

            def td(policy=policy, values=values, td_streams=td_streams, group=runs.eta) -> int:
                return td_grid(model, policy, values, td_settings, td_streams, group=group)[2]

            for name, fn in (("q_learning", train), ("td", td)):
                seconds, steps = best_of(fn)
                rate = report.add(f"grid {name}", size, threads, steps, seconds)
                if threads == thread_counts()[-1]:  # the verdict: all threads, worst size
                    best[name] = min(best.get(name, float("inf")), rate)
                if threads == 1:
                    kernel_1t[name] = max(kernel_1t.get(name, 0.0), rate)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    # The plain-Python references of tests/naive.py, on the same model.
    values = schedule_values(exp.train.schedule, 2_000)
    t0 = time.perf_counter()
    gen = naive.generator(0, 0, rng.PHASE_TRAIN)
    q_ref, episodes_ref = naive.q_learning(model, 1.0, 5.0, 1.0, 15.0, values, values, 1000, gen)
    steps = sum(e[1] for e in episodes_ref)
    ref_q = report.add(
        "grid q_learning (reference)", "1 seed x 2,000 ep", "py", steps, time.perf_counter() - t0
    )
    policy = q_ref.argmax(axis=1)
    t0 = time.perf_counter()
    gen = naive.generator(0, 0, rng.PHASE_TD)
    naive.td0(model, policy, values, 100, True, gen)
    steps_td = int(
        td_grid(model, policy[None], values, td_settings, rng.stream_states(0, [0], rng.PHASE_TD))[2]
    )
    ref_td = report.add("grid td (reference)", "1 seed x 2,000 ep", "py", steps_td, time.perf_counter() - t0)

    for name, ref in (("q_learning", ref_q), ("td", ref_td)):
        verdict = "meets" if best[name] >= TARGETS[name] else "MISSES"
        report.note(
            f"grid {name}: {best[name] / 1e6:.1f} M steps/s with all threads at every size ({verdict} target "
            f"{TARGETS[name] / 1e6:.0f} M); {best[name] / ref:,.0f}x the plain-Python reference "
            f"({kernel_1t[name] / ref:,.0f}x on 1 thread)"
        )

    # Warm CLI: JIT cache present after the first run.
    out = Path("/tmp") / "riskrl-bench-paper-grid"
    cmd = [
        sys.executable,
        "-m",
        "riskrl.cli",
        "train",
        str(ROOT / "experiments/paper-grid.yaml"),
        "--out",
        str(out),
        "--force",
    ]
    subprocess.run(cmd, check=True, capture_output=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    report.note(f"warm `riskrl train experiments/paper-grid.yaml`: {wall:.2f} s wall (target < 5 s)")
