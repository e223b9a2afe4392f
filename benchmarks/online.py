"""Online multipliers: what learning eta beside the policy costs on the paper grid.

Three Deltas x 10 seeds x 100,000 episodes (``experiments/paper-grid-dual.yaml``), best of 3
alternating calls each, same run:

* the plain Q-learning kernel on the same 30 runs at a fixed eta (one call);
* ``q_learning_online``: the same kernel in chunks of ``update_every`` = 1,000 episodes with the
  dual update between them (100 calls; the greedy policy is copied after each);
* ``World.train`` with the constraint section: the above plus the exact P_fail of every run's
  greedy policy after every update (3,000 policy evaluations) and the snapshot mixture.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from benchmarks.common import Report
from riskrl.algorithms.common import RewardSpec, TrainSpec
from riskrl.algorithms.multipliers import MultiplierSpec, q_learning_online
from riskrl.algorithms.q_learning import q_learning
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng
from riskrl.base.config import load_experiment
from riskrl.worlds import world_of
from riskrl.worlds.training import runs_of

ROOT = Path(__file__).resolve().parents[1]


def run(report: Report) -> None:
    exp = load_experiment(ROOT / "experiments" / "paper-grid-dual.yaml")
    world = world_of(exp)
    tr = exp.train
    values = schedule_values(tr.schedule, tr.episodes)
    runs = runs_of(world.exp)
    streams = runs.streams(tr.seed, rng.PHASE_TRAIN)
    rewards, settings = RewardSpec.from_config(exp.rewards), TrainSpec.from_config(tr)
    delta = runs.group
    spec = MultiplierSpec(method="dual", update_every=exp.constraint.update_every)

    def plain():
        _, log = q_learning(world.model, rewards, np.full(runs.n, 26.5), values, values, settings, streams)
        return int(log.steps.sum())

    def online():
        res = q_learning_online(world.model, rewards, delta, values, values, settings, spec, streams)
        return int(res.log.steps.sum())

    def train():
        return train(world).env_steps

    calls = {"plain": plain, "online": online, "train": train}
    for f in calls.values():
        f()  # warm: JIT cache
    best, steps = {}, {}
    for _ in range(3):
        for label, f in calls.items():
            t0 = time.perf_counter()
            steps[label] = f()
            best[label] = min(best.get(label, float("inf")), time.perf_counter() - t0)
    size = "paper grid 3 Delta x 10 seeds"
    report.add("q_learning, fixed eta 26.5", size, "all", steps["plain"], best["plain"])
    report.add("q_learning, dual online", size, "all", steps["online"], best["online"])
    report.add("train, dual + exact tracking", size, "all", steps["train"], best["train"])
    report.note(
        f"online multiplier: {best['online'] - best['plain']:+.2f} s over the plain kernel for 100 "
        f"updates; exact P_fail of every update's greedy policies: {best['train'] - best['online']:+.2f} s "
        "more (the runs take other routes at other etas, so steps differ)"
    )
