"""`tune-eta`, part 2: the certificate (validation rollouts, Clopper-Pearson with Bonferroni)
and the mixture of two certified policies. See ``riskrl.pipelines.tune`` for the method.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_TIMEOUT
from riskrl.base import rng as rngmod
from riskrl.base.stats import clopper_pearson_upper
from riskrl.pipelines.tune.search import Trial, TuneSettings, Usage, failures, rollouts
from riskrl.worlds import ReferenceKind, World

EVENT = (
    "P_fail = P(no goal within risk.max_steps steps from I): failures and timeouts both count as "
    "failures (conservative; it also bounds the uncapped P_fail)"
)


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
    # The world's reference (never used for a decision): its kind, certificate.json values (exact
    # worlds: of the choice and of the optimum) and breakpoints.csv-style table.
    reference_kind: ReferenceKind = ReferenceKind.EXACT
    exact: dict[str, Any] | None = None
    reference: pd.DataFrame | None = None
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
    world: World,
    trials: list[Trial],
    which: list[int],
    episodes: int,
    confidence: float,
    delta: float,
    master: int | None = None,
) -> tuple[list[Candidate], float]:
    """Validation rollouts and Bonferroni Clopper-Pearson bounds of every seed of ``which``
    (``master``: the master seed of their streams, default the world's ``train.seed``)."""
    rows = [(i, r) for i in which for r in range(len(trials[i].seeds)) if not trials[i].trained.diverged[r]]
    k = max(1, len(rows))
    level = 1.0 - (1.0 - confidence) / k
    out: list[Candidate] = []
    for i in which:
        t = trials[i]
        keep = [r for (j, r) in rows if j == i]
        if not keep:
            continue
        mc = rollouts(world, t.seeds[keep], t.trained.policy[keep], episodes, rngmod.PHASE_VALIDATE, master)
        fails = failures(mc)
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
                    unsafe=int(mc.counts[j, OUTCOME_FAIL]),
                    timeouts=int(mc.counts[j, OUTCOME_TIMEOUT]),
                    upper=float(upper[j]),
                    travel_return=float(mc.travel[j, 0] / mc.episodes[j]),
                    certified=bool(upper[j] <= delta),
                )
            )
    return out, level
