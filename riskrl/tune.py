"""`riskrl tune-eta`: from a failure threshold Delta to a learned policy with a certificate.

Problem 1 of the paper asks for the best travel return subject to ``P_fail <= Delta``; the
learners solve Problem 2 (the Lagrangian, eq. 8) for a given eta. This module searches eta with
the experiment's own learner (``runner.train``, all seeds in parallel) and certifies the result
with rollouts that no search decision has seen. Plain functions; the only file I/O is the thin
writer ``write_tune`` (through ``riskrl.io``).

**The event certified.** Here P_fail is the probability that an episode from I does *not* reach a
goal within ``risk.max_steps`` steps: a failure and a timeout (the step cap) both count as a
failure. That is conservative: it bounds the capped failure probability (the Monte Carlo event of
``estimate-risk``) and the uncapped one too, since an episode that fails after the cap is a
timeout within it.

**Search** (decisions use only training, stream ``PHASE_TRAIN``, and search-time rollouts, stream
``PHASE_SEARCH``). For each eta tried every seed is trained and its greedy policy rolled out
``episodes`` times; a seed *meets* Delta when its one-sided Clopper-Pearson bound, at the
per-policy level of the certificate below, is <= Delta, and eta is *feasible* when some seed
meets it. (1) eta = 0: if feasible, done. (2) Bracket: eta_first, eta_first * growth, ... (the
last clipped to eta_max) until feasible. (3) Bisection at the geometric midpoint of the largest
infeasible eta ``lo`` and the smallest feasible ``hi`` until ``hi - lo <= rel_tol * max(hi,
eta_first)``. The optimal P_fail is non-increasing in eta but piecewise constant, so the answer
is an interval: ``[lo, hi]`` brackets the breakpoint where the learned policies switch, and the
result states what changes across it (start actions, P_fail; for grids the exact breakpoints
inside it).

**Certificate** (stream ``PHASE_VALIDATE``, never used by the search). The candidates are fixed by
the search alone: every (non-diverged) seed's policy at ``hi`` and at the next larger feasible eta
tried, and with ``mixture`` also at ``lo`` (if no eta is feasible: the seeds of the eta whose best
search bound was smallest). With K candidates, each is rolled out ``episodes`` fresh times and
bounded by Clopper-Pearson at level ``1 - (1 - confidence) / K`` (Bonferroni). By the union bound
all K bounds hold together with probability >= confidence, so every choice made afterwards from
the validation data -- the best validation travel return among the certified candidates, or a
mixture -- keeps the stated confidence. Seeds are separate policies; the result counts how many
are certified.

**Mixture.** Per-episode randomisation: the safer candidate ``a`` with probability ``q``, the
riskier ``b`` with ``1 - q``. Its P_fail ``q p_a + (1 - q) p_b`` is linear in q and at most ``q U_a
+ (1 - q) U_b`` on the same event on which all K bounds hold, so the mixture with the smallest q
for which that is <= Delta is certified at the same confidence without further rollouts (a union
bound over the two policies' validation counts). We take the pair and q that maximise the
estimated travel return ``q J_a + (1 - q) J_b``. This is the learned counterpart of the exact LP
optimum (``exact.lp``), which randomises in one state.

**Budget.** Counted in episodes: training (seeds x ``train.episodes`` per eta tried) plus rollouts
(search and validation). The validation rollouts are reserved up front; the search stops when the
next eta would not fit.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from riskrl import runner
from riskrl.algorithms.common import FAIL, TIMEOUT, EpisodeLog
from riskrl.algorithms.mc import MCCounts
from riskrl.base import rng as rngmod
from riskrl.base.config import Experiment
from riskrl.base.errors import RiskrlError
from riskrl.base.stats import clopper_pearson_upper

TUNE_CSV = "tune.csv"
CERTIFICATE_JSON = "certificate.json"
TUNE_PNG = "tune.png"
POLICY_DIR = "policy"  # the certified deterministic policy
MIX_SAFE_DIR = "mixture-safe"  # the mixture's safe policy, when it is not the one in policy/
MIX_RISKY_DIR = "mixture-risky"

Progress = Callable[[str], None]

EVENT = (
    "P_fail = P(no goal within risk.max_steps steps from I): failures and timeouts both count as "
    "failures (conservative; it also bounds the uncapped P_fail)"
)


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
    trained: runner.TrainResult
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
        return _failures(self.search) / self.search.episodes

    @property
    def travel(self) -> np.ndarray:
        return self.search.travel[:, 0] / self.search.episodes


@dataclass
class Candidate:
    """One seed's policy at one eta, certified on the validation set."""

    trial: int  # index into TuneResult.trials
    row: int  # the seed's row in that trial
    eta: float
    seed: int
    episodes: int
    failures: int  # failures + timeouts (the certified event)
    unsafe: int  # failures only
    timeouts: int
    upper: float  # Clopper-Pearson bound at the per-policy (Bonferroni) level
    travel_return: float  # validation mean
    certified: bool

    @property
    def p_fail(self) -> float:
        return self.failures / self.episodes


@dataclass
class Mixture:
    """Safer candidate ``safe`` with probability q, riskier ``risky`` with 1 - q, per episode."""

    safe: int  # index into TuneResult.candidates
    risky: int
    q: float
    upper: float
    p_fail: float  # validation estimate q p_a + (1 - q) p_b
    travel_return: float  # validation estimate q J_a + (1 - q) J_b


@dataclass
class TuneResult:
    settings: TuneSettings
    episodes: int  # rollouts per policy per set
    trials: list[Trial]
    lo: int | None  # trial index of the largest infeasible eta below hi
    hi: int | None  # trial index of the smallest feasible eta
    candidates: list[Candidate]
    per_policy_confidence: float
    chosen: int | None  # index into candidates
    mixture: Mixture | None
    usage: Usage
    stop_reason: str
    seconds: float
    exact: dict[str, Any] | None = None  # grids: exact values of the choice and of the optimum
    reference: pd.DataFrame | None = None  # grids: breakpoints.csv of the exact step function
    bracket_text: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return self.chosen is not None

    @property
    def best_upper(self) -> Candidate | None:
        """The candidate with the smallest certified bound (the safest certified P_fail)."""
        return min(self.candidates, key=lambda c: c.upper) if self.candidates else None

    @property
    def n_certified(self) -> int:
        return sum(c.certified for c in self.candidates)


# --------------------------------------------------------------------------------------------
# Pieces


def _failures(mc: MCCounts) -> np.ndarray:
    """(R,) episodes that did not reach the goal: unsafe plus step cap (the certified event)."""
    return mc.counts[:, FAIL] + mc.counts[:, TIMEOUT]


def eta_experiment(exp: Experiment, eta: float, seeds: int | None = None) -> Experiment:
    """The experiment with the single eta (and optionally ``train.seeds``) replaced."""
    update: dict[str, Any] = {"rewards": exp.rewards.model_copy(update={"eta": [float(eta)]})}
    if seeds is not None:
        update["train"] = exp.train.model_copy(update={"seeds": int(seeds)})
    return exp.model_copy(update=update)


def _policy_arrays(exp: Experiment, trained: runner.TrainResult) -> np.ndarray:
    return trained.policy if exp.env.type == "grid" else trained.params


def rollouts(exp: Experiment, seeds: np.ndarray, policy: np.ndarray, episodes: int, phase: int) -> MCCounts:
    """``episodes`` rollouts of each policy from I, capped at ``risk.max_steps``.

    policy: (R, S) grid actions or (R, A, F) continuous weights; row r uses seed ``seeds[r]``'s
    stream of ``phase`` (so policies of one seed at different etas share draws).
    """
    streams = rngmod.stream_states(exp.train.seed, np.asarray(seeds), phase)
    reward = np.array([exp.rewards.step_cost, exp.rewards.goal_reward])
    if exp.env.type == "grid":
        from riskrl.algorithms.mc import mc_grid

        model, _ = runner.grid_world(exp)
        return mc_grid(model, policy, reward, episodes, exp.risk.max_steps, streams)
    from riskrl.algorithms.mc import mc_continuous

    model, spec = runner.continuous_world(exp)
    return mc_continuous(model, spec, policy, reward, episodes, exp.risk.max_steps, streams)


def _grid_exact(exp: Experiment, policy: np.ndarray) -> dict[str, np.ndarray]:
    """Exact values of each policy (R, S): within the cap (the certified event) and uncapped."""
    model, _ = runner.grid_world(exp)
    travel = (exp.rewards.step_cost, exp.rewards.goal_reward)
    exact = runner.exact_risk(model, policy, exp.risk.max_steps, travel=travel)
    return {
        "p_fail_exact": exact["p_fail_exact"],
        "p_timeout_exact": exact["p_timeout_exact"],
        "p_no_goal_exact": exact["p_fail_exact"] + exact["p_timeout_exact"],
        "p_fail_exact_uncapped": exact["p_fail_exact_uncapped"],
        "travel_return_exact": exact["travel_return_exact"],
    }


def start_action_names(exp: Experiment, trained: runner.TrainResult) -> np.ndarray:
    """(N,) names of each seed's greedy action at I (both worlds use N, W, S, E)."""
    from riskrl.envs.grid import ACTIONS

    return np.asarray(ACTIONS)[trained.start_action]


def best_mixture(upper: np.ndarray, travel: np.ndarray, delta: float) -> tuple[int, int, float, float] | None:
    """Best certified per-episode mixture of two candidates.

    upper, travel: (K,) certified bounds and estimated travel returns. Over pairs (a, b) with
    U_a <= delta < U_b and J_b > J_a, q = (U_b - delta) / (U_b - U_a) is the smallest weight on a
    with q U_a + (1 - q) U_b <= delta. Returns (a, b, q, q J_a + (1 - q) J_b) of the best pair, or
    None if no pair beats nothing (caller compares with the best deterministic candidate).
    """
    best = None
    safe = np.flatnonzero(upper <= delta)
    risky = np.flatnonzero(upper > delta)
    for a in safe:
        for b in risky:
            if not travel[b] > travel[a]:
                continue
            q = float((upper[b] - delta) / (upper[b] - upper[a]))
            # Round q up a hair so the certified combination stays <= delta in floating point.
            q = min(1.0, q + 1e-12)
            value = q * travel[a] + (1.0 - q) * travel[b]
            if best is None or value > best[3]:
                best = (int(a), int(b), q, float(value))
    return best


# --------------------------------------------------------------------------------------------
# Search


def _try_eta(
    exp: Experiment,
    eta: float,
    step: int,
    stage: str,
    episodes: int,
    level: float,
    delta: float,
    with_exact: bool,
) -> Trial:
    e = eta_experiment(exp, eta)
    trained = runner.train(e)
    seeds = trained.runs.seeds
    search = rollouts(e, seeds, _policy_arrays(e, trained), episodes, rngmod.PHASE_SEARCH)
    upper = clopper_pearson_upper(_failures(search), search.episodes, level)
    meets = (upper <= delta) & ~trained.diverged
    exact = _grid_exact(e, trained.policy) if exp.env.type == "grid" and with_exact else None
    return Trial(step, stage, float(eta), trained, search, upper, meets, exact=exact)


def _summary(t: Trial, exp: Experiment) -> str:
    acts = start_action_names(exp, t.trained)
    values, n = np.unique(acts, return_counts=True)
    starts = ", ".join(f"{v} {c}" for v, c in zip(values, n, strict=True))
    return (
        f"eta {t.eta:.6g}: {int(t.meets.sum())}/{len(t.seeds)} seeds meet Delta on the search set, "
        f"P_fail {t.p_fail.min():.4f}..{t.p_fail.max():.4f} (best bound {t.upper.min():.4f}), "
        f"start actions {starts}"
    )


def search_eta(
    exp: Experiment,
    s: TuneSettings,
    episodes: int,
    level: float,
    usage: Usage,
    reserve: int,
    progress: Progress,
) -> tuple[list[Trial], int | None, int | None, str]:
    """Bracket then bisect eta (module docstring). Returns trials, lo, hi, why it stopped."""
    n_seeds = exp.train.seeds
    cost = n_seeds * (exp.train.episodes + episodes)
    trials: list[Trial] = []

    def attempt(eta: float, stage: str) -> Trial | None:
        if len(trials) >= s.max_trials or not usage.fits(cost, reserve):
            return None
        t = _try_eta(exp, eta, len(trials), stage, episodes, level, s.delta, s.exact)
        usage.trainings += 1
        usage.training_episodes += n_seeds * exp.train.episodes
        usage.search_rollouts += n_seeds * episodes
        trials.append(t)
        progress(f"tune: {stage} {_summary(t, exp)}")
        return t

    def stopped() -> str:
        return "budget exhausted" if not usage.fits(cost, reserve) else f"{s.max_trials} etas tried"

    t = attempt(0.0, "start")
    if t is None:
        need = cost + reserve
        raise TuneError(
            f"--budget {s.budget}: too small; one eta ({n_seeds} seeds x {exp.train.episodes:,} "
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


# --------------------------------------------------------------------------------------------
# Certificate


def candidate_trials(trials: list[Trial], lo: int | None, hi: int | None, mixture: bool) -> list[int]:
    """Trials whose seeds are certified, fixed by the search alone (module docstring)."""
    if hi is None:
        best = [np.min(np.where(t.trained.diverged, np.inf, t.upper)) for t in trials]
        return [int(np.argmin(best))]
    chosen = [hi]
    above = [t for t in trials if t.feasible and t.eta > trials[hi].eta]
    if above:
        chosen.append(min(above, key=lambda t: t.eta).step)
    if mixture and lo is not None:
        chosen.append(lo)
    return chosen


def certify(
    exp: Experiment, trials: list[Trial], which: list[int], episodes: int, confidence: float, delta: float
) -> tuple[list[Candidate], float]:
    """Validation rollouts and Bonferroni Clopper-Pearson bounds of every seed of ``which``."""
    rows = [(i, r) for i in which for r in range(len(trials[i].seeds)) if not trials[i].trained.diverged[r]]
    k = max(1, len(rows))
    level = 1.0 - (1.0 - confidence) / k
    out: list[Candidate] = []
    for i in which:
        t = trials[i]
        keep = [r for (j, r) in rows if j == i]
        if not keep:
            continue
        e = eta_experiment(exp, t.eta)
        pol = _policy_arrays(e, t.trained)[keep]
        mc = rollouts(e, t.seeds[keep], pol, episodes, rngmod.PHASE_VALIDATE)
        fails = _failures(mc)
        upper = clopper_pearson_upper(fails, mc.episodes, level)
        for j, r in enumerate(keep):
            out.append(
                Candidate(
                    trial=i,
                    row=r,
                    eta=t.eta,
                    seed=int(t.seeds[r]),
                    episodes=int(mc.episodes[j]),
                    failures=int(fails[j]),
                    unsafe=int(mc.counts[j, FAIL]),
                    timeouts=int(mc.counts[j, TIMEOUT]),
                    upper=float(upper[j]),
                    travel_return=float(mc.travel[j, 0] / mc.episodes[j]),
                    certified=bool(upper[j] <= delta),
                )
            )
    return out, level


def _bracket_text(exp: Experiment, trials: list[Trial], lo: int | None, hi: int | None, sf) -> str:
    if hi is None:
        safest = trials[candidate_trials(trials, lo, hi, False)[0]]
        return "no eta tried met Delta on the search set; certified the seeds of the safest, " + _summary(
            safest, exp
        )
    if lo is None:
        return f"eta = 0 is feasible: {_summary(trials[hi], exp)}"
    a, b = trials[lo], trials[hi]
    text = f"bracket [{a.eta:.6g}, {b.eta:.6g}]: below, {_summary(a, exp)}; above, {_summary(b, exp)}"
    if sf is not None:
        inside = [x for x in sf.breakpoints if a.eta <= x <= b.eta]
        if inside:
            text += "; exact breakpoint(s) inside: " + ", ".join(f"{x:.6f}" for x in inside)
        else:
            text += "; no exact breakpoint inside (the learned switch is not the optimal one)"
    return text


def _grid_summary(exp: Experiment, res: TuneResult, sf) -> dict[str, Any]:
    """Exact values of the chosen policy (and mixture), the LP optimum J*(Delta), the gaps."""
    from riskrl.exact.lp import solve_constrained

    model, _ = runner.grid_world(exp)
    lam, rg = exp.rewards.step_cost, exp.rewards.goal_reward
    sol = solve_constrained(model, lam, rg, res.settings.delta)
    k = sf.best_meeting(res.settings.delta)
    out: dict[str, Any] = {
        "optimum_feasible": sol.feasible,
        "optimum_travel_return": sol.travel_return if sol.feasible else None,
        "optimum_p_fail": sol.p_fail if sol.feasible else None,
        "optimum_eta_dual": sol.eta_dual if sol.feasible else None,
        "min_p_fail": sol.min_p_fail if not sol.feasible else None,
        "best_eta_policy_travel_return": sf.vertices[k].travel_return if k is not None else None,
        "best_eta_policy_p_fail": sf.vertices[k].p_fail if k is not None else None,
        "best_eta_policy_eta_interval": None if k is None else [float(sf.eta_low[k]), float(sf.eta_high[k])],
    }

    def values(c: Candidate) -> dict[str, float]:
        ex = res.trials[c.trial].exact
        return {name: float(v[c.row]) for name, v in ex.items()}

    if res.chosen is not None:
        v = values(res.candidates[res.chosen])
        out["chosen"] = v
        if sol.feasible:
            out["chosen"]["gap_to_optimum"] = sol.travel_return - v["travel_return_exact"]
        if k is not None:
            out["chosen"]["gap_to_best_eta_policy"] = sf.vertices[k].travel_return - v["travel_return_exact"]
    if res.mixture is not None:
        m = res.mixture
        va, vb = values(res.candidates[m.safe]), values(res.candidates[m.risky])
        mix = {name: m.q * va[name] + (1.0 - m.q) * vb[name] for name in va}
        if sol.feasible:
            mix["gap_to_optimum"] = sol.travel_return - mix["travel_return_exact"]
        out["mixture"] = mix
    return out


def _continuous_reference(
    exp: Experiment, settings: TuneSettings, trials: list[Trial], progress: Progress
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """The DP reference's eta sweep (``exact.continuous_dp``, sweep resolution) and its best row
    meeting Delta: what an optimal policy could reach (model values, not a certificate)."""
    from riskrl.exact import continuous_dp

    eta_top = max(settings.eta_max, max(t.eta for t in trials), 1.0)
    progress(f"tune: DP reference sweep on [0, {eta_top:g}] (resolution {continuous_dp.SWEEP_RESOLUTION})")
    bp = continuous_dp.reference_breakpoints(exp, eta_top, resolution=continuous_dp.SWEEP_RESOLUTION)
    ok = bp[bp["p_fail"] <= settings.delta]
    best = ok.loc[ok["travel_return"].idxmax()] if len(ok) else None
    summary = {
        "kind": "continuous DP reference (value iteration on a cell grid, DP model values, uncapped)",
        "resolution": int(continuous_dp.SWEEP_RESOLUTION),
        "min_p_fail": float(bp["p_fail"].min()),
        "best_meeting_delta": None
        if best is None
        else {
            "eta_low": float(best["eta_low"]),
            "eta_high": float(best["eta_high"]),
            "p_fail": float(best["p_fail"]),
            "travel_return": float(best["travel_return"]),
            "start_action": str(best["start_action"]),
        },
    }
    return bp, summary


def tune(exp: Experiment, settings: TuneSettings, progress: Progress = lambda _: None) -> TuneResult:
    """Search eta, certify, choose (module docstring). Raises TuneError on bad settings."""
    settings.check()
    t0 = time.perf_counter()
    episodes = int(settings.episodes or exp.risk.mc_episodes)
    if episodes <= 0:
        raise TuneError("risk.mc_episodes is 0: tune-eta needs rollouts (--set risk.mc_episodes=N)")
    n_seeds = exp.train.seeds
    alpha = 1.0 - settings.confidence
    k_max = n_seeds * (3 if settings.mixture else 2)
    search_level = 1.0 - alpha / k_max
    usage = Usage(settings.budget)
    reserve = k_max * episodes
    trials, lo, hi, why = search_eta(exp, settings, episodes, search_level, usage, reserve, progress)
    progress(f"tune: search stopped: {why}")
    which = candidate_trials(trials, lo, hi, settings.mixture)
    candidates, level = certify(exp, trials, which, episodes, settings.confidence, settings.delta)
    usage.validation_rollouts += sum(c.episodes for c in candidates)
    ok = [i for i, c in enumerate(candidates) if c.certified]
    chosen = max(ok, key=lambda i: candidates[i].travel_return) if ok else None
    mixture = None
    if settings.mixture and chosen is not None:
        upper = np.array([c.upper for c in candidates])
        travel = np.array([c.travel_return for c in candidates])
        best = best_mixture(upper, travel, settings.delta)
        if best is not None and best[3] > candidates[chosen].travel_return:
            a, b, q, value = best
            ca, cb = candidates[a], candidates[b]
            mixture = Mixture(
                a, b, q, q * ca.upper + (1 - q) * cb.upper, q * ca.p_fail + (1 - q) * cb.p_fail, value
            )
    res = TuneResult(
        settings=settings,
        episodes=episodes,
        trials=trials,
        lo=lo,
        hi=hi,
        candidates=candidates,
        per_policy_confidence=level,
        chosen=chosen,
        mixture=mixture,
        usage=usage,
        stop_reason=why,
        seconds=0.0,
    )
    sf = None
    if exp.env.type == "grid" and settings.exact:
        from riskrl.exact.breakpoints import grid_breakpoints
        from riskrl.exact.solve import breakpoints_table

        model, _ = runner.grid_world(exp)
        eta_top = max(settings.eta_max, max(t.eta for t in trials), 1.0)
        sf = grid_breakpoints(model, exp.rewards.step_cost, exp.rewards.goal_reward, eta_top)
        res.reference = breakpoints_table(sf, model.start)
        res.exact = _grid_summary(exp, res, sf)
    elif settings.exact:
        res.reference, res.exact = _continuous_reference(exp, settings, trials, progress)
    res.bracket_text = _bracket_text(exp, trials, lo, hi, sf)
    if settings.mixture and chosen is not None and mixture is None:
        res.notes.append("mixture: no certified mixture beats the best deterministic policy (q = 1)")
    res.seconds = time.perf_counter() - t0
    return res


# --------------------------------------------------------------------------------------------
# Tables


def trace_frame(exp: Experiment, res: TuneResult) -> pd.DataFrame:
    """tune.csv: one row per (eta tried, seed), in the order tried, with validation columns."""
    cand = {(c.trial, c.row): (i, c) for i, c in enumerate(res.candidates)}
    rows = []
    for t in res.trials:
        starts = start_action_names(exp, t.trained)
        for r, seed in enumerate(t.seeds):
            row: dict[str, Any] = {
                "step": t.step,
                "stage": t.stage,
                "eta": t.eta,
                "seed": int(seed),
                "start_action": starts[r],
                "diverged": bool(t.trained.diverged[r]),
                "search_episodes": int(t.search.episodes[r]),
                "search_failures": int(_failures(t.search)[r]),
                "search_timeouts": int(t.search.counts[r, TIMEOUT]),
                "p_fail_search": t.p_fail[r],
                "p_fail_search_upper": t.upper[r],
                "travel_return_search": t.travel[r],
                "meets_delta_search": bool(t.meets[r]),
                "eta_feasible": t.feasible,
                "decision": t.decision,
                "bracket": "lo" if t.step == res.lo else "hi" if t.step == res.hi else "",
            }
            i, c = cand.get((t.step, r), (None, None))
            row.update(
                candidate=c is not None,
                val_episodes=c.episodes if c else None,
                val_failures=c.failures if c else None,
                val_unsafe=c.unsafe if c else None,
                val_timeouts=c.timeouts if c else None,
                p_fail_val=c.p_fail if c else None,
                p_fail_val_upper=c.upper if c else None,
                travel_return_val=c.travel_return if c else None,
                certified=c.certified if c else False,
                chosen=i is not None and i == res.chosen,
            )
            if t.exact is not None:
                row.update({name: float(v[r]) for name, v in t.exact.items()})
            rows.append(row)
    df = pd.DataFrame(rows)
    for col in ("val_episodes", "val_failures", "val_unsafe", "val_timeouts"):
        df[col] = df[col].astype("Int64")
    return df


def _candidate_dict(c: Candidate) -> dict[str, Any]:
    return {
        "eta": c.eta,
        "seed": c.seed,
        "episodes": c.episodes,
        "failures": c.failures,
        "unsafe": c.unsafe,
        "timeouts": c.timeouts,
        "p_fail": c.p_fail,
        "upper_bound": c.upper,
        "travel_return": c.travel_return,
    }


def certificate_dict(exp: Experiment, res: TuneResult) -> dict[str, Any]:
    """certificate.json."""
    s = res.settings
    trials = res.trials
    cert: dict[str, Any] = {
        "experiment": exp.name,
        "delta": s.delta,
        "confidence": s.confidence,
        "feasible": res.feasible,
        "event": EVENT,
        "bound": "one-sided Clopper-Pearson upper bound on the validation set (stream PHASE_VALIDATE, "
        "never used for a search decision)",
        "multiple_testing": (
            f"Bonferroni over the {len(res.candidates)} candidate policies (every seed at the candidate "
            f"etas, fixed by the search): each bound at level {res.per_policy_confidence:.6g}, so all hold "
            f"together with probability >= {s.confidence:g} and the pick (and mixture) keeps it"
        ),
        "per_policy_confidence": res.per_policy_confidence,
        "episodes_per_policy": res.episodes,
        "candidate_etas": sorted({c.eta for c in res.candidates}),
        "seeds_certified": res.n_certified,
        "candidates": len(res.candidates),
        "chosen": None,
        "bracket": {
            "eta_low": trials[res.lo].eta if res.lo is not None else None,
            "eta_high": trials[res.hi].eta if res.hi is not None else None,
            "text": res.bracket_text,
        },
        "search_stopped": res.stop_reason,
        "usage": {
            "budget": s.budget,
            "trainings": res.usage.trainings,
            "training_episodes": res.usage.training_episodes,
            "search_rollouts": res.usage.search_rollouts,
            "validation_rollouts": res.usage.validation_rollouts,
            "total_episodes": res.usage.total,
        },
        "seconds": round(res.seconds, 3),
        "notes": res.notes,
    }
    if res.hi is not None:
        t = trials[res.hi]
        cert["seeds_certified_at_eta_high"] = sum(c.certified for c in res.candidates if c.trial == res.hi)
        cert["seeds_at_eta_high"] = len(t.seeds)
    if res.chosen is not None:
        c = res.candidates[res.chosen]
        cert["chosen"] = _candidate_dict(c) | {
            "start_action": str(_start(exp, res, c)),
            "policy_dir": POLICY_DIR,
        }
    else:
        best = res.best_upper
        cert["smallest_certified_p_fail"] = _candidate_dict(best) if best else None
    if s.mixture:
        m = res.mixture
        if m is not None:
            a, b = res.candidates[m.safe], res.candidates[m.risky]
            cert["mixture"] = {
                "q_safe": m.q,
                "safe": _candidate_dict(a),
                "risky": _candidate_dict(b),
                "upper_bound": m.upper,
                "p_fail": m.p_fail,
                "travel_return": m.travel_return,
                "how": "per episode: run the safe policy with probability q_safe, else the risky one; "
                "bound q U_safe + (1 - q) U_risky (union bound on the same Bonferroni family)",
                "policy_dirs": {
                    "safe": POLICY_DIR if m.safe == res.chosen else MIX_SAFE_DIR,
                    "risky": MIX_RISKY_DIR,
                },
            }
        else:
            cert["mixture"] = None
    if res.exact is not None:
        cert["exact" if exp.env.type == "grid" else "reference"] = res.exact
    return cert


def _start(exp: Experiment, res: TuneResult, c: Candidate) -> str:
    return str(start_action_names(exp, res.trials[c.trial].trained)[c.row])


def summary_lines(exp: Experiment, res: TuneResult) -> list[str]:
    """A few lines for the terminal."""
    s, u = res.settings, res.usage
    lines = [
        f"{u.trainings} trainings ({u.training_episodes:,} episodes), {u.rollouts:,} rollouts "
        f"({u.search_rollouts:,} search + {u.validation_rollouts:,} validation); {res.seconds:.1f} s",
        res.bracket_text,
    ]
    if res.chosen is not None:
        c = res.candidates[res.chosen]
        lines.append(
            f"certified: eta {c.eta:.6g}, seed {c.seed}: {c.failures}/{c.episodes} episodes failed, "
            f"P_fail <= {c.upper:.4f} at {s.confidence:g} (Bonferroni over {len(res.candidates)}), "
            f"travel return {c.travel_return:.4f}; {res.n_certified}/{len(res.candidates)} candidate "
            "policies certified"
        )
    if res.mixture is not None:
        m = res.mixture
        a, b = res.candidates[m.safe], res.candidates[m.risky]
        lines.append(
            f"mixture: q = {m.q:.4f} x (eta {a.eta:.6g}, seed {a.seed}) + {1 - m.q:.4f} x "
            f"(eta {b.eta:.6g}, seed {b.seed}): P_fail <= {m.upper:.4f}, travel return {m.travel_return:.4f}"
        )
    ex = res.exact
    if ex is not None and "chosen" in ex:
        opt = ex["optimum_travel_return"]
        line = (
            f"exact: chosen P_fail {ex['chosen']['p_fail_exact_uncapped']:.5f} "
            f"(no goal within the cap {ex['chosen']['p_no_goal_exact']:.5f}), "
            f"travel return {ex['chosen']['travel_return_exact']:.4f}"
        )
        if opt is not None:
            line += f"; optimum J*(Delta) = {opt:.4f}"
        if "mixture" in ex:
            line += f"; mixture travel return {ex['mixture']['travel_return_exact']:.4f}"
        lines.append(line)
    lines.extend(res.notes)
    return lines


def infeasible_line(res: TuneResult) -> str:
    s = res.settings
    best = res.best_upper
    where = ""
    if best is not None:
        where = f" (smallest certified P_fail bound {best.upper:.4f}, eta {best.eta:.6g}, seed {best.seed})"
    return (
        f"infeasible: no learned policy certified with P_fail <= {s.delta:g} at confidence {s.confidence:g} "
        f"within eta <= {s.eta_max:g}" + (f" and budget {s.budget:,}" if s.budget else "") + where
    )


# --------------------------------------------------------------------------------------------
# Writing (thin: io helpers do the work)


def _single_run(trained: runner.TrainResult, row: int) -> runner.TrainResult:
    """The TrainResult of one run (one eta, one seed)."""
    sl = slice(row, row + 1)
    runs = runner.Runs(trained.runs.etas, trained.runs.seeds[sl])
    log = EpisodeLog(*(a[sl] for a in trained.log))
    n = len(trained.runs.seeds)
    return runner.TrainResult(
        runs=runs,
        params=trained.params[sl],
        policy=None if trained.policy is None else trained.policy[sl],
        start_action=trained.start_action[sl],
        log=log,
        diverged=trained.diverged[sl],
        env_steps=int(trained.log.steps[row].sum()) if trained.log.steps.size else trained.env_steps // n,
        kernel_seconds=trained.kernel_seconds / n,
    )


def write_policy(run: Path, exp: Experiment, res: TuneResult, c: Candidate) -> None:
    """An ordinary run directory holding the one policy (eta, seed) of candidate ``c``."""
    from riskrl import io

    run.mkdir(parents=True, exist_ok=False)
    e = eta_experiment(exp, c.eta, seeds=1)
    io.write_train(run, e, _single_run(res.trials[c.trial].trained, c.row), 0.0)
    manifest = io.read_manifest(run)  # lists the run's one seed, index c.seed of the master seed
    manifest["tune_eta"] = {
        "note": f"seed index {c.seed} of master seed {e.train.seed}; `riskrl train` of this config with "
        f"train.seeds >= {c.seed + 1} retrains it",
        "delta": res.settings.delta,
    }
    (run / io.MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")


def write_tune(out: Path, exp: Experiment, res: TuneResult) -> None:
    """config.yaml, tune.csv, certificate.json, tune.png and the chosen policy's run directory."""
    from riskrl import io
    from riskrl.report.tune_plots import write_tune_figure

    frame = trace_frame(exp, res)
    tables = {TUNE_CSV: frame}
    io.write_tables(out, exp, tables)
    cert = certificate_dict(exp, res)
    (Path(out) / CERTIFICATE_JSON).write_text(json.dumps(cert, indent=2, default=_json_default) + "\n")
    write_tune_figure(Path(out) / TUNE_PNG, frame, res.reference, cert)
    if res.chosen is not None:
        write_policy(Path(out) / POLICY_DIR, exp, res, res.candidates[res.chosen])
    if res.mixture is not None:
        m = res.mixture
        if m.safe != res.chosen:
            write_policy(Path(out) / MIX_SAFE_DIR, exp, res, res.candidates[m.safe])
        write_policy(Path(out) / MIX_RISKY_DIR, exp, res, res.candidates[m.risky])


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
