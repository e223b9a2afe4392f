"""Grid kernels beside the speed-of-light probe (../shared/bench/probe.py) on the same work.

The probe is the leanest Numba kernel of the paper grid's Q-learning and TD(0) (xoshiro256+, the
slip probabilities and rewards as constants, no logging). Both run here, in one process run
after the other, on its work: 400 seeds x 100,000 episodes, eta = 15, epsilon = alpha = 1/k in
block k of 1,000 episodes, training cap 1,000; TD(0) of each seed's greedy policy with cap 100
(a capped episode counts as a failure), all threads. The probe runs in a subprocess (it sets its
own thread count); each side is timed warm, best of ``ROUNDS`` alternated rounds, so load from
elsewhere on the machine hits both alike. Skipped when the probe is absent.

Standalone: ``.venv/bin/python -m benchmarks.probe``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

from benchmarks.common import Report
from riskrl.algorithms.common import RewardSpec, TDSpec, TrainSpec
from riskrl.algorithms.q_learning import q_learning
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_grid
from riskrl.base import rng
from riskrl.base.config import load_experiment
from riskrl.envs.grid import build_grid

ROOT = Path(__file__).resolve().parents[1]
PROBE = ROOT.parent / "shared" / "bench" / "probe.py"
SEEDS, EPISODES, ETA = 400, 100_000, 15.0
ROUNDS = 3
TARGET = 0.8  # riskrl / probe, each kernel (issue 13)


def _probe_rates(threads: int) -> tuple[float, float]:
    """(Q-learning, TD(0)) env steps/s of one probe run."""
    out = subprocess.run(
        [sys.executable, str(PROBE), str(SEEDS), str(EPISODES), str(threads)],
        check=True,
        capture_output=True,
        text=True,
    )
    q_rate, td_rate = (float(x) for x in out.stdout.split()[-2:])
    return q_rate, td_rate


def run(report: Report) -> None:
    if not PROBE.exists():
        report.note(f"probe: {PROBE} not found, section skipped")
        return
    threads = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(threads)
    exp = load_experiment(ROOT / "experiments" / "paper-grid.yaml")
    model, _ = build_grid(exp.env)
    rewards = RewardSpec.from_config(exp.rewards)
    settings = TrainSpec(gamma=1.0, max_steps=1000, log_every=100)
    td_settings = TDSpec(max_steps=100, timeout_fail=True, log_every=100)
    values = schedule_values(exp.train.schedule, EPISODES)
    eta = np.full(SEEDS, ETA)
    streams = rng.stream_states(exp.train.seed, range(SEEDS), rng.PHASE_TRAIN)
    td_streams = rng.stream_states(exp.train.seed, range(SEEDS), rng.PHASE_TD)

    def train() -> tuple[tuple[int, float], np.ndarray]:
        t0 = time.perf_counter()
        q, log = q_learning(model, rewards, eta, values, values, settings, streams)
        return (int(log.steps.sum()), time.perf_counter() - t0), q

    def td(policy: np.ndarray) -> tuple[int, float]:
        t0 = time.perf_counter()
        steps = td_grid(model, policy, values, td_settings, td_streams)[2]
        return steps, time.perf_counter() - t0

    q_learning(model, rewards, eta[:2], values[:10], values[:10], settings, streams[:2])  # JIT
    policy = np.zeros((2, model.kind.size), dtype=np.int64)
    td_grid(model, policy, values[:10], td_settings, td_streams[:2])
    ours: dict[str, tuple[int, float]] = {}  # best (steps, seconds)
    probe = {"q_learning": 0.0, "td": 0.0}
    for _ in range(ROUNDS):
        timing, q = train()
        for name, (steps, seconds) in (("q_learning", timing), ("td", td(q.argmax(axis=-1)))):
            if name not in ours or steps / seconds > ours[name][0] / ours[name][1]:
                ours[name] = (steps, seconds)
        for name, rate in zip(("q_learning", "td"), _probe_rates(threads), strict=True):
            probe[name] = max(probe[name], rate)
    size = f"1 eta x {SEEDS} seeds x {EPISODES:,} ep"
    rates = {}
    for name in ("q_learning", "td"):
        rates[name] = report.add(f"grid {name} (riskrl)", size, threads, *ours[name])
        report.add_rate(f"grid {name} (probe)", size, threads, probe[name])
    for name in ("q_learning", "td"):
        ratio = rates[name] / probe[name]
        verdict = "meets" if ratio >= TARGET else "MISSES"
        report.note(
            f"probe: grid {name} at {ratio:.3f}x the probe's steps/s ({verdict} target {TARGET:.1f}x), "
            f"{threads} threads, best of {ROUNDS}"
        )


def main() -> int:
    report = Report()
    print(f"riskrl bench (probe): numba threads={numba.config.NUMBA_NUM_THREADS}")
    run(report)
    print(report.markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
