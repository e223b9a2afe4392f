"""`riskrl benchmark`: Delta-targeting methods side by side, against the constrained optimum.

A suite lists worlds (experiment files), their Delta values, the methods and a training budget
(episodes per method and seed). Every seed is an independent replica (master seed
``train.seed = seed``, one run). For every (world, Delta, method, seed) the returned policy is
judged by the world (``World.judge``): **exactly** on grids (absorbing chain, uncapped), by
Monte Carlo in the true dynamics with a 95% Wilson interval in continuous worlds. Each row has
its travel return J(pi), P_fail(pi), regret ``J*(Delta) - J(pi)`` against the world's reference
(``World.constrained_reference``: the LP optimum over randomised policies on grids, the same
numbers as ``riskrl solve --delta``; in continuous worlds the best mixture of the DP reference's
policies over its eta sweep, an approximation), violation ``max(0, P_fail - Delta)``, feasible or
not, the training episodes and env steps it used, and its wall time.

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

An infeasible Delta (below the world's smallest P_fail) is reported as such per world (J*
blank, every policy infeasible), not a crash.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pandas as pd
from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

from riskrl import io
from riskrl.algorithms.common import RewardSpec, TrainSpec
from riskrl.algorithms.multipliers import MultiplierSpec, last_trained_eta
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng as rngmod
from riskrl.base.config import ConfigError, Experiment, Float, Int, Multiplier, load_experiment, load_model
from riskrl.base.multiplier_methods import DEFAULT as DEFAULT_MULTIPLIER
from riskrl.base.multiplier_methods import METHODS as MULTIPLIER_METHODS
from riskrl.base.stats import bootstrap_interval
from riskrl.pipelines.common import Progress, default_out, quiet
from riskrl.pipelines.tune import TuneSettings, tune
from riskrl.report.benchmark_plots import write_benchmark_figures
from riskrl.worlds import ReferenceKind, Runs, World, mc_table, world_of
from riskrl.worlds.training import learn_online, load_online, train

BENCHMARK_CSV = "benchmark.csv"
BENCHMARK_MD = "benchmark.md"
FIXED_ETA, TUNE_ETA, TUNE_ETA_MIXTURE = "fixed-eta", "tune-eta", "tune-eta-mixture"
# Online multipliers (every method of the registry ``base.multiplier_methods.METHODS``) give two
# rows each: the last iterate, and the uniform mixture of the last ``snapshots`` greedy policies
# (exact values by linearity).
ONLINE = {name: m.rows for name, m in MULTIPLIER_METHODS.items()}
METHODS = (FIXED_ETA, TUNE_ETA, TUNE_ETA_MIXTURE, *ONLINE)

Probability = Annotated[Float, Field(gt=0.0, lt=1.0)]  # strict: no bool, no string


class SuiteWorld(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")]
    experiment: str
    deltas: list[Probability]
    set: list[str] = []


class FixedEta(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    etas: list[Annotated[Float, Field(ge=0.0)]] = [0.0, 2.0, 5.0, 10.0, 20.0, 35.0, 50.0, 100.0]


class TuneOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    trials: Annotated[Int, Field(gt=1)] = 10
    confidence: Probability = 0.95
    eta_max: Annotated[Float, Field(gt=0.0)] = 1000.0


class _SuiteBase(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")]
    worlds: Annotated[list[SuiteWorld], Field(min_length=1)]
    methods: list[Literal[METHODS]] = list(METHODS)  # type: ignore[valid-type]
    seeds: Annotated[Int, Field(gt=0)] = 10
    budget: Annotated[Int, Field(gt=0)] = 100_000
    mc_episodes: Annotated[Int, Field(gt=0)] = 20_000
    fixed_eta: FixedEta = FixedEta()
    tune: TuneOptions = TuneOptions()

    def gains(self, method: str) -> Multiplier:
        """The gains section of an online ``method`` (``dual:``, ``pid:``, ...)."""
        return getattr(self, method)

    @model_validator(mode="after")
    def _check(self) -> _SuiteBase:
        names = [w.name for w in self.worlds]
        if len(set(names)) != len(names):
            raise ValueError("worlds: names must be distinct")
        if self.budget < len(self.fixed_eta.etas) or self.budget < self.tune.trials:
            raise ValueError("budget: must give every eta / trial at least one episode")
        return self


# The suite file; see ``experiments/benchmark-grids.yaml``. A gains section per online method.
Suite = create_model(
    "Suite",
    __base__=_SuiteBase,
    __doc__="The suite file; see ``experiments/benchmark-grids.yaml``.",
    __module__=__name__,
    **{name: (Multiplier, Multiplier()) for name in ONLINE},
)


def load_suite(path: Path) -> Suite:
    return load_model(path, Suite, "suite")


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


def _replica(exp: Experiment, seed: int, episodes: int | None = None) -> Experiment:
    """Seed ``seed`` as an independent replica: its own master seed, one run."""
    update = {"seeds": 1, "seed": int(seed)}
    if episodes is not None:
        update["episodes"] = int(episodes)
        update["log_every"] = min(exp.train.log_every, int(episodes))
    return exp.model_copy(update={"train": exp.train.model_copy(update=update)})


def _judge(world: World, policy: np.ndarray, seed: int, episodes: int, mixture: bool = False) -> dict:
    """The values of one policy (mixture: of the uniform mixture of the K given) by the world's
    judge (``World.judge``: exact and uncapped on grids, Monte Carlo elsewhere, from seed
    ``seed``'s judging streams, which no method draws from: not its training, selection or
    certificate rollouts)."""
    policy = policy if mixture else policy[None]
    streams = rngmod.stream_states(seed, np.arange(len(policy)), rngmod.PHASE_JUDGE)
    v = world.judge(policy, streams, episodes, mixture=mixture)
    return {k: float(a[0]) for k, a in v.items()}


def _outcome(judged: dict, **kwargs) -> Outcome:
    return Outcome(
        judged["travel_return"], judged["p_fail"], p_fail_low=judged["p_fail_low"],
        p_fail_high=judged["p_fail_high"], **kwargs,
    )  # fmt: skip


@dataclass
class FixedEtaRuns:
    """One seed's policies on the eta grid with their MC estimates (shared by the Deltas)."""

    etas: np.ndarray
    policies: np.ndarray  # (K, S)
    p_fail_mc: np.ndarray  # (K,)
    travel_mc: np.ndarray  # (K,)
    env_steps: int
    seconds: float


def fixed_eta_runs(world: World, suite: Suite, seed: int) -> FixedEtaRuns:
    """Seed ``seed``'s replica (``_replica``) trained on the eta grid in ``world``."""
    t0 = time.perf_counter()
    etas = np.asarray(suite.fixed_eta.etas, dtype=float)
    per_eta = suite.budget // len(etas)
    e = _replica(world.exp, seed, per_eta)
    trained = train(world, Runs(etas, np.arange(e.train.seeds)), train=e.train)
    streams = trained.runs.streams(e.train.seed, rngmod.PHASE_MC)
    mc = world.mc(trained.policy, streams, suite.mc_episodes)
    table = mc_table(mc)
    steps = trained.env_steps + int(mc.steps.sum())
    return FixedEtaRuns(
        etas, trained.policy, table["p_fail_mc"], table["travel_return_mc"], steps, time.perf_counter() - t0
    )


def fixed_eta(world: World, runs: FixedEtaRuns, delta: float, suite: Suite, seed: int) -> Outcome:
    ok = np.flatnonzero(runs.p_fail_mc <= delta)
    k = int(ok[np.argmax(runs.travel_mc[ok])]) if ok.size else int(np.argmin(runs.p_fail_mc))
    judged = _judge(world, runs.policies[k], seed, suite.mc_episodes)
    note = "" if ok.size else "no eta met Delta by MC: the safest kept"
    per_eta = suite.budget // len(runs.etas)
    return _outcome(
        judged, train_episodes=per_eta * len(runs.etas), env_steps=runs.env_steps, seconds=runs.seconds,
        eta=float(runs.etas[k]), note=note,
    )  # fmt: skip


def tuned(world: World, suite: Suite, delta: float, seed: int, mixture: bool) -> Outcome:
    """tune-eta (``mixture``: with --mixture) on seed ``seed``'s replica of ``world``'s experiment;
    the returned policy judged by ``world``."""
    exp = world.exp
    t0 = time.perf_counter()
    opts = suite.tune
    per_trial = suite.budget // opts.trials
    e = _replica(exp, seed, per_trial)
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

    def judged(c) -> dict:
        return _judge(world, res.trials[c.trial].trained.policy[c.row], seed, suite.mc_episodes)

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


def online(world: World, suite: Suite, deltas: list[float], method: str) -> dict:
    """Every (Delta, seed) of one world with an online multiplier, in one parallel kernel call.

    Returns (delta, seed) -> (last-iterate Outcome, snapshot-mixture Outcome).
    """
    t0 = time.perf_counter()
    exp = world.exp
    spec = MultiplierSpec.from_config(suite.gains(method), method, exp.risk.timeout == "fail")
    tr = exp.train
    log_every = min(tr.log_every, spec.update_every)
    if spec.update_every % log_every:
        log_every = spec.update_every
    settings = TrainSpec.from_config(tr)._replace(log_every=log_every)
    values = schedule_values(tr.schedule, suite.budget)
    keys = [(d, s) for d in deltas for s in range(suite.seeds)]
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
        eta = float(trained_at[r])
        note = f"mixture of the last {res.snapshots.shape[1]} greedy policies"
        out[(d, s)] = (_outcome(last, eta=eta, **common), _outcome(mix, eta=eta, note=note, **common))
    return out


# --------------------------------------------------------------------------------------------


@dataclass
class BenchmarkResult:
    frame: pd.DataFrame  # benchmark.csv
    table: pd.DataFrame  # the aggregated rows of benchmark.md
    infeasible: list[tuple[str, float, float]] = field(default_factory=list)  # world, delta, min P_fail


def _warm_up(world: World, suite: Suite) -> None:
    """One episode of the learner, of Monte Carlo and of the online learner, so that the first
    method timed does not pay for loading (or compiling) the kernels."""
    e = _replica(world.exp, 0, 1)
    trained = train(world, Runs(np.array([0.0]), np.arange(e.train.seeds)), train=e.train)
    world.mc(trained.policy, trained.runs.streams(0, rngmod.PHASE_MC), 1)
    load_online(world,
        np.array([0.5]), RewardSpec.from_config(e.rewards), TrainSpec.from_config(e.train),
        schedule_values(e.train.schedule, 1), rngmod.stream_states(0, np.array([0]), rngmod.PHASE_TRAIN),
        MultiplierSpec.from_config(suite.gains(DEFAULT_MULTIPLIER), DEFAULT_MULTIPLIER, True),
    )  # fmt: skip


def run_suite(suite: Suite, suite_path: Path, progress: Progress = quiet) -> BenchmarkResult:
    rows, infeasible = [], []
    for w in suite.worlds:
        path = (Path(suite_path).parent / w.experiment).resolve()
        try:
            exp = load_experiment(path, w.set)
        except ConfigError as e:
            raise ConfigError(f"{suite_path}: worlds.{w.name}: {e}") from None
        if exp.constraint is not None:  # the methods set eta themselves
            exp = exp.model_copy(update={"constraint": None})
        world = world_of(exp)
        optimum = world.constrained_reference(list(w.deltas), suite.tune.eta_max, progress)
        for d, sol in optimum.items():
            if not sol.feasible:
                infeasible.append((w.name, d, sol.min_p_fail))
                progress(
                    f"benchmark: {w.name}: Delta {d:g} is infeasible (smallest P_fail {sol.min_p_fail:.4f})"
                )
        _warm_up(world, suite)  # load the kernels from the JIT cache before any method is timed
        fixed = {}
        if FIXED_ETA in suite.methods:
            progress(f"benchmark: {w.name}: fixed-eta grid, {suite.seeds} seeds")
            fixed = {s: fixed_eta_runs(world, suite, s) for s in range(suite.seeds)}
        learned = {}
        for method in ONLINE:
            if method in suite.methods:
                progress(
                    f"benchmark: {w.name}: {method} multiplier, {len(w.deltas)} Deltas x {suite.seeds} seeds"
                )
                learned[method] = online(world, suite, list(w.deltas), method)
        for d in w.deltas:
            sol = optimum[d]
            j_star = sol.travel_return
            for method in suite.methods:
                progress(f"benchmark: {w.name}: Delta {d:g}: {method}, {suite.seeds} seeds")
                for s in range(suite.seeds):
                    if method == FIXED_ETA:
                        results = [(method, fixed_eta(world, fixed[s], d, suite, s))]
                    elif method in ONLINE:
                        results = list(zip(ONLINE[method], learned[method][(d, s)], strict=True))
                    else:
                        results = [(method, tuned(world, suite, d, s, mixture=method == TUNE_ETA_MIXTURE))]
                    for name, out in results:
                        rows.append(
                            {
                                "world": w.name,
                                "delta": d,
                                "method": name,
                                "seed": s,
                                "reference": world.reference_kind.label,
                                "j_star": j_star,
                                "eta_star": sol.eta,
                                "travel_return": out.travel_return,
                                "p_fail": out.p_fail,
                                "p_fail_low": out.p_fail_low,
                                "p_fail_high": out.p_fail_high,
                                "regret": j_star - out.travel_return,
                                "violation": max(0.0, out.p_fail - d),
                                "feasible": bool(out.p_fail <= d + 1e-9),
                                "eta": out.eta,
                                "train_episodes": out.train_episodes,
                                "env_steps": out.env_steps,
                                "wall_seconds": round(out.seconds, 4),
                                "note": out.note,
                            }
                        )
    frame = pd.DataFrame(rows)
    return BenchmarkResult(frame, aggregate(frame), infeasible)


def aggregate(frame: pd.DataFrame) -> pd.DataFrame:
    """Per (world, Delta, method): median and IQR of regret and violation over seeds, the fraction
    of seeds feasible, with 95% percentile-bootstrap intervals over seeds (seed 0, 2000 draws)."""
    out = []
    for (world, delta, method), g in frame.groupby(["world", "delta", "method"], sort=False):
        reg, vio, feas = g["regret"].to_numpy(), g["violation"].to_numpy(), g["feasible"].to_numpy(float)
        row: dict[str, Any] = {"world": world, "delta": delta, "method": method, "seeds": len(g)}
        for name, x in (("regret", reg), ("violation", vio)):
            finite = x[np.isfinite(x)]
            row[f"{name}_median"] = float(np.median(finite)) if finite.size else math.nan
            row[f"{name}_iqr"] = (
                float(np.subtract(*np.percentile(finite, [75, 25]))) if finite.size else math.nan
            )
            row[f"{name}_median_low"], row[f"{name}_median_high"] = bootstrap_interval(x)
        row["feasible_frac"] = float(feas.mean())
        row["feasible_low"], row["feasible_high"] = bootstrap_interval(feas, np.mean)
        row["train_episodes_median"] = float(g["train_episodes"].median())
        row["env_steps_median"] = float(g["env_steps"].median())
        row["wall_seconds_median"] = float(g["wall_seconds"].median())
        out.append(row)
    return pd.DataFrame(out)


def _fmt(x: float, digits: int = 3) -> str:
    return "--" if not np.isfinite(x) else f"{x:.{digits}f}"


def markdown(suite: Suite, res: BenchmarkResult) -> str:
    dp = "reference" in res.frame and (res.frame["reference"] != ReferenceKind.EXACT.label).any()
    judged = (
        "Every policy is judged exactly (uncapped). Regret = J*(Delta) - J(pi) (the LP optimum over "
        "randomised policies, as `riskrl solve --delta`)"
        if not dp
        else "Grid policies are judged exactly (uncapped), continuous ones by Monte Carlo in the true "
        f"dynamics ({suite.mc_episodes:,} rollouts, capped at risk.max_steps; feasible on the point "
        "estimate). Regret = J*(Delta) - J(pi), J* the LP optimum over randomised policies on grids, "
        "the best mixture of the DP reference's policies (DP-model values, an approximation: a "
        "negative regret is a policy beating it) in continuous worlds"
    )
    lines = [
        f"# {suite.name}: Delta-targeting methods against the {'reference' if dp else 'exact'} optimum",
        "",
        f"{suite.seeds} independent seeds per method, a training budget of {suite.budget:,} episodes per "
        f"method and seed, {suite.mc_episodes:,} Monte Carlo rollouts for selection. {judged}; "
        "violation = max(0, P_fail - Delta). Median [95% bootstrap interval "
        "over seeds] (IQR); feasible: fraction of seeds with P_fail <= Delta.",
        "",
        "| world | Delta | J* | method | regret median [95%] (IQR) | violation median [95%] | feasible "
        "[95%] | train episodes | env steps | seconds |",
        "|---|---:|---:|---|---|---|---|---:|---:|---:|",
    ]
    js = res.frame.groupby(["world", "delta"])["j_star"].first()
    for _, r in res.table.iterrows():
        lines.append(
            f"| {r.world} | {r.delta:g} | {_fmt(js[(r.world, r.delta)])} | {r.method} | "
            f"{_fmt(r.regret_median)} [{_fmt(r.regret_median_low)}, {_fmt(r.regret_median_high)}] "
            f"({_fmt(r.regret_iqr)}) | {_fmt(r.violation_median)} [{_fmt(r.violation_median_low)}, "
            f"{_fmt(r.violation_median_high)}] | {r.feasible_frac:.1f} [{_fmt(r.feasible_low, 1)}, "
            f"{_fmt(r.feasible_high, 1)}] | {r.train_episodes_median:,.0f} | {r.env_steps_median:,.0f} | "
            f"{r.wall_seconds_median:.2f} |"
        )
    if res.infeasible:
        lines += ["", "Infeasible (no policy meets Delta, so no J* and no feasible seed):"]
        lines += [f"- {w}: Delta {d:g} (smallest P_fail {p:.4f})" for w, d, p in res.infeasible]
    return "\n".join(lines) + "\n"


def benchmark(
    suite_path: Path, out: Path | None = None, force: bool = False, progress: Progress = quiet
) -> tuple[Path, BenchmarkResult]:
    """Run the suite, write benchmark.csv, benchmark.md and the figures; returns the directory."""
    suite = load_suite(suite_path)
    out = Path(out or default_out(suite.name))
    t0 = time.perf_counter()
    with io.staged_dir(out, force) as tmp:
        res = run_suite(suite, Path(suite_path), progress)
        res.frame.to_csv(tmp / BENCHMARK_CSV, index=False)
        (tmp / BENCHMARK_MD).write_text(markdown(suite, res))
        (tmp / "suite.yaml").write_text(Path(suite_path).read_text())
        write_benchmark_figures(res.frame, tmp)
    progress(f"benchmark: {len(res.frame)} rows in {time.perf_counter() - t0:.1f} s")
    progress(f"wrote {out}")
    return out, res


__all__ = ["BENCHMARK_CSV", "BENCHMARK_MD", "METHODS", "Suite", "aggregate", "benchmark", "run_suite"]
