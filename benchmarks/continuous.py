"""Continuous kernels: semi-gradient SARSA and TD(0) env steps/s, 1 thread and all threads, vs the
plain-Python references of tests/naive.py in the same run.

Standalone: ``.venv/bin/python -m benchmarks.continuous``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numba
import numpy as np

from benchmarks.common import Report, best_of, thread_counts
from riskrl.algorithms.actor_critic import ActorCriticSpec, actor_critic
from riskrl.algorithms.common import RewardSpec, TDSpec, TrainSpec
from riskrl.algorithms.features import build_features
from riskrl.algorithms.sarsa import sarsa
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_continuous
from riskrl.base import rng
from riskrl.base.config import load_experiment
from riskrl.base.config_envs import CompassActions, HeadingActions
from riskrl.envs.continuous import build_continuous, free_angle
from riskrl.exact.continuous_dp import ContinuousReference
from riskrl.worlds import Runs
from tests import naive

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"sarsa": 40e6, "td": 60e6}
SPEEDUP_TARGET = 50.0


def run(report: Report) -> None:
    exp = load_experiment(ROOT / "experiments" / "paper-continuous.yaml")
    model = build_continuous(exp.env)
    spec = build_features(exp.features)
    rewards = RewardSpec.from_config(exp.rewards)
    settings = TrainSpec(gamma=1.0, max_steps=1000, log_every=100, max_weight=1e6)
    td_settings = TDSpec(max_steps=100, timeout_fail=True, log_every=100, max_weight=1e6)
    etas = np.array(exp.rewards.eta, dtype=float)
    best: dict[str, float] = {}
    kernel_1t: dict[str, float] = {}
    for seeds, episodes in ((10, 100_000), (200, 10_000)):
        size = f"{len(etas)} eta x {seeds} seeds x {episodes:,} ep"
        runs = Runs(etas, np.arange(seeds))
        values = schedule_values(exp.train.schedule, episodes)
        streams = runs.streams(0, rng.PHASE_TRAIN)
        weights = sarsa(model, spec, rewards, runs.eta, values, values, settings, streams)[0]
        td_streams = runs.streams(0, rng.PHASE_TD)
        for threads in thread_counts():
            numba.set_num_threads(threads)

            def train(runs=runs, values=values, streams=streams) -> int:
                log = sarsa(model, spec, rewards, runs.eta, values, values, settings, streams)[1]
                return int(log.steps.sum())

            def td(weights=weights, values=values, td_streams=td_streams, runs=runs) -> int:
                return td_continuous(model, spec, weights, values, td_settings, td_streams, group=runs.eta)[2]

            for name, fn in (("sarsa", train), ("td", td)):
                seconds, steps = best_of(fn)
                rate = report.add(f"continuous {name}", size, threads, steps, seconds)
                if threads == thread_counts()[-1]:  # the verdict: all threads, worst size
                    best[name] = min(best.get(name, float("inf")), rate)
                if threads == 1:
                    kernel_1t[name] = max(kernel_1t.get(name, 0.0), rate)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    # The plain-Python references of tests/naive.py on the same world and features.
    env = {
        "box": exp.env.box,
        "obstacles": exp.env.obstacles,
        "goals": exp.env.goals,
        "start": exp.env.start,
        "step": exp.env.step,
        "noise_std": exp.env.noise_std,
        "collision": exp.env.collision,
    }
    f = exp.features
    feat = {"type": f.type, "low": f.low, "high": f.high, "width": f.width, "tilings": f.tilings}
    values = schedule_values(exp.train.schedule, 2_000)
    t0 = time.perf_counter()
    gen = naive.generator(0, 0, rng.PHASE_TRAIN)
    w_ref, episodes_ref = naive.semi_gradient_sarsa(env, feat, 1.0, 5.0, 1.0, 70.0, values, values, 1000, gen)
    steps = sum(e[1] for e in episodes_ref)
    ref_sarsa = report.add(
        "continuous sarsa (reference)", "1 seed x 2,000 ep", "py", steps, time.perf_counter() - t0
    )
    alpha = values[:500]
    t0 = time.perf_counter()
    gen = naive.generator(0, 0, rng.PHASE_TD)
    naive.semi_gradient_td0(env, feat, w_ref, alpha, 100, True, gen)
    seconds = time.perf_counter() - t0
    steps_td = td_continuous(
        model, spec, np.array(w_ref)[None], alpha, td_settings, rng.stream_states(0, [0], rng.PHASE_TD)
    )[2]
    ref_td = report.add("continuous td (reference)", "1 seed x 500 ep", "py", steps_td, seconds)

    actor_critic_ratio(report, settings)
    dp_headings(report, exp)
    for name, ref in (("sarsa", ref_sarsa), ("td", ref_td)):
        verdict = "meets" if best[name] >= TARGETS[name] else "MISSES"
        speedup = best[name] / ref
        report.note(
            f"continuous {name}: {best[name] / 1e6:.1f} M steps/s, all threads, every size "
            f"({verdict} target "
            f"{TARGETS[name] / 1e6:.0f} M); {speedup:,.0f}x the plain-Python reference "
            f"({'meets' if speedup >= SPEEDUP_TARGET else 'MISSES'} {SPEEDUP_TARGET:.0f}x; "
            f"{kernel_1t[name] / ref:,.0f}x on 1 thread)"
        )


def actor_critic_ratio(report: Report, settings) -> None:
    """Issue 19's target: the actor-critic at >= 0.6x the steps/s of compass SARSA on the same
    world (experiments/quick-continuous-ac.yaml: the paper world, 8 tilings; its free angle for
    the actor-critic at the default options, the compass for SARSA), interleaved, best of 3, all
    threads."""
    exp = load_experiment(ROOT / "experiments" / "quick-continuous-ac.yaml")
    ac_model = build_continuous(exp.env)
    assert free_angle(ac_model)
    model = build_continuous(exp.env.model_copy(update={"actions": CompassActions()}))
    spec = build_features(exp.features)
    rewards = RewardSpec.from_config(exp.rewards)
    opts = exp.train.actor_critic
    ac_settings = ActorCriticSpec(*settings, opts.std, opts.actor_ratio, opts.explore, opts.natural)
    episodes = 100_000
    runs = Runs(np.array(exp.rewards.eta, dtype=float), np.arange(10))
    values = schedule_values(exp.train.schedule, episodes)
    streams = runs.streams(0, rng.PHASE_TRAIN)

    def train_sarsa() -> int:
        return int(sarsa(model, spec, rewards, runs.eta, values, values, settings, streams)[1].steps.sum())

    def train_actor_critic() -> int:
        return int(
            actor_critic(ac_model, spec, rewards, runs.eta, values, ac_settings, streams)[1].steps.sum()
        )

    rates = {}
    size = f"{len(exp.rewards.eta)} eta x 10 seeds x {episodes:,} ep"
    for name, fn in (("sarsa (8 tilings)", train_sarsa), ("actor-critic", train_actor_critic)):
        seconds, steps = best_of(fn)
        rates[name] = report.add(f"continuous {name}", size, "all", steps, seconds)
    ratio = rates["actor-critic"] / rates["sarsa (8 tilings)"]
    report.note(
        f"continuous actor-critic: {ratio:.2f}x the steps/s of compass SARSA on the paper world, "
        f"8 tilings ({'meets' if ratio >= 0.6 else 'MISSES'} 0.6x; options std {opts.std}, "
        f"natural {opts.natural}, explore {opts.explore}; the learners' episodes differ in length)"
    )


def dp_headings(report: Report, exp, count: int = 64, etas: tuple[float, ...] = (15.0, 70.0)) -> None:
    """Issue 19's target: the DP reference over ``count`` headings on the paper world (120 cells)
    under 2 minutes: kernel build, value iteration at each eta and the DP evaluation, wall time."""
    env = exp.env.model_copy(update={"actions": HeadingActions(type="headings", count=count)})
    t0 = time.perf_counter()
    ref = ContinuousReference.build(build_continuous(env))
    built = time.perf_counter() - t0
    p_fail = []
    for eta in etas:
        sol = ref.solve(exp.rewards.step_cost, exp.rewards.goal_reward, eta)
        p_fail.append(ref.evaluate(sol)["p_fail_dp"])
    total = time.perf_counter() - t0
    report.note(
        f"continuous DP over {count} headings, {ref.grid.n:,} cells: {total:.1f} s wall (kernel "
        f"{built:.1f} s; value iteration and evaluation at eta {', '.join(f'{e:g}' for e in etas)}: "
        f"P_fail {', '.join(f'{p:.4f}' for p in p_fail)}) "
        f"({'meets' if total < 120 else 'MISSES'} 2 min)"
    )


def main() -> int:
    report = Report()
    print(f"riskrl bench (continuous): numba threads={numba.config.NUMBA_NUM_THREADS}")
    run(report)
    print(report.markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
