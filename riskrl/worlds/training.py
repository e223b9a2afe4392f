"""The learner layer: training a world's runs with its learner (``worlds.learners``).

``train(world, runs)`` trains the runs it is given -- fixed etas, or Deltas with eta learned
online (an experiment's ``constraint:`` section) -- with the world's ``train.algorithm``; the
timing, the progress lines and the online multiplier's log live here, not in the world, so one
world serves every run of a tune or a benchmark (and keeps its cache of exact values).
``train=`` replaces the experiment's ``train:`` section (a replica's master seed, episodes).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from riskrl.algorithms.common import RewardSpec, TrainSpec
from riskrl.algorithms.multipliers import MultiplierSpec, OnlineResult
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import progress as progress_display
from riskrl.base import rng as rngmod
from riskrl.base.config import Train
from riskrl.base.errors import BadInput
from riskrl.worlds.learners import Learner, learner_of
from riskrl.worlds.runs import OnlineLog, Runs, TrainResult, runs_of

if TYPE_CHECKING:
    from riskrl.worlds.base import Progress, World


def _quiet(_: str) -> None:
    pass


def learner(world: World) -> Learner:
    """The registry entry of the world's ``train.algorithm``."""
    return learner_of(world.learner)


def train(
    world: World, runs: Runs | None = None, progress: Progress = _quiet, train: Train | None = None
) -> TrainResult:
    """Train ``runs`` (default: every run of the world's experiment) with the world's learner:
    at their fixed etas, or (runs keyed by Delta) with eta learned online."""
    runs = runs_of(world.exp) if runs is None else runs
    tr = world.exp.train if train is None else train
    if runs.key != "eta":
        return train_online(world, runs, progress, tr)
    lr = learner(world)
    progress(
        f"train: {lr.text(world)}, {len(runs.etas)} eta x {len(runs.seeds)} seeds x {tr.episodes:,} episodes"
    )
    values = schedule_values(tr.schedule, tr.episodes)
    rewards, settings = RewardSpec.from_config(world.exp.rewards), TrainSpec.from_config(tr)
    streams = runs.streams(tr.seed, rngmod.PHASE_TRAIN)
    # One episode of one run first (same types, copies of the streams): loads the kernel
    # from the JIT cache, so the timing below is the kernel's execution only.
    t0 = time.perf_counter()
    lr.learn(world, runs.first(), rewards, settings, values[:1], streams[:1])
    load = time.perf_counter() - t0
    t0 = time.perf_counter()
    chunker = progress_display.ticker("train", runs.n)
    params, log, diverged = lr.learn(world, runs, rewards, settings, values, streams, chunker)
    seconds = time.perf_counter() - t0
    steps = int(log.steps.sum())
    progress(f"train: {steps:,} env steps in {seconds:.2f} s ({steps / seconds / 1e6:.1f} M steps/s)")
    _warn_diverged(world, runs, diverged, progress, tr, online=False)
    policy = world.policy_from_params(params)
    start = world.start_actions(policy)
    return TrainResult(
        runs, params, policy, start, log, diverged, steps, seconds, load, action_names=world.action_names
    )


def _warn_diverged(
    world: World, runs: Runs, diverged: np.ndarray, progress: Progress, tr: Train, online: bool
) -> None:
    if diverged.any():
        progress(
            f"WARNING: {int(diverged.sum())} of {runs.n} runs diverged (a weight non-finite or "
            f"|w| > train.max_weight = {tr.max_weight:g}) and stopped early: "
            f"{runs.describe(diverged)}; they are flagged diverged in train.csv and "
            "risk_summary.csv" + (" (their eta is held from then on)" if online else "")
        )


def learn_online(world: World, delta, rewards, settings, values, streams, spec, track=None) -> OnlineResult:
    """The world's learner with an online multiplier (``algorithms.multipliers``)."""
    lr = learner(world)
    if lr.online is None:
        raise BadInput(f"train.algorithm: {lr.name} has no learner with an online multiplier")
    return lr.online(world, delta, rewards, settings, values, streams, spec, track)


def load_online(world: World, delta, rewards, settings, values, streams, spec) -> None:
    """One episode of the first run with an online multiplier: loads (or compiles) the
    kernels from the JIT cache, so that what is timed next is their execution."""
    one = settings._replace(log_every=1)
    warm = spec._replace(update_every=1, greedy_cost=False)  # no tracking for the one episode
    learn_online(world, delta[:1], rewards, one, values[:1], streams[:1], warm)


def train_online(
    world: World, runs: Runs, progress: Progress = _quiet, tr: Train | None = None
) -> TrainResult:
    """Train every (Delta, seed) run with eta learned online (``exp.constraint``): the
    multiplier's log, each update's greedy P_fail (``World.online_values``) and the last snapshots."""
    exp = world.exp
    tr, con = exp.train if tr is None else tr, exp.constraint
    spec = MultiplierSpec.from_config(con, con.method, exp.risk.timeout == "fail", con.cost == "greedy")
    progress(
        f"train: {learner(world).text(world)} with eta learned online ({con.method}, an update every "
        f"{con.update_every:,} episodes), {len(runs.groups)} Delta x {len(runs.seeds)} seeds x "
        f"{tr.episodes:,} episodes; P_fail of each update's greedy policy: {world.track_label}"
    )
    values = schedule_values(tr.schedule, tr.episodes)
    rewards, settings = RewardSpec.from_config(exp.rewards), TrainSpec.from_config(tr)
    streams = runs.streams(tr.seed, rngmod.PHASE_TRAIN)
    n_updates = -(-tr.episodes // con.update_every)
    ticker = progress_display.ticker("train", runs.n)

    def track(policy: np.ndarray, k: int) -> np.ndarray:
        if ticker is not None:
            ticker.next(min((k + 1) * con.update_every, tr.episodes), tr.episodes)
        return world.online_values(policy, runs, (0, k))[0]

    # One episode of one run first (as ``train``): loads the kernel from the JIT cache.
    t0 = time.perf_counter()
    load_online(world, runs.group[:1], rewards, settings, values, streams, spec)
    load = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = learn_online(world, runs.group, rewards, settings, values, streams, spec, track)
    seconds = time.perf_counter() - t0  # the kernel's execution and the tracking
    steps = int(res.log.steps.sum())
    progress(
        f"train: {steps:,} env steps in {seconds:.2f} s, with the P_fail of {n_updates} "
        "greedy policies per run"
    )
    _warn_diverged(world, runs, res.diverged, progress, tr, online=True)
    episode = np.minimum((np.arange(n_updates) + 1) * con.update_every, tr.episodes)
    mixture = mixture_values(world, res.snapshots, runs)
    ref = online_reference(world, [float(d) for d in runs.groups])
    eta_star = np.array([r.eta for r in ref.values()])
    j_star = np.array([r.travel_return for r in ref.values()])
    online = OnlineLog(
        episode, res.eta, res.fail_frac, res.tracked, res.final_eta, res.snapshots, mixture, eta_star,
        j_star, world.track_label,
    )  # fmt: skip
    policy = world.policy_from_params(res.params)
    start = world.start_actions(policy)
    return TrainResult(
        runs, res.params, policy, start, res.log, res.diverged, steps, seconds, load, online,
        world.action_names,
    )  # fmt: skip


def mixture_values(world: World, snapshots: np.ndarray, runs: Runs) -> dict[str, np.ndarray]:
    """Per run, the values of the uniform mixture of its K snapshots and of the last one
    (name -> (R,)): p_fail_last / p_fail_mixture, travel_return_last / _mixture. A mixture's
    values are the mean of its members' (linearity in the policy chosen at the start of each
    episode); member j's from ``World.online_values`` with part (1, j)."""
    k = snapshots.shape[1]
    p_fail, travel = np.empty((runs.n, k)), np.empty((runs.n, k))
    for j in range(k):
        p_fail[:, j], travel[:, j] = world.online_values(snapshots[:, j], runs, (1, j))
    return {
        "p_fail_last": p_fail[:, -1],
        "p_fail_mixture": p_fail.mean(axis=1),
        "travel_return_last": travel[:, -1],
        "travel_return_mixture": travel.mean(axis=1),
    }


def online_reference(world: World, deltas: list[float]) -> dict:
    """The optimum of every Delta a constrained training reports beside its runs (J* and
    eta*): the exact one (the LP) where the model is known, else NaN (the continuous DP sweep
    runs in ``benchmark`` and ``solve``, not at train time)."""
    from riskrl.worlds.base import ConstrainedReference  # base imports nothing of this module

    if world.reference_kind.exact:
        return world.constrained_reference(deltas, 0.0)
    nan = float("nan")
    return {d: ConstrainedReference(float(d), False, nan, nan, nan) for d in deltas}


__all__ = ["learn_online", "learner", "load_online", "mixture_values", "online_reference", "runs_of", "train"]
