"""``riskrl certify --method is``: the certificate's estimator by importance sampling.

For a riskrl tabular world (grid, finite model, racetrack) and a deterministic policy table:

1. **Pilot** (``algorithms.importance.cross_entropy``): ``PILOT_ITERATIONS`` rounds of
   ``PILOT_RUNS`` x ``PILOT_EPISODES`` episodes on streams of their own (phase MC, part
   ``(IS_PART, PILOT_PART, round)``), tuning the proposal's slip ``beta`` by cross-entropy. The
   certifying episodes never see these draws, so beta is fixed before they start.
2. **The sure bound** B = ``max_weight``: the largest X = L * 1{event} any episode can give under
   that proposal (exact, by dynamic programming on the model), at most 1 / eps.
3. **Sequential verdict**: batch j is stream j of phase MC, part ``(IS_PART, CERTIFY_PART)``;
   its episodes' X go to the betting tests at m = delta (``base.betting.verdict``), which may stop
   after any batch: certified / refuted each wrong with probability <= alpha, else undecided at
   the budget. The bounds at the stopping point are the betting confidence sequence's.

The event is the one plain Monte Carlo counts: a failure, or under ``--timeout fail`` a failure or
a capped episode; ``--timeout exclude`` (a ratio of two probabilities) is refused.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT, OUTCOMES
from riskrl.algorithms.importance import cross_entropy, is_rollouts, max_weight
from riskrl.base import betting
from riskrl.base import rng as rngmod
from riskrl.base.confseq import CERTIFIED, UNDECIDED
from riskrl.base.confseq import OUTCOMES as VERDICTS
from riskrl.base.errors import BadInput
from riskrl.base.resources import check_memory
from riskrl.pipelines.certify_targets import (
    AHEAD_BYTES,
    MAX_AHEAD,
    CertifySettings,
    Outcome,
    Target,
    WorldTarget,
)
from riskrl.pipelines.common import Progress
from riskrl.worlds.tabular import TabularWorld

NAME = "importance sampling, betting CS"
IS_PART = 7  # the sub-streams of phase MC that --method is draws from (plain MC uses none)
PILOT_PART, CERTIFY_PART = 0, 1
PILOT_ITERATIONS = 4
PILOT_RUNS = 4
PILOT_EPISODES = 250  # per run and round: 4 x 4 x 250 = 4,000 pilot episodes
BETA0 = 0.9
REFERENCES = [
    "Hesterberg (1995), Weighted average importance sampling and defensive mixture distributions, "
    "Technometrics 37(2)",
    "de Boer, Kroese, Mannor & Rubinstein (2005), A tutorial on the cross-entropy method, "
    "Ann. Oper. Res. 134",
    "Waudby-Smith & Ramdas (2024), Estimating means of bounded random variables by betting, JRSS-B 86(1)",
]
TIMEOUT_EVENT = {"fail": True, "ok": False}  # --timeout -> a capped episode is the event


def _checked(target: Target, s: CertifySettings) -> WorldTarget:
    if not isinstance(target, WorldTarget):
        raise BadInput(
            f"--method is: needs a riskrl world with a known model (an experiment file or run directory); "
            f"{target.recorded_target} is a Gymnasium env: use --method mc"
        )
    if not isinstance(target.world, TabularWorld):
        raise BadInput(
            f"--method is: applies to tabular worlds (grid, finite, racetrack) so far; "
            f"{target.recorded_target} is a {target.world.name} world: use --method mc"
        )
    if target.pol.kind != "deterministic":
        raise BadInput(
            f"--method is: needs a deterministic policy table (one action per state); policy "
            f"{target.recorded_policy} is {target.pol.kind}: use --method mc"
        )
    return target


def check(s: CertifySettings) -> None:
    """BadInput for options --method is cannot take (before any episode)."""
    eps = s.is_eps
    if not (isinstance(eps, int | float) and 0.0 < eps <= 1.0):
        raise BadInput(f"--is-eps {eps}: must be in (0, 1] (the share of nominal episodes)")
    if s.timeout not in TIMEOUT_EVENT:
        raise BadInput(
            f"--timeout {s.timeout}: --method is estimates one probability; choose "
            f"{' or '.join(TIMEOUT_EVENT)}"
        )
    # Every episode's X is kept (the bounds at the end are computed on all of them): 8 bytes each.
    check_memory({"every episode's X": 8 * s.max_episodes}, ["--max-episodes"], flag="--method mc")


def sequential_is(target: Target, s: CertifySettings, progress: Progress) -> Outcome:
    """The IS certification (module docstring); an ``Outcome`` with ``details`` for the
    certificate's method block."""
    tgt = _checked(target, s)
    world, policy = tgt.world, np.asarray(tgt.pol.data, dtype=np.int64)
    model, cap, timeout_fails = world.model, world.exp.risk.max_steps, TIMEOUT_EVENT[s.timeout]
    t0 = time.perf_counter()
    pilot_ids = range(PILOT_ITERATIONS * PILOT_RUNS)
    pilot = rngmod.stream_states(s.seed, pilot_ids, rngmod.PHASE_MC, (IS_PART, PILOT_PART))
    pilot = pilot.reshape(PILOT_ITERATIONS, PILOT_RUNS, 4)
    ce = cross_entropy(model, policy, s.is_eps, PILOT_EPISODES, cap, pilot, timeout_fails, BETA0)
    bound = max_weight(model, policy, ce.beta, s.is_eps, cap, timeout_fails)
    progress(f"certify: pilot set beta {ce.beta:.4g} (events {ce.events}); X <= {bound:.4g} surely")
    n_batches = -(-s.max_episodes // s.batch)
    sizes = np.full(n_batches, s.batch, dtype=np.int64)
    sizes[-1] = s.max_episodes - s.batch * (n_batches - 1)
    xs: list[np.ndarray] = []
    frames: list[dict[str, np.ndarray]] = []  # episodes.csv's columns, per call
    done, ahead, outcome = 0, 1, UNDECIDED
    while done < n_batches:
        k = min(ahead, MAX_AHEAD, max(1, AHEAD_BYTES // (8 * s.batch)), n_batches - done)
        for size in dict.fromkeys(sizes[done : done + k].tolist()):
            ids = done + np.flatnonzero(sizes[done : done + k] == size)
            x, frame = _batches(model, policy, ce.beta, s, int(size), cap, ids, timeout_fails)
            xs += list(x)
            frames.append(frame)
        done += k
        v = betting.verdict(np.concatenate(xs)[None], bound, s.delta, s.alpha)
        outcome = int(v.outcome[0])
        if outcome != UNDECIDED:
            done = int(v.index[0]) // s.batch + 1  # the batch in which the test crossed
            break
        ahead *= 2
    rows = {name: np.concatenate([f[name] for f in frames]) for name in frames[0]}
    order = np.argsort(rows["batch"])  # one row per batch: batch ids are distinct
    order = order[rows["batch"][order] < done]
    rows = {name: col[order] for name, col in rows.items()}
    x = np.concatenate(xs[:done])
    lower, upper = betting.bounds(x, bound, s.alpha)
    if outcome == CERTIFIED:
        upper = min(upper, s.delta)
    timeouts = int(rows[OUTCOMES[OUTCOME_TIMEOUT]].sum())
    events = int(rows[OUTCOMES[OUTCOME_FAIL]].sum()) + (timeouts if timeout_fails else 0)
    details = {
        "is_eps": s.is_eps,
        "beta": ce.beta,
        "bound": bound,
        "estimate": float(x.mean()),
        "pilot": {
            "betas": ce.betas, "events": ce.events, "iterations": PILOT_ITERATIONS, "runs": PILOT_RUNS,
            "episodes_per_run": PILOT_EPISODES, "episodes": PILOT_ITERATIONS * PILOT_RUNS * PILOT_EPISODES,
            "streams": f"phase MC ({rngmod.PHASE_MC}), part ({IS_PART}, {PILOT_PART}), seed indices "
            f"0..{PILOT_ITERATIONS * PILOT_RUNS - 1} (round t: t * {PILOT_RUNS} ..)",
        },
        "streams": f"batch j: phase MC ({rngmod.PHASE_MC}), part ({IS_PART}, {CERTIFY_PART}), seed index j",
    }  # fmt: skip
    return Outcome(
        verdict=VERDICTS[outcome],
        lower=float(lower),
        upper=float(upper),
        episodes=int(x.size),
        failures=events,
        timeouts=timeouts,
        episodes_run=int(x.size),
        batches=done,
        seconds=time.perf_counter() - t0,
        rows=rows,
        details=details,
    )


def _batches(
    model, policy, beta, s, size, cap, ids, timeout_fails
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Batches ``ids`` of ``size`` episodes each: their X (len(ids), size) and episodes.csv rows."""
    streams = rngmod.stream_states(s.seed, ids, rngmod.PHASE_MC, (IS_PART, CERTIFY_PART))
    runs = np.repeat(policy[None], len(ids), axis=0)
    got = is_rollouts(model, runs, beta, s.is_eps, size, cap, streams, timeout_fails)
    n = got.counts.sum(axis=1)
    frame = (
        {"batch": ids, "episodes": n}
        | {OUTCOMES[o]: got.counts[:, o] for o in (OUTCOME_GOAL, OUTCOME_FAIL, OUTCOME_TIMEOUT)}
        | {
            "mean_length": got.steps / n, "is_sum": got.x.sum(axis=1), "is_sum_sq": (got.x**2).sum(axis=1),
            "is_max": got.x.max(axis=1),
        }
    )  # fmt: skip
    return got.x, frame


def method_fields(s: CertifySettings, res: Outcome) -> dict[str, Any]:
    """certificate.json's ``method`` for --method is."""
    return {
        "name": NAME,
        "estimator": "X = L * 1{event}, L = p(tau) / ((1 - eps) q(tau) + eps p(tau)): each episode from p "
        "with probability eps, else from q = (1 - beta) p + beta * uniform over p's support, per (s, a)",
        **res.details,
        "bound_text": "X <= bound surely (exact over every event path within the step cap)",
        "bets": f"Waudby-Smith & Ramdas predictable plug-in, truncated at {betting.C:g} / (1 - m') and "
        f"{betting.C:g} / m', on X / bound",
        "references": REFERENCES,
    }
