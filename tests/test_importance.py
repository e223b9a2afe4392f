"""Importance sampling of rare failures (``algorithms.importance``), the betting confidence
sequence (``base.betting``) and ``riskrl certify --method is``, against exact truth.

The rare-event world is ``tests/rare_world.py``'s gambler's ruin (exact P_fail within the cap
1.6935e-5 by ``exact.grid.evaluate_policy_horizon``). Statistical tests state seed, sample size and
tolerance; guarantees (coverage, wrong verdicts) are checked by >= 1,000 seeded repetitions in one
kernel call each, the rate compared with alpha plus three binomial standard errors.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from riskrl.algorithms.importance import (
    cross_entropy,
    is_rollouts,
    max_weight,
    nominal_prob,
    proposal,
)
from riskrl.base import betting
from riskrl.base import rng as rngmod
from riskrl.base.confseq import CERTIFIED, REFUTED
from riskrl.base.errors import BadInput
from riskrl.envs.finite import CELL_GOAL, CELL_SAFE, as_finite
from riskrl.exact.grid import evaluate_policy_horizon
from riskrl.pipelines.certify import CertifySettings, certify, check
from tests.conftest import ROOT
from tests.rare_world import ruin_model, ruin_p_fail, write_experiment

ALPHA = 0.05
CAP = 100
BETA = 0.99  # near the CE optimum on the ruin world (cross_entropy finds 0.999)
EPS = 0.1


def _streams(n: int, seed: int, part: int = 0) -> np.ndarray:
    return rngmod.stream_states(seed, range(n), rngmod.PHASE_MC, (99, part))


def _exact(model, policy, cap, timeout_fails=False) -> float:
    fail, _, running, _ = evaluate_policy_horizon(model, policy, cap)
    return fail + (running if timeout_fails else 0.0)


def _binomial_limit(rate: float, reps: int) -> float:
    return rate + 3.0 * math.sqrt(rate * (1.0 - rate) / reps)


# --------------------------------------------------------------------------------------------
# The kernel against a readable reference, path by path


def reference_rollouts(model, policy, beta, eps, episodes, cap, state, timeout_fails):
    """One run, written as the module docstring says: pick the generator, walk, multiply the
    probabilities of the realised slots under p and q, weight p / ((1 - eps) q + eps p)."""
    m = as_finite(model)
    p = nominal_prob(m)
    q = proposal(p, beta)
    q_cdf = np.cumsum(q, axis=-1)
    q_cdf[..., -1] = 1.0
    x = np.zeros(episodes)
    for i in range(episodes):
        cdf = m.cdf if rngmod.uniform(state) < eps else q_cdf
        s = m.start_states[0]
        if m.start_states.size > 1:
            u = rngmod.uniform(state)
            s = m.start_states[min(np.searchsorted(m.start_cdf, u, side="right"), m.start_states.size - 1)]
        p_path = q_path = 1.0
        event = timeout_fails
        for _ in range(cap):
            a = policy[s]
            u = rngmod.uniform(state)
            k = min(int(np.searchsorted(cdf[s, a][:-1], u, side="right")), cdf.shape[2] - 1)
            p_path *= p[s, a, k]
            q_path *= q[s, a, k]
            s = m.next_state[s, a, k]
            if m.kind[s] != CELL_SAFE:
                event = m.kind[s] != CELL_GOAL
                break
        if event:
            x[i] = p_path / ((1.0 - eps) * q_path + eps * p_path)
    return x


@pytest.mark.parametrize("timeout_fails", [False, True], ids=["fail", "fail-or-timeout"])
def test_the_kernel_weights_match_the_reference_path_by_path(timeout_fails):
    """A 6-state ruin with a start distribution and both actions in the policy, cap 8 (timeouts
    occur), seeds 0..3, 400 episodes each: every X equal to the reference's to 1e-12."""
    model = ruin_model(n=5, start=np.array([0, 0.3, 0.0, 0.7, 0.0, 0.0]))
    policy = np.array([0, 1, 0, 1, 0, 0])
    streams = _streams(4, 0)
    got = is_rollouts(model, np.repeat(policy[None], 4, 0), 0.6, 0.25, 400, 8, streams, timeout_fails)
    for r in range(4):
        want = reference_rollouts(model, policy, 0.6, 0.25, 400, 8, streams[r].copy(), timeout_fails)
        assert (want > 0).sum() > 50 and (want < 1).any()  # events happen, with weights != 1
        np.testing.assert_allclose(got.x[r], want, rtol=1e-12, atol=0)
    assert got.counts.sum() == 1600 and (got.counts[:, 2].sum() > 0)  # timeouts seen


def test_the_sure_bound_is_the_largest_weight_of_any_event_path():
    """Brute force over every slot sequence of a 5-state ruin (cap 7, both actions): the largest
    p / ((1 - eps) q + eps p) over event paths equals ``max_weight`` (to 1e-9 relative), and no
    sampled X exceeds it (seeds 0..7, 2,000 episodes each)."""
    model, policy, cap, beta, eps = ruin_model(n=4, start=2), np.array([0, 1, 0, 0, 0]), 7, 0.7, 0.1
    p, q = nominal_prob(model), proposal(nominal_prob(model), 0.7)
    for timeout_fails in (False, True):
        best = 0.0
        for slots in itertools.product(range(2), repeat=cap):
            s, pp, qq = model.start, 1.0, 1.0
            event = timeout_fails
            for k in slots:
                a = policy[s]
                pp, qq, s = pp * p[s, a, k], qq * q[s, a, k], model.next_state[s, a, k]
                if model.kind[s] != CELL_SAFE:
                    event = model.kind[s] != CELL_GOAL
                    break
            if event:  # (a path ending early is enumerated many times: same value)
                best = max(best, pp / ((1 - eps) * qq + eps * pp))
        bound = max_weight(model, policy, beta, eps, cap, timeout_fails)
        assert bound == pytest.approx(best, rel=1e-8)
        got = is_rollouts(
            model, np.repeat(policy[None], 8, 0), beta, eps, 2000, cap, _streams(8, 1), timeout_fails
        )
        assert 0 < got.x.max() <= bound


# --------------------------------------------------------------------------------------------
# Unbiased against the exact P_fail of the rare-event world


@pytest.mark.parametrize(
    ("cap", "timeout_fails"), [(CAP, False), (12, True)], ids=["fail", "fail-or-timeout"]
)
def test_the_estimate_is_unbiased_at_p_fail_1e_5(cap, timeout_fails):
    """Ruin world (exact 1.69e-5 within 100 steps; with cap 12 and timeouts counted, the exact
    P(fail or capped)), beta 0.99, eps 0.1, 64 runs x 5,000 episodes, seed 2: the mean of X within
    4 standard errors of the exact value (the standard error from the sample's own variance,
    relative ~0.5% here; plain MC at this n would see ~5 failures)."""
    model, policy = ruin_model(), np.zeros(11, dtype=np.int64)
    exact = _exact(model, policy, cap, timeout_fails)
    if not timeout_fails:
        assert exact == pytest.approx(ruin_p_fail(), rel=1e-6)
    got = is_rollouts(
        model, np.repeat(policy[None], 64, 0), BETA, EPS, 5000, cap, _streams(64, 2), timeout_fails
    )
    x = got.x.ravel()
    se = x.std() / math.sqrt(x.size)
    assert abs(x.mean() - exact) < 4 * se
    assert se < 0.02 * exact  # the test has power: a 10% bias would be caught


def test_cross_entropy_finds_a_beta_that_beats_the_start():
    """The pilot (4 rounds of 4 x 250 episodes, seed 0) moves beta from 0.9 upward and the tuned
    proposal's per-episode relative standard deviation (64 x 2,000 episodes, seed 3) is below the
    start's and far below plain Monte Carlo's sqrt((1 - p) / p) = 243."""
    model, policy = ruin_model(), np.zeros(11, dtype=np.int64)
    ce = cross_entropy(model, policy, EPS, 250, CAP, _streams(16, 0, 1).reshape(4, 4, 4))
    assert ce.beta > 0.95 and all(e > 0 for e in ce.events)

    def rel_sd(beta):
        x = is_rollouts(model, np.repeat(policy[None], 64, 0), beta, EPS, 2000, CAP, _streams(64, 3)).x
        return x.std() / x.mean()

    assert rel_sd(ce.beta) < rel_sd(0.9) < 243 / 10


# --------------------------------------------------------------------------------------------
# The betting confidence sequence


def reference_wealth(y, m, alpha, c=betting.C):
    """WSR's predictable plug-in bets on y in [0, 1], line by line: (first t of K- >= 1/alpha,
    first t of K+ >= 1/alpha), -1 if never."""
    level = math.log(1 / alpha)
    k_minus = k_plus = 0.0
    first = [-1, -1]
    mu_hats, total = [], 0.0
    for t, yt in enumerate(y, start=1):
        sigma2 = (0.25 + sum((yi - mi) ** 2 for yi, mi in zip(y[: t - 1], mu_hats, strict=True))) / t
        lam = math.sqrt(2 * level / (sigma2 * t * math.log(1 + t)))
        k_minus += math.log(1 - min(lam, c / (1 - m)) * (yt - m))
        k_plus += math.log(1 + min(lam, c / m) * (yt - m))
        for side, k in ((0, k_minus), (1, k_plus)):
            if first[side] < 0 and k >= level:
                first[side] = t - 1
        total += yt
        mu_hats.append((0.5 + total) / (t + 1))
    return first


def test_the_betting_kernel_matches_the_reference():
    """Bernoulli(0.3) and Beta(2, 5) data, n 300, seeds 0..5, m 0.2 and 0.4: the same crossings."""
    gen = np.random.default_rng(0)
    data = [gen.binomial(1, 0.3, 300).astype(float) for _ in range(3)] + [
        gen.beta(2, 5, 300) for _ in range(3)
    ]
    for y, m in itertools.product(data, (0.2, 0.4)):
        want = reference_wealth(list(y), m, ALPHA)
        assert betting.crossings(y, 1.0, m, ALPHA)[0].tolist() == want
    scaled = betting.crossings(np.stack(data) * 2e-4, 2e-4, 0.4 * 2e-4, ALPHA)  # X in [0, B]: X / B
    assert scaled.tolist() == betting.crossings(np.stack(data), 1.0, 0.4, ALPHA).tolist()


@pytest.mark.parametrize("p", [0.02, 0.3])
def test_the_betting_cs_covers_a_bernoulli_mean(p):
    """2,000 runs of 2,000 Bernoulli(p) draws, seed 4: the fraction of runs whose test of the
    true p ever rejects (at any of the 2,000 times) is <= alpha + 3 binomial SE, per side."""
    reps = 2000
    y = np.random.default_rng(4).binomial(1, p, (reps, 2000)).astype(float)
    first = betting.crossings(y, 1.0, p, ALPHA)
    for side in (0, 1):
        assert (first[:, side] >= 0).mean() <= _binomial_limit(ALPHA, reps)
    assert (betting.crossings(y, 1.0, p + 0.05, ALPHA)[:, 0] >= 0).mean() > 0.5  # and it has power


@pytest.fixture(scope="module")
def ruin_runs():
    """Ruin world, beta 0.99, eps 0.1: 1,000 runs x 3,000 episodes (seed 5) in one kernel call, the
    exact P_fail and the sure bound B (3.6e-4)."""
    model, policy, reps = ruin_model(), np.zeros(11, dtype=np.int64), 1000
    exact = _exact(model, policy, CAP)
    bound = max_weight(model, policy, BETA, EPS, CAP)
    x = is_rollouts(model, np.repeat(policy[None], reps, 0), BETA, EPS, 3000, CAP, _streams(reps, 5)).x
    return x, exact, bound


def test_the_is_cs_covers_the_exact_p_fail_at_every_time(ruin_runs):
    """``ruin_runs``: the fraction of the 1,000 runs in which either one-sided test rejects the exact
    P_fail at some time (of 3,000) is <= alpha + 3 SE per side; the bounds after 2,000 episodes of
    run 0 bracket it within 50%."""
    x, exact, bound = ruin_runs
    first = betting.crossings(x, bound, exact, ALPHA)
    for side in (0, 1):
        assert (first[:, side] >= 0).mean() <= _binomial_limit(ALPHA, len(x))
    lower, upper = betting.bounds(x[0, :2000], bound, ALPHA)
    assert 0.5 * exact < lower <= exact <= upper < 1.5 * exact


@pytest.mark.parametrize("factor", [1.5, 1.0, 1 / 1.5])
def test_the_is_wrong_verdict_rate_is_at_most_alpha(ruin_runs, factor):
    """delta = exact P_fail x 1.5 (certifying is right, refuting wrong), x 1 (both tests' nulls
    hold: each verdict has probability <= alpha) and / 1.5 (certifying wrong), on ``ruin_runs``
    (1,000 runs x 3,000 episodes), the betting verdict at delta on X / B. Each wrong-verdict rate
    is <= alpha + 3 binomial SE; where a right verdict exists, most runs reach it."""
    x, exact, bound = ruin_runs
    v = betting.verdict(x, bound, factor * exact, ALPHA)
    certified, refuted = (v.outcome == CERTIFIED).mean(), (v.outcome == REFUTED).mean()
    if factor >= 1.0:
        assert refuted <= _binomial_limit(ALPHA, len(x))
    if factor <= 1.0:
        assert certified <= _binomial_limit(ALPHA, len(x))
    if factor != 1.0:
        assert max(certified, refuted) > 0.5


# --------------------------------------------------------------------------------------------
# riskrl certify --method is


@pytest.fixture(scope="module")
def ruin_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("ruin")
    np.save(d / "careful.npy", np.zeros(11, dtype=np.int64))
    np.save(d / "stochastic.npy", np.full((11, 2), 0.5))
    return write_experiment(d / "ruin.yaml"), d / "careful.npy", d / "stochastic.npy"


@pytest.mark.parametrize(("delta", "verdict"), [(3e-5, "certified"), (1e-5, "refuted")])
def test_certify_is_decides_a_rare_failure_probability(tmp_path, ruin_files, delta, verdict):
    """P_fail 1.69e-5, alpha 0.05, seed 0, batches of 100: the right verdict within 2,000 episodes
    (plain MC would need ~300,000 to certify 3e-5 with no failure), the bounds bracket the exact
    value, --check reproduces the certificate."""
    exp, policy, _ = ruin_files
    s = CertifySettings(delta, max_episodes=2000, method="is")
    out, cert = certify(exp, policy, s, tmp_path / "c")
    assert cert["verdict"] == verdict and cert["episodes"] <= 2000
    assert cert["interval"]["lower"] <= ruin_p_fail() <= cert["interval"]["upper"]
    assert cert["method"]["beta"] > 0.95 and cert["method"]["bound"] < 1 / EPS
    assert cert["inputs"]["method"] == "is" and cert["method"]["pilot"]["episodes"] == 4000
    assert check(out / "certificate.json").reproduced


def test_certify_mc_records_no_method_inputs(tmp_path, ruin_files):
    """The default method's certificate.json keeps its inputs as before (no method keys)."""
    exp, policy, _ = ruin_files
    _, cert = certify(exp, policy, CertifySettings(0.5, max_episodes=200), tmp_path / "c")
    assert "method" not in cert["inputs"] and "is_eps" not in cert["inputs"]
    assert cert["method"]["name"] == "beta-binomial mixture CS"


@pytest.mark.parametrize(
    ("target", "which", "kw", "message"),
    [
        ("gym:tests.certify_env:certifytest/OneStep-v0", "callable", {}, "--method is: needs a riskrl world"),
        (ROOT / "experiments" / "quick-continuous.yaml", "callable", {}, "applies to tabular worlds"),
        (None, "stochastic", {}, "needs a deterministic policy table"),
        (None, "careful", {"timeout": "exclude"}, "--timeout exclude: --method is"),
        (None, "careful", {"is_eps": 0.0}, "--is-eps 0.0: must be in (0, 1]"),
        (None, "careful", {"method": "nope"}, "--method nope: choose one of mc, is"),
    ],
)
def test_certify_is_refuses_what_it_cannot_do(tmp_path, ruin_files, target, which, kw, message):
    exp, careful, stochastic = ruin_files
    policy = {"careful": careful, "stochastic": stochastic, "callable": "tests.test_importance:no_policy"}
    kw = {"method": "is"} | kw
    with pytest.raises(BadInput, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        certify(target or exp, policy[which], CertifySettings(3e-5, **kw), tmp_path / "c")
    assert not (tmp_path / "c").exists()


def no_policy(obs):  # a callable policy for the continuous world's refusal
    return np.zeros(len(obs), dtype=np.int64)


def test_certify_is_episodes_csv_sums_are_the_estimate(tmp_path, ruin_files):
    """episodes.csv's is_sum over the batches, divided by the episodes, is the recorded estimate."""
    exp, policy, _ = ruin_files
    out, cert = certify(exp, policy, CertifySettings(3e-5, max_episodes=2000, method="is"), tmp_path / "c")
    import pandas as pd

    rows = pd.read_csv(out / "episodes.csv")
    assert rows["episodes"].sum() == cert["episodes"] == len(rows) * 100
    assert rows["is_sum"].sum() / cert["episodes"] == pytest.approx(cert["method"]["estimate"], rel=1e-12)
    assert (rows["is_max"] <= cert["method"]["bound"]).all()
    assert json.loads((out / "certificate.json").read_text())["verdict"] == cert["verdict"]


def test_batch_j_is_stream_j_and_the_verdict_falls_in_the_last_batch(tmp_path, ruin_files):
    """Each batch's is_sum is the kernel's on stream j of the certifying part (beta, eps from the
    certificate), and the betting verdict on those episodes is reached inside the last batch
    recorded (the loop neither stops early nor keeps batches after the deciding one)."""
    from riskrl.pipelines import certify_is

    exp, policy, _ = ruin_files
    s = CertifySettings(3e-5, max_episodes=5000, batch=50, seed=3, method="is")
    out, cert = certify(exp, policy, s, tmp_path / "c")
    import pandas as pd

    rows = pd.read_csv(out / "episodes.csv")
    ids = np.arange(cert["batches"])
    streams = rngmod.stream_states(3, ids, rngmod.PHASE_MC, (certify_is.IS_PART, certify_is.CERTIFY_PART))
    runs = np.zeros((len(ids), 11), dtype=np.int64)
    x = is_rollouts(ruin_model(), runs, cert["method"]["beta"], EPS, 50, CAP, streams, True).x
    np.testing.assert_allclose(rows["is_sum"], x.sum(axis=1), rtol=1e-12)
    v = betting.verdict(x.ravel(), cert["method"]["bound"], 3e-5, ALPHA)
    assert cert["verdict"] == "certified" and int(v.outcome[0]) == CERTIFIED
    assert int(v.index[0]) // 50 == cert["batches"] - 1 and cert["batches"] >= 2


# --------------------------------------------------------------------------------------------
# The continuous world: Gaussian noise scaled by kappa


def _corridor(tmp_path, noise, goal_x=0.85):
    from riskrl.base.config import load_experiment
    from riskrl.worlds import world_of
    from tests.rare_world import corridor_weights, write_corridor

    world = world_of(load_experiment(write_corridor(tmp_path / "corridor.yaml", noise, goal_x)))
    return world.model, world.spec, corridor_weights(world.spec.n_features)


def test_continuous_weights_average_to_one(tmp_path):
    """With a cap of 2 steps and the goal at x >= 0.95 no episode reaches it, so every episode is
    the event (a failure or, counted, a timeout) and X = L for all: E[L] = 1 exactly under the
    mixture. kappa 1.8, eps 0.1, 8 runs x 20,000 episodes, seed 7: the mean within 4 standard
    errors of 1."""
    from riskrl.algorithms.importance import continuous_rollouts

    model, spec, w = _corridor(tmp_path, 0.05, 0.95)
    got = continuous_rollouts(
        model, spec, np.repeat(w[None], 8, 0), 1.8, EPS, 20_000, 2, _streams(8, 7), True
    )
    assert got.counts[:, 0].sum() == 0 and (got.x > 0).all()  # no goal; every episode counted
    x = got.x.ravel()
    assert abs(x.mean() - 1.0) < 4 * x.std() / math.sqrt(x.size)
    assert x.std() > 0.05  # the weights do vary: the test has something to check


def test_continuous_estimate_matches_a_long_monte_carlo_run(tmp_path):
    """Corridor with noise 0.02 (P_fail ~1.35e-2), the always-East policy: CE-tuned kappa (4 x 4 x
    500 pilot episodes, seed 8), IS 8 x 20,000 episodes (seed 9) against plain Monte Carlo
    8 x 100,000 (seed 10): the difference within 4 standard errors of the difference."""
    from riskrl.algorithms.common import RewardSpec
    from riskrl.algorithms.importance import continuous_rollouts, cross_entropy_kappa
    from riskrl.algorithms.mc import mc_continuous

    model, spec, w = _corridor(tmp_path, 0.02)
    ce = cross_entropy_kappa(model, spec, w, EPS, 500, CAP, _streams(16, 8).reshape(4, 4, 4))
    assert ce.beta > 1.0 and all(e > 0 for e in ce.events)
    x = continuous_rollouts(
        model, spec, np.repeat(w[None], 8, 0), ce.beta, EPS, 20_000, CAP, _streams(8, 9)
    ).x.ravel()
    rewards = RewardSpec(1.0, 5.0)
    mc = mc_continuous(model, spec, np.repeat(w[None], 8, 0), rewards, 100_000, CAP, _streams(8, 10))
    n = mc.counts.sum()
    p_mc = mc.counts[:, 1].sum() / n
    se = math.sqrt(x.var() / x.size + p_mc * (1 - p_mc) / n)
    assert 0.005 < p_mc < 0.03
    assert abs(x.mean() - p_mc) < 4 * se


def test_the_kernels_do_not_depend_on_the_thread_count():
    """Seeds 0..5 on 1 thread and on all: the same X and CE statistics, bit for bit."""
    import numba

    model, policy = ruin_model(), np.zeros((6, 11), dtype=np.int64)
    results, before = [], numba.get_num_threads()
    for threads in (1, numba.config.NUMBA_NUM_THREADS):
        numba.set_num_threads(threads)
        try:
            results.append(is_rollouts(model, policy, BETA, EPS, 500, CAP, _streams(6, 0), True, True))
        finally:
            numba.set_num_threads(before)
    np.testing.assert_array_equal(results[0].x, results[1].x)
    np.testing.assert_array_equal(results[0].slots, results[1].slots)


def test_the_cli_runs_method_is_and_refuses_bad_options(tmp_path, ruin_files):
    """Real processes: exit 0 and --is-eps recorded for a certified run; exit 2 and one line for
    --is-eps 2 (nothing written)."""
    import subprocess
    import sys

    exp, policy, _ = ruin_files

    def run(*args):
        cmd = [
            sys.executable,
            "-m",
            "riskrl",
            "-q",
            "certify",
            exp,
            policy,
            "--delta",
            "3e-5",
            "--method",
            "is",
        ]
        return subprocess.run([*map(str, cmd), *map(str, args)], capture_output=True, text=True, timeout=300)

    res = run("--is-eps", "0.2", "--out", tmp_path / "ok")
    assert res.returncode == 0, res.stderr
    cert = json.loads((tmp_path / "ok" / "certificate.json").read_text())
    assert cert["method"]["is_eps"] == 0.2 == cert["inputs"]["is_eps"]
    res = run("--is-eps", "2", "--out", tmp_path / "bad")
    errors = [line for line in res.stderr.splitlines() if line.startswith("riskrl: error:")]
    assert res.returncode == 2 and len(errors) == 1 and "--is-eps 2.0" in errors[0]
    assert "Traceback" not in res.stderr and not (tmp_path / "bad").exists()


def test_the_timeout_rule_sets_the_event(tmp_path, ruin_files):
    """Cap 6 (``--set risk.max_steps=6``): 41% of episodes are capped. Under --timeout fail the
    estimate is P(fail or capped) (0.41), under ok P(fail within 6 steps) (1e-5). delta = the exact
    value (both nulls hold: the run goes to its budget of 20,000 episodes unless a wrong verdict,
    probability <= 2 alpha, stops it; seed 0 runs to the budget); each estimate within 20% (over 5
    standard errors at this n) of the exact value."""
    exp, policy, _ = ruin_files
    fail, _, running, _ = evaluate_policy_horizon(ruin_model(), np.zeros(11, dtype=np.int64), 6)
    assert running > 0.1 and fail < 1e-4
    for timeout, want in (("fail", fail + running), ("ok", fail)):
        s = CertifySettings(
            want,
            max_episodes=20_000,
            batch=1000,
            timeout=timeout,
            overrides=["risk.max_steps=6"],
            method="is",
        )
        _, cert = certify(exp, policy, s, tmp_path / timeout)
        assert cert["episodes"] == 20_000 and cert["verdict"] == "undecided"
        assert cert["method"]["estimate"] == pytest.approx(want, rel=0.2)
