"""Orchestration: config -> kernels -> results (arrays). No file I/O here.

Runs are the (eta, seed) pairs of an experiment, flattened eta-major: run ``r = e * N + i`` is
eta ``etas[e]`` and seed index ``seeds[i]``. Seed index ``i`` uses the random streams of
``riskrl.base.rng`` for that index whatever else runs beside it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from riskrl.algorithms.common import OUTCOMES, EpisodeLog
from riskrl.algorithms.features import FeatureSpec, build_features
from riskrl.algorithms.mc import MCCounts, mc_continuous, mc_grid
from riskrl.algorithms.q_learning import greedy_policy, q_learning
from riskrl.algorithms.sarsa import sarsa, start_actions
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_continuous, td_grid
from riskrl.base import rng as rngmod
from riskrl.base.config import Experiment, Features
from riskrl.base.stats import wilson_interval
from riskrl.envs.continuous import ContinuousModel, build_continuous
from riskrl.envs.grid import GridModel, GridShape, build_grid
from riskrl.exact.grid import evaluate_policy, evaluate_policy_horizon

Progress = Callable[[str], None]

METHODS = ("td", "mc", "exact")


def _quiet(_: str) -> None:
    pass


@dataclass
class Runs:
    """Which (eta, seed) pairs an array's first axis holds."""

    etas: np.ndarray  # (E,)
    seeds: np.ndarray  # (N,) seed indices

    @property
    def n(self) -> int:
        return len(self.etas) * len(self.seeds)

    @property
    def eta(self) -> np.ndarray:
        """(R,) eta of each run."""
        return np.repeat(self.etas, len(self.seeds))

    @property
    def seed(self) -> np.ndarray:
        """(R,) seed index of each run."""
        return np.tile(self.seeds, len(self.etas))

    def streams(self, master: int, phase: int) -> np.ndarray:
        """(R, 4) SFC64 states: run r gets seed[r]'s stream of ``phase`` (shared across etas)."""
        per_seed = rngmod.stream_states(master, self.seeds, phase)
        return np.tile(per_seed, (len(self.etas), 1))


@dataclass
class TrainResult:
    runs: Runs
    params: np.ndarray  # (R, S, A) Q tables (grid) or (R, A, F) weights (continuous)
    policy: np.ndarray | None  # (R, S) greedy actions (grid); None for continuous
    start_action: np.ndarray  # (R,)
    log: EpisodeLog
    diverged: np.ndarray  # (R,) bool
    env_steps: int
    kernel_seconds: float


@dataclass
class RiskResult:
    runs: Runs
    start_action: np.ndarray  # (R,)
    td_trace: np.ndarray | None = None  # (R, L) V(I) after each block
    p_fail_td: np.ndarray | None = None  # (R,)
    mc: MCCounts | None = None
    exact: dict[str, np.ndarray] | None = None  # name -> (R,)
    env_steps: int = 0
    kernel_seconds: float = 0.0
    methods: list[str] = field(default_factory=list)
    diverged: np.ndarray | None = None  # (R,) bool, training diverged (continuous worlds)

    def timed(self, kernel: Callable, *args, **kwargs):
        """Call a kernel wrapper, adding its wall time to ``kernel_seconds``; returns its result."""
        t0 = time.perf_counter()
        out = kernel(*args, **kwargs)
        self.kernel_seconds += time.perf_counter() - t0
        return out

    def mc_table(self, confidence: float = 0.95) -> dict[str, np.ndarray]:
        n = self.mc.episodes
        fail = self.mc.counts[:, 1]
        low, high = wilson_interval(fail, n, confidence)
        mean_travel = self.mc.travel[:, 0] / n
        return {
            "p_fail_mc": fail / n,
            "p_fail_mc_low": low,
            "p_fail_mc_high": high,
            "p_timeout_mc": self.mc.counts[:, 2] / n,
            "mc_episodes": n,
            "travel_return_mc": mean_travel,
            "steps_mc": self.mc.steps / n,
        }


def grid_world(exp: Experiment) -> tuple[GridModel, GridShape]:
    return build_grid(exp.env)


def _runs(exp: Experiment, seeds: np.ndarray | None) -> Runs:
    seeds = np.arange(exp.train.seeds) if seeds is None else np.asarray(seeds)
    return Runs(np.asarray(exp.rewards.eta, dtype=float), seeds)


def _train_inputs(exp: Experiment) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode schedule values (epsilon = alpha) and (lambda, R^G, gamma) for a learner."""
    tr = exp.train
    reward = np.array([exp.rewards.step_cost, exp.rewards.goal_reward, tr.gamma])
    return schedule_values(tr.schedule, tr.episodes), reward


def _say_throughput(progress: Progress, steps: int, seconds: float) -> None:
    progress(f"train: {steps:,} env steps in {seconds:.2f} s ({steps / seconds / 1e6:.1f} M steps/s)")


def _travel_reward(exp: Experiment) -> np.ndarray:
    """(lambda, R^G): what the Monte Carlo kernels need for the travel return."""
    return np.array([exp.rewards.step_cost, exp.rewards.goal_reward])


def train(exp: Experiment, seeds: np.ndarray | None = None, progress: Progress = _quiet) -> TrainResult:
    """Train every (eta, seed) run of the experiment with its learner."""
    if exp.env.type == "continuous":
        return _train_continuous(exp, _runs(exp, seeds), progress)
    runs = _runs(exp, seeds)
    model, _ = grid_world(exp)
    tr = exp.train
    values, reward = _train_inputs(exp)
    progress(f"train: q_learning, {len(runs.etas)} eta x {len(runs.seeds)} seeds x {tr.episodes:,} episodes")
    t0 = time.perf_counter()
    q, log = q_learning(
        model,
        reward,
        runs.eta,
        values,
        values,
        tr.max_steps,
        tr.log_every,
        runs.streams(tr.seed, rngmod.PHASE_TRAIN),
    )
    seconds = time.perf_counter() - t0
    policy = greedy_policy(q)
    steps = int(log.steps.sum())
    _say_throughput(progress, steps, seconds)
    return TrainResult(
        runs, q, policy, policy[:, model.start], log, np.zeros(runs.n, dtype=bool), steps, seconds
    )


def applicable_methods(exp: Experiment) -> tuple[str, ...]:
    return METHODS if exp.env.type == "grid" else ("td", "mc")


def estimate_risk(
    exp: Experiment,
    runs: Runs,
    policy: np.ndarray,
    methods: list[str] | None = None,
    progress: Progress = _quiet,
) -> RiskResult:
    """P_fail of each run's greedy policy by TD(0), Monte Carlo and (grids) exactly.

    policy: (R, S) actions for grids; (R, A, F) weights for continuous worlds.
    """
    if exp.env.type == "continuous":
        return _estimate_risk_continuous(
            exp, runs, policy, methods or list(applicable_methods(exp)), progress
        )
    methods = methods or list(applicable_methods(exp))
    model, _ = grid_world(exp)
    rk = exp.risk
    master = exp.train.seed
    res = RiskResult(runs, policy[:, model.start], methods=methods)
    if "td" in methods and rk.episodes > 0:
        alpha = schedule_values(rk.schedule, rk.episodes)
        progress(f"risk: TD(0), {runs.n} policies x {rk.episodes:,} episodes")
        v, trace, steps = res.timed(
            td_grid,
            model,
            policy,
            alpha,
            rk.max_steps,
            rk.timeout == "fail",
            rk.log_every,
            runs.streams(master, rngmod.PHASE_TD),
        )
        res.env_steps += steps
        res.td_trace, res.p_fail_td = trace, v[:, model.start]
    if "mc" in methods and rk.mc_episodes > 0:
        progress(f"risk: Monte Carlo, {runs.n} policies x {rk.mc_episodes:,} episodes")
        res.mc = res.timed(
            mc_grid,
            model,
            policy,
            _travel_reward(exp),
            rk.mc_episodes,
            rk.max_steps,
            runs.streams(master, rngmod.PHASE_MC),
        )
        res.env_steps += int(res.mc.steps.sum())
    if "exact" in methods:
        res.exact = exact_risk(model, policy, rk.max_steps)
    return res


def exact_risk(
    model: GridModel, policy: np.ndarray, max_steps: int, travel: tuple[float, float] | None = None
) -> dict[str, np.ndarray]:
    """Exact P_fail of each policy from I: within the cap (the MC event), P_timeout, uncapped.

    With ``travel = (lambda, R^G)`` also ``travel_return_exact``, the uncapped travel return from
    I (from the same policy evaluation). Each distinct policy is evaluated once.
    """
    names = ["p_fail_exact", "p_timeout_exact", "p_fail_exact_uncapped"]
    if travel is not None:
        names.append("travel_return_exact")
    out = {k: np.empty(len(policy)) for k in names}
    cache: dict[bytes, tuple[float, ...]] = {}
    for r, pol in enumerate(policy):
        key = pol.tobytes()
        if key not in cache:
            p_fail, _, p_run = evaluate_policy_horizon(model, pol, max_steps)
            ev = evaluate_policy(model, pol)
            values: tuple[float, ...] = (p_fail, p_run, float(ev.p_fail[model.start]))
            if travel is not None:
                values += (float(ev.travel_return(*travel)[model.start]),)
            cache[key] = values
        for name, value in zip(names, cache[key], strict=True):
            out[name][r] = value
    return out


def outcome_fractions(log: EpisodeLog) -> dict[str, np.ndarray]:
    """(R, L) fractions of each outcome per logged block."""
    n = log.counts.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):  # empty blocks after a divergence: NaN
        return {f"{name}_frac": log.counts[:, :, i] / n for i, name in enumerate(OUTCOMES)}


# --------------------------------------------------------------------------------------------
# Continuous world (Section III)


def continuous_world(exp: Experiment) -> tuple[ContinuousModel, FeatureSpec]:
    """Model arrays and feature map of a continuous experiment."""
    return build_continuous(exp.env), build_features(exp.features or Features())


def _describe_runs(runs: Runs, mask: np.ndarray) -> str:
    parts = []
    for eta in runs.etas:
        seeds = runs.seed[mask & (runs.eta == eta)]
        if seeds.size:
            parts.append(f"eta={eta:g} seeds {seeds.tolist()}")
    return "; ".join(parts)


def _train_continuous(exp: Experiment, runs: Runs, progress: Progress) -> TrainResult:
    model, spec = continuous_world(exp)
    tr = exp.train
    values, reward = _train_inputs(exp)
    progress(
        f"train: sarsa ({exp.features.type} features, {spec.n_features} per action), "
        f"{len(runs.etas)} eta x {len(runs.seeds)} seeds x {tr.episodes:,} episodes"
    )
    t0 = time.perf_counter()
    w, log, diverged = sarsa(
        model,
        spec,
        reward,
        runs.eta,
        values,
        values,
        tr.max_steps,
        tr.log_every,
        tr.max_weight,
        runs.streams(tr.seed, rngmod.PHASE_TRAIN),
    )
    seconds = time.perf_counter() - t0
    steps = int(log.steps.sum())
    _say_throughput(progress, steps, seconds)
    if diverged.any():
        progress(
            f"WARNING: {int(diverged.sum())} of {runs.n} runs diverged (a weight non-finite or "
            f"|w| > train.max_weight = {tr.max_weight:g}) and stopped early: "
            f"{_describe_runs(runs, diverged)}; they are flagged diverged in train.csv and "
            "risk_summary.csv"
        )
    return TrainResult(runs, w, None, start_actions(spec, w, model.start), log, diverged, steps, seconds)


def _estimate_risk_continuous(
    exp: Experiment, runs: Runs, weights: np.ndarray, methods: list[str], progress: Progress
) -> RiskResult:
    model, spec = continuous_world(exp)
    rk = exp.risk
    master = exp.train.seed
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (runs.n, 4, spec.n_features):
        raise ValueError(f"weights must be ({runs.n}, 4, {spec.n_features}), got {weights.shape}")
    res = RiskResult(runs, start_actions(spec, weights, model.start), methods=methods)
    if "td" in methods and rk.episodes > 0:
        alpha = schedule_values(rk.schedule, rk.episodes)
        progress(f"risk: semi-gradient TD(0), {runs.n} policies x {rk.episodes:,} episodes")
        v, trace, steps, td_diverged = res.timed(
            td_continuous,
            model,
            spec,
            weights,
            alpha,
            rk.max_steps,
            rk.timeout == "fail",
            rk.log_every,
            runs.streams(master, rngmod.PHASE_TD),
            exp.train.max_weight,
            group=runs.eta,
        )
        res.env_steps += steps
        p_fail = trace[:, -1].copy()
        p_fail[td_diverged] = np.nan
        res.td_trace, res.p_fail_td = trace, p_fail
        if td_diverged.any():
            progress(
                f"WARNING: TD(0) diverged for {int(td_diverged.sum())} of {runs.n} policies "
                f"({_describe_runs(runs, td_diverged)}); their p_fail_td is left blank"
            )
    if "mc" in methods and rk.mc_episodes > 0:
        progress(f"risk: Monte Carlo, {runs.n} policies x {rk.mc_episodes:,} episodes")
        res.mc = res.timed(
            mc_continuous,
            model,
            spec,
            weights,
            _travel_reward(exp),
            rk.mc_episodes,
            rk.max_steps,
            runs.streams(master, rngmod.PHASE_MC),
            group=runs.eta,
        )
        res.env_steps += int(res.mc.steps.sum())
    return res
