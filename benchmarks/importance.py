"""Importance sampling against plain Monte Carlo at P_fail ~ 1e-5 (the numbers of docs/certify.md,
"Rare events"): episodes for a relative half-width of 50% and episodes to a verdict.

World: ``tests/rare_world.py``'s gambler's ruin, P_fail = 1.6935e-5 exactly (cap 100 steps).
IS: ``riskrl certify --method is``'s pilot (4,000 episodes, seed 0), eps 0.1, the betting
confidence sequence on X / B with B the exact sure bound. Plain MC: the beta-binomial mixture
confidence sequence of ``certify --method mc`` (the median count k = n p at each n, with the prior
centred on the true P_fail: as favourable to MC as it gets), and the CLT (Wald) n for reference.
Every interval here is anytime-valid at alpha 0.05 per side unless labelled CLT.

Continuous world: ``tests/rare_world.py``'s corridor (noise 0.012), IS with the noise scaled by the
CE-tuned kappa against a 100-million-episode plain Monte Carlo run (CLT standard errors).
"""

from __future__ import annotations

import math
import time

import numpy as np

from benchmarks.common import Report
from riskrl.algorithms.importance import cross_entropy, is_rollouts, max_weight
from riskrl.base import betting
from riskrl.base import rng as rngmod
from riskrl.base.confseq import CERTIFIED, REFUTED, lower_bound, upper_bound, verdict_prior
from riskrl.exact.grid import evaluate_policy_horizon
from riskrl.pipelines import certify_is
from riskrl.pipelines.certify import decide
from tests.rare_world import ruin_model

ALPHA, EPS, CAP, REL = 0.05, 0.1, 100, 0.5
Z = 1.959963984540054


def _setup():
    model, policy = ruin_model(), np.zeros(11, dtype=np.int64)
    exact = evaluate_policy_horizon(model, policy, CAP)[0]
    n_pilot = certify_is.PILOT_ITERATIONS * certify_is.PILOT_RUNS
    pilot = rngmod.stream_states(0, range(n_pilot), rngmod.PHASE_MC, (certify_is.IS_PART, 0))
    ce = cross_entropy(
        model, policy, EPS, certify_is.PILOT_EPISODES, CAP,
        pilot.reshape(certify_is.PILOT_ITERATIONS, certify_is.PILOT_RUNS, 4), False, certify_is.BETA0,
    )  # fmt: skip
    bound = max_weight(model, policy, ce.beta, EPS, CAP)
    return model, policy, exact, ce, bound


def _x(model, policy, beta, runs, episodes, seed):
    streams = rngmod.stream_states(seed, range(runs), rngmod.PHASE_MC, (99, 1))
    return is_rollouts(model, np.repeat(policy[None], runs, 0), beta, EPS, episodes, CAP, streams).x


def is_half_width(x, bound, exact, grid) -> int:
    """The first n of ``grid`` at which the betting CS's half-width is <= REL * exact (-1: none)."""
    for n in grid:
        lower, upper = betting.bounds(x[:n], bound, ALPHA, tol=1e-3)
        if upper - lower <= 2 * REL * exact:
            return int(n)
    return -1


def mc_half_width(p: float, prior) -> int:
    """The first n (1% steps) at which the beta-binomial CS at the median count k = n p has a
    half-width <= REL * p."""
    n = 1000.0
    while n < 1e10:
        k = int(round(n * p))
        lo, hi = float(lower_bound(int(n), k, ALPHA, prior)), float(upper_bound(int(n), k, ALPHA, prior))
        if hi - lo <= 2 * REL * p:
            return int(n)
        n *= 1.01
    return -1


def mc_verdict_episodes(p: float, delta: float, runs: int, seed: int) -> tuple[float, float, float]:
    """Plain MC's sequential verdict (certify --method mc, batches of 20,000 up to 4e7 episodes),
    from binomial counts: median episodes, fraction certified, fraction refuted."""
    batch, n_batches = 20_000, 2_000
    gen = np.random.default_rng(seed)
    failures = gen.binomial(batch, p, (runs, n_batches))
    v = decide(failures, np.full(n_batches, batch), delta, ALPHA, bounds=False)
    episodes = np.where(v.outcome == 0, np.inf, v.batches * batch)
    return (
        float(np.median(episodes)),
        float((v.outcome == CERTIFIED).mean()),
        float((v.outcome == REFUTED).mean()),
    )


def rows() -> list[str]:
    t0 = time.perf_counter()
    model, policy, exact, ce, bound = _setup()
    runs, episodes = 100, 6000
    x = _x(model, policy, ce.beta, runs, episodes, 11)
    rel_sd = float(x.std() / x.mean())
    grid = np.unique(np.round(100 * 1.1 ** np.arange(40)).astype(int))
    grid = grid[grid <= episodes]
    n_is = np.array([is_half_width(x[r], bound, exact, grid) for r in range(runs)])
    n_is_clt = (Z * rel_sd / REL) ** 2
    n_mc = mc_half_width(exact, verdict_prior(exact))
    n_mc_clt = (Z / REL) ** 2 * (1 - exact) / exact
    # With B = 1 / eps instead of the exact bound: the upper bound at m = (1 + REL) p can grow by at
    # most a factor 1 + C m' / (1 - m') per episode, so it needs at least this many.
    m = (1 + REL) * exact
    n_loose = (1 / EPS - m) * math.log(1 / ALPHA) / (betting.C * (m - exact))
    out = [
        f"rare-event world: gambler's ruin, exact P_fail {exact:.5g} (cap {CAP}); CE pilot 4,000 "
        f"episodes -> beta {ce.beta:.4g}; sure bound B = {bound:.3g} (1 / eps = {1 / EPS:g})",
        f"IS per-episode relative sd {rel_sd:.2f} (plain MC: {math.sqrt((1 - exact) / exact):.0f})",
        f"episodes for a relative half-width of {REL:.0%} (alpha {ALPHA} per side): IS + betting CS "
        f"median {np.median(n_is[n_is > 0]):,.0f} (90th pct {np.percentile(n_is[n_is > 0], 90):,.0f}; "
        f"{(n_is < 0).sum()} of {runs} runs not within {episodes:,}) + 4,000 pilot; IS CLT {n_is_clt:,.0f}; "
        f"IS + betting CS with B = 1/eps >= {n_loose:,.0f}; plain MC beta-binomial CS {n_mc:,}; "
        f"plain MC CLT {n_mc_clt:,.0f}",
    ]
    xv = _x(model, policy, ce.beta, 200, 20_000, 12)
    for factor in (2.0, 1.5, 1 / 1.5, 1 / 2):
        delta = factor * exact
        v = betting.verdict(xv, bound, delta, ALPHA)
        n = np.where(v.outcome == 0, np.inf, (v.index // 100 + 1) * 100)
        mc_med, mc_cert, mc_ref = mc_verdict_episodes(exact, delta, 200, 13)
        out.append(
            f"verdict at delta = P_fail x {factor:.3g} ({delta:.3g}): IS median {np.median(n):,.0f} episodes "
            f"(+ 4,000 pilot; certified {(v.outcome == CERTIFIED).mean():.3f}, refuted "
            f"{(v.outcome == REFUTED).mean():.3f}, 200 runs); plain MC median {mc_med:,.0f} "
            f"(certified {mc_cert:.3f}, refuted {mc_ref:.3f})"
        )
    out.append(f"(measured in {time.perf_counter() - t0:.0f} s)")
    return out


def continuous_rows(mc_episodes: int = 100_000_000, is_episodes: int = 2_000_000) -> list[str]:
    """The corridor (``tests/rare_world.py``, noise 0.012), always East: IS with the CE-tuned
    kappa against a very long plain Monte Carlo run (both with CLT standard errors)."""
    import tempfile
    from pathlib import Path

    from riskrl.algorithms.common import RewardSpec
    from riskrl.algorithms.importance import continuous_rollouts, cross_entropy_kappa
    from riskrl.algorithms.mc import mc_continuous
    from riskrl.base.config import load_experiment
    from riskrl.worlds import world_of
    from tests.rare_world import corridor_weights, write_corridor

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        world = world_of(load_experiment(write_corridor(Path(d) / "corridor.yaml", 0.012)))
    model, spec, w = world.model, world.spec, corridor_weights(world.spec.n_features)
    pilot = rngmod.stream_states(0, range(16), rngmod.PHASE_MC, (certify_is.IS_PART, 0)).reshape(4, 4, 4)
    ce = cross_entropy_kappa(model, spec, w, EPS, 1000, CAP, pilot)
    runs = 8
    streams = rngmod.stream_states(1, range(runs), rngmod.PHASE_MC, (99, 2))
    x = continuous_rollouts(
        model, spec, np.repeat(w[None], runs, 0), ce.beta, EPS, is_episodes // runs, CAP, streams
    ).x
    x = x.ravel()
    t1 = time.perf_counter()
    streams = rngmod.stream_states(1, range(runs), rngmod.PHASE_MC, (99, 3))
    mc = mc_continuous(
        model, spec, np.repeat(w[None], runs, 0), RewardSpec(1.0, 5.0), mc_episodes // runs, CAP, streams
    )
    t2 = time.perf_counter()
    n = int(mc.counts.sum())
    p = mc.counts[:, 1].sum() / n
    est, se = x.mean(), x.std() / math.sqrt(x.size)
    rel_is, rel_mc = x.std() / x.mean(), math.sqrt((1 - p) / p)
    se_mc = math.sqrt(p * (1 - p) / n)
    z_diff = (est - p) / math.hypot(se, se_mc)
    n_betting = (1 / EPS) * math.log(1 / ALPHA) / (betting.C * REL * est)
    return [
        f"continuous corridor (noise 0.012, always East): plain MC {n:,} episodes: P_fail {p:.4g} "
        f"+/- {se_mc:.2g} (1 SE, {t2 - t1:.0f} s); IS (CE pilot 16,000 episodes -> kappa {ce.beta:.3f}) "
        f"{x.size:,} episodes: {est:.4g} +/- {se:.2g} ({t1 - t0:.0f} s with the pilot); difference "
        f"{z_diff:+.2f} SE",
        f"continuous corridor, per-episode relative sd: IS {rel_is:.0f}, plain MC {rel_mc:.0f}; CLT episodes "
        f"for a 50% relative half-width: IS {(Z * rel_is / REL) ** 2:,.0f}, plain MC "
        f"{(Z * rel_mc / REL) ** 2:,.0f}; a valid (betting) interval with X <= 1 / eps = 10 needs >= "
        f"{n_betting:,.0f} episodes",
    ]


def run(report: Report) -> None:
    for line in rows() + continuous_rows():
        report.note(line)


if __name__ == "__main__":
    run(Report())
