"""`tune-eta`, part 1: the eta search (bracket, then bisection) on the search rollouts.

See ``riskrl.pipelines.tune`` for the method. Decisions use only training (stream
``PHASE_TRAIN``) and the search-time rollouts (stream ``PHASE_SEARCH``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_TIMEOUT
from riskrl.algorithms.mc import MCCounts
from riskrl.base import rng as rngmod
from riskrl.base.config import Experiment, Train
from riskrl.base.errors import RiskrlError
from riskrl.base.stats import clopper_pearson_upper
from riskrl.worlds import Runs, TrainResult, World
from riskrl.worlds.base import Progress
from riskrl.worlds.training import train


class TuneError(RiskrlError, ValueError):
    """Bad tuning settings; ``str(err)`` is a one-line message."""


@dataclass(frozen=True)
class TuneSettings:
    """Options of ``riskrl tune-eta``.

    episodes: rollouts per policy in each of the search and validation sets (default
    ``risk.mc_episodes``). budget: total episodes (training + rollouts), None = unlimited.
    """

    delta: float
    confidence: float = 0.95
    eta_max: float = 1000.0
    budget: int | None = None
    mixture: bool = False
    episodes: int | None = None
    eta_first: float = 1.0
    growth: float = 2.0
    rel_tol: float = 0.01
    max_trials: int = 60
    exact: bool = True  # exact (grid) / DP (continuous) reference values, reported only

    def check(self) -> None:
        if not (0.0 < self.delta < 1.0):
            raise TuneError(f"--delta {self.delta:g}: must be a probability strictly between 0 and 1")
        if not (0.0 < self.confidence < 1.0):
            raise TuneError(f"--confidence {self.confidence:g}: must be strictly between 0 and 1")
        if not (math.isfinite(self.eta_max) and self.eta_max > 0):
            raise TuneError(f"--eta-max {self.eta_max:g}: must be a finite number > 0")
        if self.budget is not None and self.budget <= 0:
            raise TuneError(f"--budget {self.budget}: must be a positive number of episodes")
        if self.episodes is not None and self.episodes <= 0:
            raise TuneError(f"rollout episodes {self.episodes}: must be > 0")
        if not (self.eta_first > 0 and self.growth > 1 and 0 < self.rel_tol < 1):
            raise TuneError("eta_first must be > 0, growth > 1 and 0 < rel_tol < 1")


@dataclass
class Usage:
    """Episodes spent so far, against the budget."""

    budget: int | None
    trainings: int = 0
    training_episodes: int = 0
    search_rollouts: int = 0
    validation_rollouts: int = 0

    @property
    def total(self) -> int:
        return self.training_episodes + self.search_rollouts + self.validation_rollouts

    @property
    def rollouts(self) -> int:
        return self.search_rollouts + self.validation_rollouts

    def fits(self, cost: int, reserve: int = 0) -> bool:
        return self.budget is None or self.total + cost + reserve <= self.budget


@dataclass
class Trial:
    """One eta tried: every seed trained and rolled out on the search set.

    upper: (N,) search-set Clopper-Pearson bounds at the per-policy level. exact: grids only,
    name -> (N,) exact values of each seed's policy (reported, never used for a decision).
    """

    step: int
    stage: str  # "start", "bracket" or "bisect"
    eta: float
    trained: TrainResult
    search: MCCounts
    upper: np.ndarray
    meets: np.ndarray  # (N,) bool
    decision: str = ""
    exact: dict[str, np.ndarray] | None = None

    @property
    def feasible(self) -> bool:
        return bool(self.meets.any())

    @property
    def seeds(self) -> np.ndarray:
        return self.trained.runs.seeds

    @property
    def p_fail(self) -> np.ndarray:
        return failures(self.search) / self.search.episodes

    @property
    def travel(self) -> np.ndarray:
        return self.search.travel[:, 0] / self.search.episodes


def failures(mc: MCCounts) -> np.ndarray:
    """(R,) episodes that did not reach the goal: unsafe plus step cap (the certified event)."""
    return mc.counts[:, OUTCOME_FAIL] + mc.counts[:, OUTCOME_TIMEOUT]


def eta_experiment(exp: Experiment, eta: float | list[float], seeds: int | None = None) -> Experiment:
    """The experiment with its eta (one, or a list) and optionally ``train.seeds`` replaced."""
    etas = [float(e) for e in np.atleast_1d(eta)]
    update: dict[str, Any] = {"rewards": exp.rewards.model_copy(update={"eta": etas})}
    if seeds is not None:
        update["train"] = exp.train.model_copy(update={"seeds": int(seeds)})
    return exp.model_copy(update=update)


def rollouts(
    world: World, seeds: np.ndarray, policy: np.ndarray, episodes: int, phase: int, master: int | None = None
) -> MCCounts:
    """``episodes`` rollouts of each policy from I, capped at ``risk.max_steps``.

    policy: the world's policy rows; row r uses seed ``seeds[r]``'s stream of ``phase`` (so
    policies of one seed at different etas share draws) under the master seed ``master``
    (default: the world's ``train.seed``).
    """
    master = world.exp.train.seed if master is None else master
    streams = rngmod.stream_states(master, np.asarray(seeds), phase)
    return world.mc(policy, streams, episodes)


def exact_values(world: World, policy: np.ndarray) -> dict[str, np.ndarray] | None:
    """Exact values of each policy where the model is known (reported, never used to decide):
    within the cap (the certified event: failure or timeout) and uncapped; else None."""
    ex = world.exact_values(policy, travel=True)
    if not ex:
        return None
    return {
        "p_fail_exact": ex["p_fail_exact"],
        "p_timeout_exact": ex["p_timeout_exact"],
        "p_no_goal_exact": ex["p_fail_exact"] + ex["p_timeout_exact"],
        "p_fail_exact_uncapped": ex["p_fail_exact_uncapped"],
        "travel_return_exact": ex["travel_return_exact"],
    }


def start_action_names(trained: TrainResult) -> np.ndarray:
    """(N,) names of each seed's greedy action at I."""
    return np.asarray(trained.action_names)[trained.start_action]


# --------------------------------------------------------------------------------------------
# Search


def _try_eta(
    world: World,
    tr: Train,
    eta: float,
    step: int,
    stage: str,
    episodes: int,
    level: float,
    delta: float,
    with_exact: bool,
) -> Trial:
    trained = train(world, Runs(np.array([float(eta)]), np.arange(tr.seeds)), train=tr)
    seeds = trained.runs.seeds
    search = rollouts(world, seeds, trained.policy, episodes, rngmod.PHASE_SEARCH, tr.seed)
    upper = clopper_pearson_upper(failures(search), search.episodes, level)
    meets = (upper <= delta) & ~trained.diverged
    exact = exact_values(world, trained.policy) if with_exact else None
    return Trial(step, stage, float(eta), trained, search, upper, meets, exact=exact)


def summary_of(t: Trial) -> str:
    """One line on an eta tried: seeds meeting Delta, P_fail range, start actions."""
    acts = start_action_names(t.trained)
    values, n = np.unique(acts, return_counts=True)
    starts = ", ".join(f"{v} {c}" for v, c in zip(values, n, strict=True))
    return (
        f"eta {t.eta:.6g}: {int(t.meets.sum())}/{len(t.seeds)} seeds meet Delta on the search set, "
        f"P_fail {t.p_fail.min():.4f}..{t.p_fail.max():.4f} (best bound {t.upper.min():.4f}), "
        f"start actions {starts}"
    )


def search_eta(
    world: World,
    s: TuneSettings,
    episodes: int,
    level: float,
    usage: Usage,
    reserve: int,
    progress: Progress,
    tr: Train | None = None,
) -> tuple[list[Trial], int | None, int | None, str]:
    """Bracket then bisect eta (module docstring) in the runs of one world (its cache of exact
    values serves every eta; ``tr``: the ``train:`` section, default the world's). Returns
    trials, lo, hi, why it stopped."""
    tr = world.exp.train if tr is None else tr
    n_seeds = tr.seeds
    cost = n_seeds * (tr.episodes + episodes)
    trials: list[Trial] = []

    def attempt(eta: float, stage: str) -> Trial | None:
        if len(trials) >= s.max_trials or not usage.fits(cost, reserve):
            return None
        t = _try_eta(world, tr, eta, len(trials), stage, episodes, level, s.delta, s.exact)
        usage.trainings += 1
        usage.training_episodes += n_seeds * tr.episodes
        usage.search_rollouts += n_seeds * episodes
        trials.append(t)
        progress(f"tune: {stage} {summary_of(t)}")
        return t

    def stopped() -> str:
        return "budget exhausted" if not usage.fits(cost, reserve) else f"{s.max_trials} etas tried"

    t = attempt(0.0, "start")
    if t is None:
        need = cost + reserve
        raise TuneError(
            f"--budget {s.budget}: too small; one eta ({n_seeds} seeds x {tr.episodes:,} "
            f"training + {episodes:,} search rollouts) plus the validation rollouts need {need:,} episodes"
        )
    if t.feasible:
        t.decision = "feasible at eta = 0: the unconstrained optimum meets Delta; stop"
        return trials, None, 0, "eta = 0 is feasible"
    t.decision = "infeasible: raise eta"
    lo, hi = 0, None
    eta = s.eta_first
    while hi is None:
        eta = min(eta, s.eta_max)
        t = attempt(eta, "bracket")
        if t is None:
            return trials, lo, None, stopped()
        if t.feasible:
            hi = t.step
            t.decision = "feasible: bracket found, bisect below"
        else:
            lo = t.step
            if eta >= s.eta_max:
                t.decision = "infeasible at eta_max: stop"
                return trials, lo, None, f"no eta <= eta_max = {s.eta_max:g} is feasible"
            t.decision = "infeasible: raise eta"
        eta *= s.growth
    while True:
        a, b = trials[lo].eta, trials[hi].eta
        if b - a <= s.rel_tol * max(b, s.eta_first):
            width = f"bracket width {b - a:.4g} <= rel_tol {s.rel_tol:g} x {max(b, s.eta_first):.4g}"
            return trials, lo, hi, width
        mid = math.sqrt(a * b) if a > 0 else b / 2.0
        t = attempt(mid, "bisect")
        if t is None:
            return trials, lo, hi, stopped()
        if t.feasible:
            hi = t.step
            t.decision = "feasible: new upper end of the bracket"
        else:
            lo = t.step
            t.decision = "infeasible: new lower end of the bracket"
