"""The benchmark's methods: one registry, ``METHODS``, each method declared once.

A ``BenchmarkMethod`` says which rows it gives (``rows``: ``benchmark.csv``'s ``method``
values), its settings section of the suite file (``section``, a pydantic model with the
defaults, shared by methods that share settings) and the smallest training budget they need,
what it computes once per world for all Deltas and seeds (``prepare``), and its outcome of one
(Delta, seed) (``outcomes``: one ``Outcome`` per row, judged by the world). Nothing else
compares a method's name (``tests/test_layout.py``); ``pipelines.benchmark`` builds the suite's
``methods`` and sections from this table and runs whatever it lists.

Methods:

* ``fixed-eta``: the paper's way. Train on an eta grid (``fixed_eta.etas``), the budget split
  evenly over the etas; roll every policy out by Monte Carlo (``mc_episodes``) and keep the best
  MC travel return whose MC P_fail meets Delta (else the smallest MC P_fail). Trained once per
  world and seed, shared by its Deltas.
* ``tune-eta``: bracketing and bisection of eta with a Clopper-Pearson certificate
  (``pipelines.tune``), ``tune.trials`` trials of ``budget / trials`` episodes each.
* ``tune-eta-mixture``: the same with ``--mixture``: the certified per-episode mix of two
  policies (its exact values are linear in the mix).
* ``dual`` and ``pid``: eta learned online beside the policy (``algorithms.multipliers``: dual
  ascent and the PID Lagrangian on the training episodes' failure fraction), the whole budget
  in one training run; each gives two rows: the last iterate (``dual``, ``pid``) and the uniform
  mixture of the greedy policies after the last ``snapshots`` updates (``dual-mix``,
  ``pid-mix``). The ``eta`` column holds the eta the policy was last trained at, ``eta_star``
  the reference's multiplier (grids: the LP's dual; continuous: the slope of the DP mixture hull).
  A ``tune-eta-mixture`` row's ``p_fail_low`` / ``p_fail_high`` are the mix of its two parts'
  Wilson bounds (both hold together with probability >= 90%).

Training-time safety (``Outcome.safety``, benchmark.csv's ``train_failures``, ``train_fail_frac``
and ``cum_violation``) is read from the training logs (``EpisodeLog.counts``) of everything the
method trained: fixed-eta every eta's run (shared by its Deltas), tune-eta every trial, an online
method its one run (shared by its two rows). A failed episode ends unsafe, or at the step cap
with ``risk.timeout: fail`` (as the multiplier's cost counts it); ``train_fail_frac`` is over the
episodes the logs hold (all of them unless the run diverged). Selection, certificate and judging
rollouts are not training (they are in ``env_steps``). ``cum_violation`` is the online methods'
sum over multiplier updates of max(0, cost - Delta), cost the update's training failure fraction
(updates without an episode, after a divergence, add nothing); blank for the offline methods,
which have no per-update cost.

Every seed of a method is an independent replica: master seed ``train.seed = seed``, one run
(``seed`` in ``benchmark.csv`` is that master seed; in a run directory ``seed`` is a seed index
under the experiment's master seed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_TIMEOUT, EpisodeLog, RewardSpec, TrainSpec
from riskrl.algorithms.multipliers import MultiplierSpec, last_trained_eta
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng as rngmod
from riskrl.base.config import Experiment, Float, Int, Multiplier
from riskrl.base.multiplier_methods import METHODS as MULTIPLIER_METHODS
from riskrl.pipelines.common import Progress
from riskrl.pipelines.tune import TuneSettings, tune
from riskrl.worlds import Runs, World, mc_table
from riskrl.worlds.training import learn_online, train

Probability = Annotated[Float, Field(gt=0.0, lt=1.0)]  # strict: no bool, no string
# ``pipelines.benchmark.Suite`` and ``SuiteWorld`` (built from this registry: not imported here)
Suite = SuiteWorld = BaseModel


class FixedEta(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    etas: list[Annotated[Float, Field(ge=0.0)]] = [0.0, 2.0, 5.0, 10.0, 20.0, 35.0, 50.0, 100.0]


class TuneOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    trials: Annotated[Int, Field(gt=1)] = 10
    confidence: Probability = 0.95
    eta_max: Annotated[Float, Field(gt=0.0)] = 1000.0


@dataclass
class Outcome:
    """What a method returned for one seed: its policy's exact values and what it cost."""

    travel_return: float
    p_fail: float
    train_episodes: int
    env_steps: int
    seconds: float
    eta: float = math.nan  # the eta of the policy (mixtures: of the safer part)
    note: str = ""
    p_fail_low: float = math.nan  # the judge's 95% interval (exact: the point itself)
    p_fail_high: float = math.nan
    # Training-time safety, from the training logs (``EpisodeLog.counts``; None: not counted)
    train_failures: int | None = None  # failed training episodes (``train_failures``)
    train_logged: int | None = None  # the training episodes the logs hold (all, unless diverged)
    cum_violation: float = math.nan  # online methods: sum over updates of max(0, cost - Delta)

    def judgement(self, delta: float, j_star: float) -> dict[str, Any]:
        """benchmark.csv's judged columns of this outcome at ``delta`` against the optimum ``j_star``."""
        return {
            "travel_return": self.travel_return,
            "p_fail": self.p_fail,
            "p_fail_low": self.p_fail_low,
            "p_fail_high": self.p_fail_high,
            "regret": j_star - self.travel_return,
            "violation": max(0.0, self.p_fail - delta),
            "feasible": bool(self.p_fail <= delta + 1e-9),
        }

    def safety(self) -> dict[str, Any]:
        """benchmark.csv's training-time safety columns (module docstring)."""
        counted = self.train_failures is not None and self.train_logged
        return {
            "train_failures": self.train_failures,
            "train_fail_frac": self.train_failures / self.train_logged if counted else math.nan,
            "cum_violation": self.cum_violation,
        }


def failures(world: World, log: EpisodeLog) -> dict[str, int]:
    """``train_failures`` and ``train_logged`` of a training log (every run in it): its episodes
    ending unsafe, and capped ones too with ``risk.timeout: fail`` (the multiplier's cost)."""
    counts = log.counts
    failed = counts[..., OUTCOME_FAIL].sum()
    if world.exp.risk.timeout == "fail":
        failed = failed + counts[..., OUTCOME_TIMEOUT].sum()
    return {"train_failures": int(failed), "train_logged": int(counts.sum())}


def replica(exp: Experiment, master_seed: int, episodes: int | None = None) -> Experiment:
    """The independent replica ``master_seed`` of ``exp``: that master seed, one run (seed index 0)."""
    update = {"seeds": 1, "seed": int(master_seed)}
    if episodes is not None:
        update["episodes"] = int(episodes)
        update["log_every"] = min(exp.train.log_every, int(episodes))
    return exp.model_copy(update={"train": exp.train.model_copy(update=update)})


def _judge(world: World, policy: np.ndarray, master_seed: int, episodes: int, mixture: bool = False) -> dict:
    """The values of one policy (mixture: of the uniform mixture of the K given) by the world's
    judge (``World.judge``: exact and uncapped on grids, Monte Carlo elsewhere, from master
    seed ``master_seed``'s judging streams, which no method draws from: not its training, selection or
    certificate rollouts)."""
    policy = policy if mixture else policy[None]
    streams = rngmod.stream_states(master_seed, np.arange(len(policy)), rngmod.PHASE_JUDGE)
    v = world.judge(policy, streams, episodes, mixture=mixture)
    return {k: float(a[0]) for k, a in v.items()}


def _outcome(judged: dict, **kwargs) -> Outcome:
    return Outcome(
        judged["travel_return"], judged["p_fail"], p_fail_low=judged["p_fail_low"],
        p_fail_high=judged["p_fail_high"], **kwargs,
    )  # fmt: skip


@dataclass
class FixedEtaRuns:
    """One replica's policies on the eta grid with their MC estimates (shared by the Deltas)."""

    etas: np.ndarray
    policies: np.ndarray  # (K, S)
    p_fail_mc: np.ndarray  # (K,)
    travel_mc: np.ndarray  # (K,)
    env_steps: int
    seconds: float
    safety: dict[str, int]  # ``failures`` of all its etas' training runs


def fixed_eta_runs(world: World, suite: Suite, master_seed: int) -> FixedEtaRuns:
    """The replica of master seed ``master_seed`` (``replica``) trained on the eta grid in ``world``."""
    t0 = time.perf_counter()
    etas = np.asarray(suite.fixed_eta.etas, dtype=float)
    per_eta = suite.budget // len(etas)
    e = replica(world.exp, master_seed, per_eta)
    trained = train(world, Runs(etas, np.arange(e.train.seeds)), train=e.train)
    streams = trained.runs.streams(e.train.seed, rngmod.PHASE_MC)
    mc = world.mc(trained.policy, streams, suite.mc_episodes)
    table = mc_table(mc)
    steps = trained.env_steps + int(mc.steps.sum())
    return FixedEtaRuns(
        etas, trained.policy, table["p_fail_mc"], table["travel_return_mc"], steps, time.perf_counter() - t0,
        failures(world, trained.log),
    )  # fmt: skip


def fixed_eta(world: World, runs: FixedEtaRuns, delta: float, suite: Suite, master_seed: int) -> Outcome:
    ok = np.flatnonzero(runs.p_fail_mc <= delta)
    k = int(ok[np.argmax(runs.travel_mc[ok])]) if ok.size else int(np.argmin(runs.p_fail_mc))
    judged = _judge(world, runs.policies[k], master_seed, suite.mc_episodes)
    note = "" if ok.size else "no eta met Delta by MC: the safest kept"
    per_eta = suite.budget // len(runs.etas)
    return _outcome(
        judged, train_episodes=per_eta * len(runs.etas), env_steps=runs.env_steps, seconds=runs.seconds,
        eta=float(runs.etas[k]), note=note, **runs.safety,
    )  # fmt: skip


def tuned(world: World, suite: Suite, delta: float, master_seed: int, mixture: bool) -> Outcome:
    """tune-eta (``mixture``: with --mixture) on the replica ``master_seed`` of ``world``'s experiment;
    the returned policy judged by ``world``."""
    exp = world.exp
    t0 = time.perf_counter()
    opts = suite.tune
    per_trial = suite.budget // opts.trials
    e = replica(exp, master_seed, per_trial)
    settings = TuneSettings(
        delta=delta,
        confidence=opts.confidence,
        eta_max=opts.eta_max,
        mixture=mixture,
        episodes=max(1, suite.mc_episodes // 4),
        max_trials=opts.trials,
        exact=False,
    )
    res = tune(e, settings, world=world)  # the suite's world: its model and caches; e's training
    steps = sum(t.trained.env_steps + int(t.search.steps.sum()) for t in res.trials)
    used = {"train_episodes": res.usage.training_episodes, "env_steps": steps}
    counted = [failures(world, t.trained.log) for t in res.trials]  # every trial's training
    used |= {k: sum(c[k] for c in counted) for k in counted[0]}

    def judged(c) -> dict:
        return _judge(world, res.trials[c.trial].trained.policy[c.row], master_seed, suite.mc_episodes)

    if res.chosen is None:  # nothing certified: the safest candidate is what the method has
        c = res.best_upper
        return _outcome(judged(c), seconds=time.perf_counter() - t0, eta=c.eta, note="not certified", **used)
    c = res.candidates[res.chosen]
    if res.mixture is not None:
        m = res.mixture
        a, b = res.candidates[m.safe], res.candidates[m.risky]
        va, vb = judged(a), judged(b)
        mix = {k: m.q * va[k] + (1 - m.q) * vb[k] for k in va}  # values are linear in the mix
        return _outcome(mix, seconds=time.perf_counter() - t0, eta=a.eta, note=f"mix q={m.q:.3f}", **used)
    return _outcome(judged(c), seconds=time.perf_counter() - t0, eta=c.eta, **used)


def online(world: World, suite: Suite, deltas: list[float], method: str, seeds: list[int]) -> dict:
    """Every (Delta, master seed in ``seeds``) of one world with an online multiplier, in one
    parallel kernel call. Each row is its own stream and multiplier: a row's result does not
    depend on the rows beside it (``tests/test_benchmark_cells.py`` checks split == joined).

    Returns (delta, master seed) -> (last-iterate Outcome, snapshot-mixture Outcome).
    """
    t0 = time.perf_counter()
    exp = world.exp
    spec = MultiplierSpec.from_config(METHODS[method].settings_of(suite), method, exp.risk.timeout == "fail")
    tr = exp.train
    log_every = min(tr.log_every, spec.update_every)
    if spec.update_every % log_every:
        log_every = spec.update_every
    settings = TrainSpec.from_config(tr)._replace(log_every=log_every)
    values = schedule_values(tr.schedule, suite.budget)
    keys = [(d, s) for d in deltas for s in seeds]
    # Seed s is the replica with master seed s (as the other methods), seed index 0.
    streams = np.concatenate([rngmod.stream_states(s, np.array([0]), rngmod.PHASE_TRAIN) for _, s in keys])
    delta = np.array([d for d, _ in keys])
    res = learn_online(world, delta, RewardSpec.from_config(exp.rewards), settings, values, streams, spec)
    seconds = (time.perf_counter() - t0) / len(keys)
    steps = res.log.steps.sum(axis=1)
    trained_at = last_trained_eta(res.eta, res.fail_frac)
    out = {}
    for r, (d, s) in enumerate(keys):
        last = _judge(world, res.snapshots[r, -1], s, suite.mc_episodes)
        mix = _judge(world, res.snapshots[r], s, suite.mc_episodes, mixture=True)
        common = {"train_episodes": suite.budget, "env_steps": int(steps[r]), "seconds": seconds}
        common |= failures(world, EpisodeLog(*(a[r : r + 1] for a in res.log)))
        common["cum_violation"] = float(np.nansum(np.maximum(0.0, res.fail_frac[r] - d)))  # NaN: diverged
        eta = float(trained_at[r])
        note = f"mixture of the last {res.snapshots.shape[1]} greedy policies"
        out[(d, s)] = (_outcome(last, eta=eta, **common), _outcome(mix, eta=eta, note=note, **common))
    return out


# --------------------------------------------------------------------------------------------
# The registry


@dataclass(frozen=True)
class BenchmarkMethod:
    """One method of the benchmark. ``prepare(world, suite, suite_world, seeds, progress)`` runs
    once per cell of the benchmark (a world and its master seeds ``seeds``: all of them in
    process, one per task on a cluster; its result is handed to ``outcomes``; None: nothing to
    share), so a seed's outcome must not depend on the seeds prepared beside it;
    ``outcomes(world, prepared, suite, delta, master_seed)`` gives one Outcome per name of
    ``rows``; ``master_seed`` is the replica (``benchmark.csv``'s ``seed``)."""

    name: str
    outcomes: Callable[[World, Any, Suite, float, int], tuple[Outcome, ...]]
    section: str | None = None  # its settings section of the suite file (``fixed_eta:``, ...)
    settings: type[BaseModel] | None = None  # that section's model (defaults declared there)
    min_budget: Callable[[Any], int] = lambda settings: 1  # episodes the budget must cover
    prepare: Callable[[World, Suite, SuiteWorld, list[int], Progress], Any] | None = None
    rows: tuple[str, ...] = ()  # benchmark.csv's method values (default: the name)

    def __post_init__(self) -> None:
        if not self.rows:
            object.__setattr__(self, "rows", (self.name,))

    def settings_of(self, suite: Suite) -> Any:
        """This method's settings section of ``suite`` (None without one)."""
        return None if self.section is None else getattr(suite, self.section)


def _prepare_fixed(world: World, suite: Suite, w: SuiteWorld, seeds: list[int], progress: Progress) -> dict:
    progress(f"benchmark: {w.name}: fixed-eta grid, {_seeds_text(seeds)}")
    return {s: fixed_eta_runs(world, suite, s) for s in seeds}


def _seeds_text(seeds: list[int]) -> str:
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"{len(seeds)} seeds"


def _online_method(name: str) -> BenchmarkMethod:
    def prepare(world: World, suite: Suite, w: SuiteWorld, seeds: list[int], progress: Progress) -> dict:
        progress(f"benchmark: {w.name}: {name} multiplier, {len(w.deltas)} Deltas x {_seeds_text(seeds)}")
        return online(world, suite, list(w.deltas), name, seeds)

    return BenchmarkMethod(
        name, lambda world, learned, suite, d, s: learned[(d, s)], name, Multiplier,
        prepare=prepare, rows=MULTIPLIER_METHODS[name].rows,
    )  # fmt: skip


_METHODS = (
    BenchmarkMethod(
        "fixed-eta", lambda world, runs, suite, d, s: (fixed_eta(world, runs[s], d, suite, s),),
        "fixed_eta", FixedEta, lambda opts: len(opts.etas), _prepare_fixed,
    ),
    BenchmarkMethod(
        "tune-eta", lambda world, _, suite, d, s: (tuned(world, suite, d, s, mixture=False),),
        "tune", TuneOptions, lambda opts: opts.trials,
    ),
    BenchmarkMethod(
        "tune-eta-mixture", lambda world, _, suite, d, s: (tuned(world, suite, d, s, mixture=True),),
        "tune", TuneOptions, lambda opts: opts.trials,
    ),
    # Online multipliers (every method of ``base.multiplier_methods``) give two rows each: the
    # last iterate, and the uniform mixture of the last ``snapshots`` greedy policies.
    *(_online_method(name) for name in MULTIPLIER_METHODS),
)  # fmt: skip
METHODS: dict[str, BenchmarkMethod] = {m.name: m for m in _METHODS}
NAMES = tuple(METHODS)


def sections() -> dict[str, type[BaseModel]]:
    """The suite file's settings sections (name -> model), in registry order; methods sharing a
    section share its model."""
    out: dict[str, type[BaseModel]] = {}
    for m in _METHODS:
        if m.section is not None and out.setdefault(m.section, m.settings) is not m.settings:
            raise TypeError(f"benchmark method {m.name}: section {m.section} has another model")
    return out
