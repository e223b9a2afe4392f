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

The methods (``fixed-eta``, ``tune-eta``, ``tune-eta-mixture``, and ``dual`` / ``pid`` with
their ``-mix`` rows) are the registry ``pipelines.benchmark_methods.METHODS``: a suite's
``methods`` and settings sections are built from it. ``seed`` in ``benchmark.csv`` is a master
seed (each seed an independent replica with ``train.seed = seed``), not a seed index.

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
from riskrl.algorithms.multipliers import MultiplierSpec
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng as rngmod
from riskrl.base.config import ConfigError, Int, load_experiment, load_model
from riskrl.base.files import BENCHMARK_CSV, BENCHMARK_MD, SUITE_YAML
from riskrl.base.multiplier_methods import DEFAULT as DEFAULT_MULTIPLIER
from riskrl.base.stats import bootstrap_interval
from riskrl.pipelines.benchmark_external import External, suite_methods
from riskrl.pipelines.benchmark_methods import METHODS, NAMES, Probability, replica, sections
from riskrl.pipelines.common import Progress, default_out, quiet
from riskrl.report.benchmark_plots import write_benchmark_figures
from riskrl.worlds import ReferenceKind, Runs, World, world_of
from riskrl.worlds.training import load_online, train


class SuiteWorld(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")]
    experiment: str
    deltas: list[Probability]
    set: list[str] = []


class _SuiteBase(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")]
    worlds: Annotated[list[SuiteWorld], Field(min_length=1)]
    methods: list[Literal[NAMES]] = list(NAMES)  # type: ignore[valid-type]
    external: External = []  # methods given as entry points (pipelines.benchmark_external)
    seeds: Annotated[Int, Field(gt=0)] = 10  # independent replicas: master seeds 0 .. seeds - 1
    budget: Annotated[Int, Field(gt=0)] = 100_000
    mc_episodes: Annotated[Int, Field(gt=0)] = 20_000

    @model_validator(mode="after")
    def _check(self) -> _SuiteBase:
        names = [w.name for w in self.worlds]
        if len(set(names)) != len(names):
            raise ValueError("worlds: names must be distinct")
        if any(self.budget < m.min_budget(m.settings_of(self)) for m in METHODS.values() if m.section):
            raise ValueError("budget: must give every eta / trial at least one episode")
        return self


# The suite file; see ``experiments/benchmark-grids.yaml``. The settings section of every
# method of the registry (``fixed_eta:``, ``tune:``, a gains section per online multiplier).
Suite = create_model(
    "Suite",
    __base__=_SuiteBase,
    __doc__="The suite file; see ``experiments/benchmark-grids.yaml``.",
    __module__=__name__,
    **{name: (model, model()) for name, model in sections().items()},
)


def load_suite(path: Path) -> Suite:
    return load_model(path, Suite, "suite")


# --------------------------------------------------------------------------------------------


@dataclass
class BenchmarkResult:
    frame: pd.DataFrame  # benchmark.csv
    table: pd.DataFrame  # the aggregated rows of benchmark.md
    infeasible: list[tuple[str, float, float]] = field(default_factory=list)  # world, delta, min P_fail


def _warm_up(world: World, suite: Suite) -> None:
    """One episode of the learner, of Monte Carlo and of the online learner, so that the first
    method timed does not pay for loading (or compiling) the kernels."""
    e = replica(world.exp, 0, 1)
    trained = train(world, Runs(np.array([0.0]), np.arange(e.train.seeds)), train=e.train)
    world.mc(trained.policy, trained.runs.streams(0, rngmod.PHASE_MC), 1)
    load_online(world,
        np.array([0.5]), RewardSpec.from_config(e.rewards), TrainSpec.from_config(e.train),
        schedule_values(e.train.schedule, 1), rngmod.stream_states(0, np.array([0]), rngmod.PHASE_TRAIN),
        MultiplierSpec.from_config(METHODS[DEFAULT_MULTIPLIER].settings_of(suite), DEFAULT_MULTIPLIER, True),
    )  # fmt: skip


def run_suite(suite: Suite, suite_path: Path, progress: Progress = quiet) -> BenchmarkResult:
    rows, infeasible = [], []
    methods = suite_methods(suite, suite_path)  # the built-ins it lists, then its external ones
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
        prepared = {  # what each method computes once for the world (its Deltas and seeds)
            name: m.prepare(world, suite, w, progress) for name, m in methods.items() if m.prepare is not None
        }
        for d in w.deltas:
            sol = optimum[d]
            j_star = sol.travel_return
            for method, m in methods.items():
                progress(f"benchmark: {w.name}: Delta {d:g}: {method}, {suite.seeds} seeds")
                for s in range(suite.seeds):
                    outcomes = m.outcomes(world, prepared.get(method), suite, d, s)
                    for name, out in zip(m.rows, outcomes, strict=True):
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
        (tmp / SUITE_YAML).write_text(Path(suite_path).read_text())
        write_benchmark_figures(res.frame, tmp)
    progress(f"benchmark: {len(res.frame)} rows in {time.perf_counter() - t0:.1f} s")
    progress(f"wrote {out}")
    return out, res


__all__ = ["BENCHMARK_CSV", "BENCHMARK_MD", "METHODS", "Suite", "aggregate", "benchmark", "run_suite"]
