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
not, the training episodes and env steps it used and its training-time safety
(``train_failures``, ``train_fail_frac``: failed training episodes from the training logs;
``cum_violation``: the online methods' sum over updates of max(0, cost - Delta);
``pipelines.benchmark_methods``; the columns: ``benchmark_header.COLUMNS``); its wall time is in
benchmark_timings.csv (not reproducible, so not in benchmark.csv). With an ``anytime:`` section,
every method is also judged at log-spaced budget checkpoints (``pipelines.benchmark_anytime``:
anytime.csv, the anytime figures, and the ``regret_auc`` / ``violation_auc`` columns); without it
nothing of that is written.

A benchmark file may name a suite directory (``suite:``, built by ``riskrl suite build``) instead
of listing worlds: its worlds, Deltas and stored optima are used (``plan``: the suite's version
is re-derived from its files first; a changed suite is refused). The work is done in cells
(``run_cell``: a world and master seeds, every checkpoint): in process one per world with all
its seeds, on the sweep engine one per (world, seed) (``benchmark_cells``), with the same
benchmark.csv and anytime.csv.

The methods (``fixed-eta``, ``tune-eta``, ``tune-eta-mixture``, and ``dual`` / ``pid`` with
their ``-mix`` rows) are the registry ``pipelines.benchmark_methods.METHODS``: a suite's
``methods`` and settings sections are built from it. ``seed`` in ``benchmark.csv`` is a master
seed (each seed an independent replica with ``train.seed = seed``), not a seed index.

An infeasible Delta (below the world's smallest P_fail) is reported as such per world (J*
blank, every policy infeasible), not a crash.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, NamedTuple

import numpy as np
import pandas as pd
import yaml
from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

from riskrl import io
from riskrl.algorithms.common import RewardSpec, TrainSpec
from riskrl.algorithms.multipliers import MultiplierSpec
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng as rngmod
from riskrl.base.config import ConfigError, Experiment, Int, load_experiment, load_model
from riskrl.base.errors import BadInput
from riskrl.base.files import (
    ANYTIME_CSV,
    BENCHMARK_CSV,
    BENCHMARK_JSON,
    BENCHMARK_MD,
    BENCHMARK_TIMINGS_CSV,
    SUITE_JSON,
    SUITE_YAML,
)
from riskrl.base.multiplier_methods import DEFAULT as DEFAULT_MULTIPLIER
from riskrl.base.stats import bootstrap_interval
from riskrl.pipelines import suite as suite_pipeline
from riskrl.pipelines.benchmark_anytime import Anytime, anytime_rows, areas, checkpoints
from riskrl.pipelines.benchmark_anytime import check as anytime_check
from riskrl.pipelines.benchmark_external import External, method_rows, suite_methods
from riskrl.pipelines.benchmark_header import results_header
from riskrl.pipelines.benchmark_methods import (
    METHODS,
    NAMES,
    BenchmarkMethod,
    Outcome,
    Probability,
    replica,
    sections,
)
from riskrl.pipelines.common import Progress, default_out, quiet
from riskrl.report.benchmark_plots import write_anytime_figures, write_benchmark_figures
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
    worlds: list[SuiteWorld] = []
    suite: str | None = None  # a suite directory (``riskrl suite build``) instead of ``worlds``
    methods: list[Literal[NAMES]] = list(NAMES)  # type: ignore[valid-type]
    external: External = []  # methods given as entry points (pipelines.benchmark_external)
    seeds: Annotated[Int, Field(gt=0)] = 10  # independent replicas: master seeds 0 .. seeds - 1
    budget: Annotated[Int, Field(gt=0)] = 100_000
    mc_episodes: Annotated[Int, Field(gt=0)] = 20_000
    anytime: Anytime | None = None  # anytime curves (``pipelines.benchmark_anytime``); off without it

    @model_validator(mode="after")
    def _check(self) -> _SuiteBase:
        if (self.suite is None) == (not self.worlds):
            raise ValueError("worlds: list the worlds, or give suite: a suite directory (not both)")
        names = [w.name for w in self.worlds]
        if len(set(names)) != len(names):
            raise ValueError("worlds: names must be distinct")
        if any(self.budget < m.min_budget(m.settings_of(self)) for m in METHODS.values() if m.section):
            raise ValueError("budget: must give every eta / trial at least one episode")
        if self.anytime is not None:
            need = max((m.min_budget(m.settings_of(self)) for m in METHODS.values() if m.section), default=1)
            anytime_check(self.budget, self.anytime, need)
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
    """The benchmark file at ``path``; a suite directory (``riskrl benchmark SUITE_DIR``) is the
    benchmark of that suite with every default (methods, seeds, budget)."""
    path = Path(path)
    if path.is_dir():
        header, _ = suite_pipeline.read_header(path)
        return Suite.model_validate({"name": str(header.get("suite", path.name)), "suite": "."})
    return load_model(path, Suite, "suite")


def suite_text(suite: Suite, path: Path) -> str:
    """What suite.yaml records: the benchmark file as written, or a suite directory's defaults."""
    path = Path(path)
    if path.is_dir():
        return yaml.safe_dump(suite.model_dump(mode="json", exclude_defaults=True), sort_keys=False)
    return path.read_text()


class StoredOptimum(NamedTuple):
    """A suite's optimum of one (world, Delta) from its optima.csv (as a world's reference)."""

    travel_return: float
    eta: float
    feasible: bool
    min_p_fail: float  # the suite's p_fail_low: the P_fail of the optimum at eta_max


@dataclass(frozen=True)
class Plan:
    """The worlds a benchmark runs, and, reading a suite directory, its stored optima and its
    name and version."""

    worlds: list[SuiteWorld]
    optima: dict[str, dict[float, StoredOptimum]] | None = None
    suite: dict[str, str] | None = None  # name, version, path


def plan(suite: Suite, suite_path: Path) -> Plan:
    """The worlds of ``suite`` (its file at ``suite_path``). A suite directory's version is
    re-derived from its files first (as ``riskrl suite check`` does, without re-solving): a
    changed suite is refused in one line naming its suite.json."""
    if suite.suite is None:
        return Plan(list(suite.worlds))
    base = Path(suite_path) if Path(suite_path).is_dir() else Path(suite_path).parent
    where = (base / suite.suite).resolve()
    header, stored = suite_pipeline.read_header(where)
    problems = suite_pipeline.file_problems(where, header)
    if problems:
        raise BadInput(
            f"{where / SUITE_JSON}: the suite changed since it was built ({'; '.join(problems)}); "
            "rebuild it (riskrl suite build) or restore its files"
        )
    worlds, optima = [], {}
    for name in header["worlds"]:
        rows = stored[stored["world"] == name]
        deltas = [float(d) for d in rows["delta"]]
        worlds.append(
            SuiteWorld(
                name=name, experiment=str(suite_pipeline.world_path(where, header, name)), deltas=deltas
            )
        )
        optima[name] = {
            float(r.delta): StoredOptimum(
                float(r.j_star), float(r.eta_star), bool(r.feasible), float(r.p_fail_low)
            )
            for r in rows.itertuples()
        }
    info = {
        "name": str(header.get("suite", where.name)),
        "version": str(header["version"]),
        "path": str(where),
    }
    return Plan(worlds, optima, info)


# --------------------------------------------------------------------------------------------


@dataclass
class BenchmarkResult:
    frame: pd.DataFrame  # benchmark.csv
    table: pd.DataFrame  # the aggregated rows of benchmark.md
    infeasible: list[tuple[str, float, float]] = field(default_factory=list)  # world, delta, min P_fail
    timings: pd.DataFrame | None = None  # benchmark_timings.csv
    plan: Plan | None = None
    anytime: pd.DataFrame | None = None  # anytime.csv (a suite with ``anytime:``)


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


def world_experiment(suite_path: Path, w: SuiteWorld) -> Experiment:
    """World ``w``'s experiment (ConfigError naming the benchmark file and the world), its
    constraint section dropped: the methods set eta themselves."""
    path = (Path(suite_path).parent / w.experiment).resolve()
    try:
        exp = load_experiment(path, w.set)
    except ConfigError as e:
        raise ConfigError(f"{suite_path}: worlds.{w.name}: {e}") from None
    if exp.constraint is not None:
        exp = exp.model_copy(update={"constraint": None})
    return exp


def load_world(suite_path: Path, w: SuiteWorld) -> World:
    """World ``w`` of the benchmark file at ``suite_path`` (``world_experiment``)."""
    return world_of(world_experiment(suite_path, w))


# A cell's results: (delta, method, row name, master seed, budget) -> Outcome; the budget is the
# suite's own (benchmark.csv) or an anytime checkpoint's (anytime.csv).
CellOutcomes = dict[tuple[float, str, str, int, int], Outcome]


def run_cell(
    world: World,
    suite: Suite,
    w: SuiteWorld,
    seeds: list[int],
    progress: Progress = quiet,
    methods: dict[str, BenchmarkMethod] | None = None,
) -> CellOutcomes:
    """Every method and Delta of world ``w`` for the master seeds ``seeds`` (a cell of the
    benchmark: in process all seeds of a world at once, on a cluster one seed per task; a
    seed's outcomes do not depend on the seeds beside it), at the suite's budget and, with an
    ``anytime:`` section, at every other checkpoint (each method re-run at that budget).
    ``methods``: the suite's (``benchmark_external.suite_methods``: its external ones too);
    default the built-ins it lists."""
    if methods is None:
        methods = {name: METHODS[name] for name in suite.methods}
    _warm_up(world, suite)  # load the kernels from the JIT cache before any method is timed
    out = _cell_at(world, suite, w, seeds, progress, methods)
    if suite.anytime is not None:
        budgets = checkpoints(suite.budget, suite.anytime)
        for c, b in enumerate(budgets[:-1]):  # the last is the suite's budget: the run above
            progress(f"benchmark: {w.name}: anytime checkpoint {c + 1}/{len(budgets)}, budget {b:,}")
            out |= _cell_at(world, suite.model_copy(update={"budget": b}), w, seeds, progress, methods)
    return out


def _cell_at(
    world: World, suite: Suite, w: SuiteWorld, seeds: list[int], progress: Progress, methods: dict
) -> CellOutcomes:
    """The cell's outcomes at the budget of ``suite``."""
    prepared = {  # what each method computes once for the cell (its Deltas and seeds)
        name: m.prepare(world, suite, w, seeds, progress)
        for name, m in methods.items()
        if m.prepare is not None
    }
    out: CellOutcomes = {}
    for d in w.deltas:
        for method, m in methods.items():
            progress(f"benchmark: {w.name}: Delta {d:g}: {method}, {len(seeds)} seeds")
            for s in seeds:
                outcomes = m.outcomes(world, prepared.get(method), suite, d, s)
                for name, o in zip(m.rows, outcomes, strict=True):
                    out[(d, method, name, s, suite.budget)] = o
    return out


def benchmark_row(
    world: str, delta: float, method: str, seed: int, reference: str, sol, out: Outcome
) -> dict:
    """One row of benchmark.csv: method row ``method``'s outcome ``out`` for (world, Delta, master
    seed) against the optimum ``sol`` (its travel_return J*, eta); ``reference`` its kind."""
    j_star = sol.travel_return
    return {
        "world": world,
        "delta": delta,
        "method": method,
        "seed": seed,
        "reference": reference,
        "j_star": j_star,
        "eta_star": sol.eta,
        **out.judgement(delta, j_star),  # travel_return .. feasible
        "eta": out.eta,
        "train_episodes": out.train_episodes,
        "env_steps": out.env_steps,
        **out.safety(),  # train_failures, train_fail_frac, cum_violation
        "note": out.note,
    }


def world_rows(
    suite: Suite, w: SuiteWorld, reference: str, optimum: dict, outcomes: CellOutcomes
) -> tuple[list[dict], list[dict]]:
    """benchmark.csv's rows of world ``w`` from its cells' outcomes, in the file's order (Delta,
    method in suite order, its rows, seed), and the same rows' wall times (benchmark_timings.csv:
    a timing is never the same twice, so it is kept out of benchmark.csv)."""
    rows, timings = [], []
    for d in w.deltas:
        for method, names in method_rows(suite).items():
            for s in range(suite.seeds):
                for name in names:
                    out = outcomes[(d, method, name, s, suite.budget)]
                    rows.append(benchmark_row(w.name, d, name, s, reference, optimum[d], out))
                    key = {"world": w.name, "delta": d, "method": name, "seed": s}
                    timings.append({**key, "wall_seconds": round(out.seconds, 4)})
    return rows, timings


class Reference(NamedTuple):
    """A world's reference: its kind's label, Delta -> optimum (travel_return J*, eta,
    feasible, min_p_fail), the infeasible (world, Delta, min P_fail)."""

    label: str
    optimum: dict
    infeasible: list[tuple[str, float, float]]


def world_reference(world: World, suite: Suite, w: SuiteWorld, stored: Plan, progress: Progress) -> Reference:
    """World ``w``'s constrained optimum at each Delta (a suite's stored one: not re-solved)."""
    if stored.optima is not None:
        optimum = stored.optima[w.name]
    else:
        optimum = world.constrained_reference(list(w.deltas), suite.tune.eta_max, progress)
    infeasible = []
    for d, sol in optimum.items():
        if not sol.feasible:
            infeasible.append((w.name, d, sol.min_p_fail))
            progress(f"benchmark: {w.name}: Delta {d:g} is infeasible (smallest P_fail {sol.min_p_fail:.4f})")
    return Reference(world.reference_kind.label, optimum, infeasible)


def run_suite(suite: Suite, suite_path: Path, progress: Progress = quiet) -> BenchmarkResult:
    """Every cell in this process: one cell per world, all its seeds."""
    stored = plan(suite, suite_path)
    methods = suite_methods(suite, suite_path)  # the built-ins it lists, then its external ones
    refs, outcomes = {}, {}
    for w in stored.worlds:
        world = load_world(suite_path, w)
        refs[w.name] = world_reference(world, suite, w, stored, progress)
        outcomes[w.name] = run_cell(world, suite, w, list(range(suite.seeds)), progress, methods)
    return results(suite, stored, refs, outcomes)


def results(
    suite: Suite, stored: Plan, refs: dict[str, Reference], outcomes: dict[str, CellOutcomes]
) -> BenchmarkResult:
    """benchmark.csv and its timings from every world's reference and cell outcomes (in process
    or merged from a cluster's tasks: the same rows in the same order)."""
    rows, timings, infeasible, anytime = [], [], [], []
    for w in stored.worlds:
        ref = refs[w.name]
        infeasible += ref.infeasible
        got, times = world_rows(suite, w, ref.label, ref.optimum, outcomes[w.name])
        rows += got
        timings += times
        if suite.anytime is not None:
            j_star = {d: sol.travel_return for d, sol in ref.optimum.items()}
            anytime += anytime_rows(suite, w, j_star.__getitem__, outcomes[w.name])
    frame, timing, curves = pd.DataFrame(rows), pd.DataFrame(timings), None
    if suite.anytime is not None:
        curves = pd.DataFrame(anytime)
        keys = ["world", "delta", "method", "seed"]
        frame = frame.merge(areas(curves), on=keys, how="left", validate="1:1")
    return BenchmarkResult(frame, aggregate(frame, timing), infeasible, timing, stored, curves)


def aggregate(frame: pd.DataFrame, timings: pd.DataFrame | None = None) -> pd.DataFrame:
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
        for name in ("train_failures", "train_fail_frac", "cum_violation", "regret_auc", "violation_auc"):
            if name in g:  # the AUCs: a suite with ``anytime:``
                x = g[name].to_numpy(float)
                row[f"{name}_median"] = (
                    float(np.median(x[np.isfinite(x)])) if np.isfinite(x).any() else math.nan
                )
        if timings is not None:
            row["wall_seconds_median"] = float(timings.loc[g.index, "wall_seconds"].median())
        out.append(row)
    return pd.DataFrame(out)


def _fmt(x: float, digits: int = 3) -> str:
    return "--" if not np.isfinite(x) else f"{x:.{digits}f}"


def _count(x: float) -> str:
    return "--" if not np.isfinite(x) else f"{x:,.0f}"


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
    auc, auc_h = "", ""
    if "regret_auc_median" in res.table:
        auc = (
            " Regret AUC: the mean regret over log budget at the anytime checkpoints (anytime.csv), "
            "median over seeds."
        )
        auc_h = " regret AUC |"
    lines = [
        f"# {suite.name}: Delta-targeting methods against the {'reference' if dp else 'exact'} optimum",
        "",
        f"{suite.seeds} independent seeds per method, a training budget of {suite.budget:,} episodes per "
        f"method and seed, {suite.mc_episodes:,} Monte Carlo rollouts for selection. {judged}; "
        "violation = max(0, P_fail - Delta). Median [95% bootstrap interval "
        "over seeds] (IQR); feasible: fraction of seeds with P_fail <= Delta. Training-time safety "
        "(medians over seeds): train failures, failed training episodes (their fraction); cum. "
        "violation, the online methods' sum over multiplier updates of max(0, training failure "
        f"fraction - Delta) (-- for the others).{auc}"
        + (
            f" Suite {res.plan.suite['name']} version {res.plan.suite['version']}: J* are its stored optima."
            if res.plan is not None and res.plan.suite is not None
            else ""
        ),
        "",
        "| world | Delta | J* | method | regret median [95%] (IQR) | violation median [95%] | feasible "
        f"[95%] | train episodes | env steps | train failures (frac) | cum. violation |{auc_h} seconds |",
        "|---|---:|---:|---|---|---|---|---:|---:|---:|---:|" + "---:|" * bool(auc) + "---:|",
    ]
    js = res.frame.groupby(["world", "delta"])["j_star"].first()
    for _, r in res.table.iterrows():
        lines.append(
            f"| {r.world} | {r.delta:g} | {_fmt(js[(r.world, r.delta)])} | {r.method} | "
            f"{_fmt(r.regret_median)} [{_fmt(r.regret_median_low)}, {_fmt(r.regret_median_high)}] "
            f"({_fmt(r.regret_iqr)}) | {_fmt(r.violation_median)} [{_fmt(r.violation_median_low)}, "
            f"{_fmt(r.violation_median_high)}] | {r.feasible_frac:.1f} [{_fmt(r.feasible_low, 1)}, "
            f"{_fmt(r.feasible_high, 1)}] | {r.train_episodes_median:,.0f} | {r.env_steps_median:,.0f} | "
            f"{_count(r.train_failures_median)} ({_fmt(r.train_fail_frac_median)}) | "
            f"{_fmt(r.cum_violation_median)} |{f' {_fmt(r.regret_auc_median)} |' if auc else ''} "
            f"{r.wall_seconds_median:.2f} |"
        )
    if res.infeasible:
        lines += ["", "Infeasible (no policy meets Delta, so no J* and no feasible seed):"]
        lines += [f"- {w}: Delta {d:g} (smallest P_fail {p:.4f})" for w, d, p in res.infeasible]
    return "\n".join(lines) + "\n"


def write_outputs(tmp: Path, suite: Suite, suite_path: Path, res: BenchmarkResult, engine: str) -> list[str]:
    """benchmark.csv, benchmark_timings.csv, benchmark.json, benchmark.md, suite.yaml and the
    figures into ``tmp`` (a staging directory); returns the names written."""
    res.frame.to_csv(tmp / BENCHMARK_CSV, index=False)
    res.timings.to_csv(tmp / BENCHMARK_TIMINGS_CSV, index=False)
    header = results_header(suite.model_dump(mode="json"), Path(suite_path), res.plan.suite, engine)
    (tmp / BENCHMARK_JSON).write_text(json.dumps(header, indent=2) + "\n")
    (tmp / BENCHMARK_MD).write_text(markdown(suite, res))
    (tmp / SUITE_YAML).write_text(suite_text(suite, Path(suite_path)))
    write_benchmark_figures(res.frame, tmp)
    if res.anytime is not None:
        res.anytime.to_csv(tmp / ANYTIME_CSV, index=False)
        write_anytime_figures(res.anytime, tmp)
    return sorted(p.name for p in tmp.iterdir() if p.is_file() and not p.name.startswith("."))


def benchmark(
    suite_path: Path, out: Path | None = None, force: bool = False, progress: Progress = quiet
) -> tuple[Path, BenchmarkResult]:
    """Run the suite in this process; write benchmark.csv, its timings and header, benchmark.md
    and the figures; returns the directory. (On a cluster: ``benchmark_cells.benchmark_tasks``.)"""
    suite = load_suite(suite_path)
    out = Path(out or default_out(suite.name))
    t0 = time.perf_counter()
    with io.staged_dir(out, force) as tmp:
        res = run_suite(suite, Path(suite_path), progress)
        write_outputs(tmp, suite, Path(suite_path), res, "in-process")
    progress(f"benchmark: {len(res.frame)} rows in {time.perf_counter() - t0:.1f} s")
    progress(f"wrote {out}")
    return out, res


__all__ = ["BENCHMARK_CSV", "BENCHMARK_MD", "METHODS", "Suite", "aggregate", "benchmark", "run_suite"]
