"""`riskrl certify`: verdicts on envs and worlds with a known P_fail, the error rate of the
sequential procedure by repetition, its batching, --check, and every bad input.

The Gymnasium env is ``tests/certify_env.py`` (one step, P_fail = p_fail[action]); the riskrl
world is experiments/quick-grid.yaml with exact optimal policies (value iteration) whose exact
P_fail the absorbing chain gives. A verdict of a seeded run is deterministic; that it is the
right one had probability >= 1 - alpha - P(undecided) before the seed was chosen.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riskrl.base.config import load_experiment
from riskrl.base.confseq import CERTIFIED, REFUTED, UNDECIDED
from riskrl.base.errors import BadInput
from riskrl.base.stats import clopper_pearson_upper
from riskrl.exact.breakpoints import optimal_policy
from riskrl.pipelines.certify import CertifySettings, certify, check, decide, sequential
from riskrl.pipelines.certify_targets import Batches, Target
from riskrl.pipelines.evaluate import evaluate
from riskrl.worlds import world_of
from riskrl.worlds.foreign import Selection
from tests.conftest import ROOT
from tests.faults.helpers import inproc

gym = pytest.importorskip("gymnasium")

QUICK = ROOT / "experiments" / "quick-grid.yaml"
ENV = "gym:tests.certify_env:certifytest/OneStep-v0"
SAFETY_ENV = "gym:tests.certify_env:certifytest/OneStepSafety-v0"
NO_COST_ENV = "gym:tests.certify_env:certifytest/NoCost-v0"
SAFE, RISKY = "tests.certify_env:action_0", "tests.certify_env:action_1"  # P_fail 0.05 and 0.15
DELTA = 0.1


def riskrl(*args, cwd=ROOT, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "riskrl", "-q", *map(str, args)],
        cwd=cwd, capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip


def errors(res) -> list[str]:
    return [line for line in res.stderr.splitlines() if line.startswith("riskrl: error:")]


def read_out(out: Path) -> tuple[dict, pd.DataFrame]:
    return json.loads((out / "certificate.json").read_text()), pd.read_csv(out / "episodes.csv")


# --------------------------------------------------------------------------------------------
# A Gymnasium env with a known P_fail, through real processes


@pytest.mark.parametrize("env_id", [ENV, SAFETY_ENV], ids=["info-cost", "safety-6-tuple"])
@pytest.mark.parametrize(("policy", "verdict", "code"), [(SAFE, "certified", 0), (RISKY, "refuted", 3)])
def test_a_gym_env_is_certified_or_refuted_by_its_p_fail(tmp_path, env_id, policy, verdict, code):
    """p = delta -/+ 0.05 (0.05 / 0.15, delta 0.1), alpha 0.05, seed 3, budget 20,000 episodes in
    batches of 50: the expected verdict (each wrong one has probability <= 0.05; undecided at this
    margin by 20,000 episodes is rarer still). The 6-tuple wrapper gives the same counts."""
    out = tmp_path / "c"
    kwargs = '{"p_fail": [0.05, 0.15]}'
    res = riskrl(
        "certify", env_id, policy, "--delta", DELTA, "--seed", 3, "--batch", 50,
        "--max-episodes", 20_000, "--env-kwargs", kwargs, "--out", out,
    )  # fmt: skip
    assert res.returncode == code, res.stderr
    cert, rows = read_out(out)
    assert cert["verdict"] == verdict
    assert (cert["interval"]["upper"] < DELTA) == (verdict == "certified")
    assert (cert["interval"]["lower"] > DELTA) == (verdict == "refuted")
    assert len(rows) == cert["episodes"] == cert["episodes_run"] == 50 * cert["batches"]
    assert (rows["outcome"] == "fail").sum() == cert["failures"] == (rows["cost"] > 0).sum()
    assert (rows["length"] == 1).all() and (
        rows["return"] == (rows["outcome"] == "ok")
    ).all()  # one step, reward 1 if safe
    assert cert["target"]["env_kwargs"] == {"p_fail": [0.05, 0.15]}
    assert cert["versions"]["gymnasium"] == gym.__version__
    assert cert["policy"]["sha256"] and cert["target"]["entry_point_sha256"]
    if env_id == SAFETY_ENV:  # the same episodes as the plain env: same seeds, same draws
        plain = certify(ENV, policy, _settings(seed=3, batch=50, max_episodes=20_000), tmp_path / "p")[1]
        assert {k: plain[k] for k in ("episodes", "failures")} == {
            k: cert[k] for k in ("episodes", "failures")
        }


def _settings(**kw) -> CertifySettings:
    return CertifySettings(**({"delta": DELTA} | kw))


def test_failure_key_names_another_signal_and_a_missing_one_is_refused(tmp_path):
    """info["crashed"] is True exactly when the cost is 1: the same counts. An env without the
    signal is refused (it would certify anything), nothing written."""
    by_cost = certify(ENV, SAFE, _settings(), tmp_path / "a")[1]
    crashed = certify(ENV, SAFE, _settings(failure_key="crashed"), tmp_path / "b")[1]
    assert (crashed["failures"], crashed["episodes"]) == (by_cost["failures"], by_cost["episodes"])
    with pytest.raises(BadInput, match="info has no 'cost'.*--failure-key"):
        certify(NO_COST_ENV, SAFE, _settings(), tmp_path / "c")
    with pytest.raises(BadInput, match="no 'crashed'"):
        certify(NO_COST_ENV, SAFE, _settings(failure_key="crashed"), tmp_path / "d")
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


def test_truncated_episodes_count_as_failures_are_excluded_or_count_as_successes(tmp_path):
    """p_fail 0.02, truncation 0.3 of the rest: P(fail or truncated) = 0.314 (refuted at 0.1 with
    --timeout fail); P(fail | not truncated) = 0.02 / 0.706 = 0.028 (certified with exclude);
    P(fail) = 0.02 (certified with ok). Seed 0; the runs must see timeouts (else they test nothing)."""
    kwargs = {"p_fail": [0.02, 0.5], "p_truncate": 0.3}
    fail = certify(ENV, SAFE, _settings(env_kwargs=kwargs, timeout="fail"), tmp_path / "f")[1]
    excl = certify(ENV, SAFE, _settings(env_kwargs=kwargs, timeout="exclude"), tmp_path / "e")[1]
    ok = certify(ENV, SAFE, _settings(env_kwargs=kwargs, timeout="ok"), tmp_path / "o")[1]
    assert fail["verdict"] == "refuted" and excl["verdict"] == "certified" == ok["verdict"]
    assert ok["timeouts"] > 0 and ok["episodes"] == ok["episodes_run"]
    rows = pd.read_csv(tmp_path / "o" / "episodes.csv")
    assert ok["failures"] == (rows["outcome"] == "fail").sum() and ok["episodes"] == len(rows)
    assert fail["timeouts"] > 0 and excl["timeouts"] > 0
    rows = pd.read_csv(tmp_path / "e" / "episodes.csv")
    assert excl["episodes"] == excl["episodes_run"] - excl["timeouts"] == (rows["outcome"] != "timeout").sum()
    assert excl["failures"] == (rows["outcome"] == "fail").sum()
    rows = pd.read_csv(tmp_path / "f" / "episodes.csv")
    assert fail["failures"] == (rows["outcome"] != "ok").sum() and fail["episodes"] == len(rows)
    # The timeouts are the truncated episodes: their rate is 0.98 x 0.3 = 0.294, within 4
    # binomial s.e. (terminated episodes called timeouts would give 0.686).
    for c in (fail, excl):
        n = c["episodes_run"]
        assert abs(c["timeouts"] / n - 0.294) < 4 * np.sqrt(0.294 * 0.706 / n), (c["timeouts"], n)


def test_episode_e_is_the_same_whatever_the_batch_size(tmp_path):
    """Episode e is reset with its own seed: batches of 100 or 37 give the same rows."""
    a = certify(ENV, SAFE, _settings(batch=100), tmp_path / "a")[1]
    certify(ENV, SAFE, _settings(batch=37), tmp_path / "b")
    ra, rb = (pd.read_csv(tmp_path / d / "episodes.csv") for d in "ab")
    n = min(len(ra), len(rb))
    cols = ["episode", "seed", "return", "cost", "length", "outcome"]
    pd.testing.assert_frame_equal(ra[cols].iloc[:n], rb[cols].iloc[:n])
    again = certify(ENV, SAFE, _settings(batch=100), tmp_path / "c")[1]
    assert again["episodes"] == a["episodes"] and again["failures"] == a["failures"]
    assert (tmp_path / "a" / "episodes.csv").read_bytes() == (tmp_path / "c" / "episodes.csv").read_bytes()


# --------------------------------------------------------------------------------------------
# A riskrl world with an exact P_fail


@pytest.fixture(scope="module")
def quick_policies(tmp_path_factory):
    """Exact optimal policies of the quick grid at eta 15 and 50 as .npy files, with their exact
    P(fail or timeout within risk.max_steps) from the absorbing chain."""
    exp = load_experiment(QUICK)
    world = world_of(exp)
    d = tmp_path_factory.mktemp("policies")
    out = {}
    for eta in (15.0, 50.0):
        policy, _ = optimal_policy(world.model, exp.rewards.step_cost, exp.rewards.goal_reward, eta)
        path = d / f"optimal-{eta:g}.npy"
        np.save(path, policy.astype(np.int64))
        ex = world.exact_values(policy[None].astype(np.int64))
        out[eta] = (path, float(ex["p_fail_exact"][0] + ex["p_timeout_exact"][0]))
    return out


@pytest.mark.parametrize("eta", [15.0, 50.0])
@pytest.mark.parametrize("margin", [0.05, -0.05])
def test_a_riskrl_world_is_certified_or_refuted_by_its_exact_p_fail(tmp_path, quick_policies, eta, margin):
    """delta = exact P_fail + margin (0.4608 / 0.3366 +- 0.05), alpha 0.05, seed 0, batches of
    100, budget 100,000: certified above, refuted below."""
    path, p_exact = quick_policies[eta]
    assert 0.3 < p_exact < 0.5  # the policies the test means (eta 15: W route, 50: E route)
    cert = certify(QUICK, str(path), _settings(delta=p_exact + margin), tmp_path / "c")[1]
    assert cert["verdict"] == ("certified" if margin > 0 else "refuted")
    assert cert["interval"]["lower"] <= p_exact <= cert["interval"]["upper"]
    rows = pd.read_csv(tmp_path / "c" / "episodes.csv")
    assert len(rows) == cert["batches"] and rows["episodes"].sum() == cert["episodes"]
    assert rows["fail"].sum() + rows["timeout"].sum() == cert["failures"]


def test_the_cli_exit_codes_on_a_riskrl_world(tmp_path, quick_policies):
    """A real process: refuted is exit code 3, certified 0 (delta = exact -/+ 0.05 at eta 15)."""
    path, p_exact = quick_policies[15.0]
    res = riskrl("certify", QUICK, path, "--delta", round(p_exact - 0.05, 4), "--out", tmp_path / "r")
    assert (
        res.returncode == 3
        and json.loads((tmp_path / "r" / "certificate.json").read_text())["verdict"] == "refuted"
    )
    res = riskrl("certify", QUICK, path, "--delta", round(p_exact + 0.05, 4), "--out", tmp_path / "c")
    assert res.returncode == 0, res.stderr
    assert "certified: P_fail <=" in res.stderr


@pytest.mark.parametrize("kind", ["deterministic", "stochastic"])
def test_batch_j_is_evaluates_monte_carlo_of_seed_j(tmp_path, quick_policies, kind):
    """certify's batch j (B episodes, --seed S) = `riskrl evaluate --seed j` with train.seed = S
    and risk.mc_episodes = B: the same kernel and streams, counts equal."""
    path, _ = quick_policies[15.0]
    if kind == "stochastic":  # a randomised policy: half the optimal action, half action 0
        actions = np.load(path)
        probs = 0.5 * np.eye(4)[actions] + 0.5 * np.eye(4)[np.zeros_like(actions)]
        path = tmp_path / "mix.npy"
        np.save(path, probs)
    _, est = evaluate(QUICK, str(path), "mc", tmp_path / "est", ["risk.mc_episodes=20000"])
    delta = round(float(est["p_fail_mc"].iloc[0]), 2)  # within ~0.01 of P_fail: 1,500 episodes decide nothing
    s = _settings(delta=delta, seed=7, batch=300, max_episodes=1500)
    cert = certify(QUICK, str(path), s, tmp_path / "c")[1]
    assert cert["policy"]["kind"] == kind and cert["batches"] == 5
    rows = pd.read_csv(tmp_path / "c" / "episodes.csv")
    for j in (0, 4):
        sets = ["train.seed=7", "risk.mc_episodes=300"]
        _, ev = evaluate(QUICK, str(path), "mc", tmp_path / f"e{j}", sets, Selection(seed=j))
        assert round(ev["p_fail_mc"].iloc[0] * 300) == rows["fail"].iloc[j]
        assert round(ev["p_timeout_mc"].iloc[0] * 300) == rows["timeout"].iloc[j]


def test_a_continuous_callable_goes_through_the_worlds_evaluation(tmp_path):
    """A continuous world's module:function policy: batch j is evaluate's Monte Carlo of seed j."""
    exp = ROOT / "experiments" / "quick-continuous.yaml"
    s = _settings(delta=0.999, seed=2, batch=40, max_episodes=80)
    cert = certify(exp, "tests.certify_env:continuous_west", s, tmp_path / "c")[1]
    assert cert["policy"]["kind"] == "callable" and cert["policy"]["sha256"]
    rows = pd.read_csv(tmp_path / "c" / "episodes.csv")
    sets = ["train.seed=2", "risk.mc_episodes=40"]
    _, ev = evaluate(exp, "tests.certify_env:continuous_west", "mc", tmp_path / "e", sets, Selection(seed=1))
    assert round(ev["p_fail_mc"].iloc[0] * 40) == rows["fail"].iloc[1]


# --------------------------------------------------------------------------------------------
# The sequential procedure: error rate by repetition, batching


def _wrong_rate(decider, p: float, reps: int, batches: int, batch: int, seed: int) -> tuple[float, float]:
    """(wrong-verdict rate, undecided rate) of ``decider`` on ``reps`` seeded Bernoulli(p) streams
    of batches x batch episodes (certified is wrong for p > delta, refuted for p <= delta)."""
    rng = np.random.default_rng(seed)
    failures = (rng.random((reps, batches * batch)) < p).reshape(reps, batches, batch).sum(axis=2)
    outcome = decider(failures, np.full(batches, batch))
    wrong = REFUTED if p <= DELTA else CERTIFIED
    return float(np.mean(outcome == wrong)), float(np.mean(outcome == UNDECIDED))


def _certify_decider(failures, sizes):
    return decide(failures, sizes, DELTA, 0.05, bounds=False).outcome


def _bound(alpha: float, reps: int) -> float:
    return alpha + 3.0 * np.sqrt(alpha * (1 - alpha) / reps)


@pytest.mark.parametrize("p", [0.09, DELTA, 0.11])
def test_the_wrong_verdict_rate_is_at_most_alpha(p):
    """1,000 seeded repetitions (seed 20) of 20,000 Bernoulli(p) episodes in 200 batches of 100,
    delta 0.1, alpha 0.05, through ``decide`` (the pipeline's): wrong-verdict rate <= alpha + 3
    binomial s.e. = 0.0707. At p = delta -/+ 0.01 most runs decide (the median run needs ~6,000
    episodes), so the test sees verdicts, not only undecided runs."""
    wrong, undecided = _wrong_rate(_certify_decider, p, reps=1000, batches=200, batch=100, seed=20)
    assert wrong <= _bound(0.05, 1000), (p, wrong)
    if p != DELTA:
        assert undecided < 0.2  # the runs reached verdicts


@pytest.mark.slow
@pytest.mark.parametrize("p", [0.09, DELTA, 0.11])
def test_the_wrong_verdict_rate_is_at_most_alpha_heavy(p):
    """2,000 repetitions (seed 21) of 50,000 episodes in 500 batches of 100: bound 0.0646 (4,000
    measured 0.0013 / 0.024 / 0.0018 at p = 0.09 / 0.10 / 0.11; halved to keep the suite short)."""
    wrong, _ = _wrong_rate(_certify_decider, p, reps=2000, batches=500, batch=100, seed=21)
    assert wrong <= _bound(0.05, 2000), (p, wrong)


def test_the_repetition_check_catches_peeking_at_a_fixed_n_interval():
    """The harness above has power: a fixed-n Clopper-Pearson test looked at after every batch
    (the classic mistake) refutes p = delta in ~30% of the same 1,000 runs (seed 20)."""

    def peeking(failures, sizes):
        n, k = np.cumsum(sizes), np.cumsum(failures, axis=1)
        low = 1.0 - clopper_pearson_upper(n - k, n, 0.95)
        refuted = (low > DELTA).any(axis=1)
        return np.where(refuted, REFUTED, UNDECIDED)

    wrong, _ = _wrong_rate(peeking, DELTA, reps=1000, batches=200, batch=100, seed=20)
    assert wrong > 3 * _bound(0.05, 1000)


class _Bernoulli(Target):
    """A target of Bernoulli(p) episodes; batch j from its own seeded generator (so its counts do
    not depend on how batches are grouped), a timeout per episode with probability ``p_timeout``."""

    name = "bernoulli"

    def __init__(self, p: float, seed: int, ahead: int, p_timeout: float = 0.0):
        self.p, self.seed, self.ahead, self.p_timeout = p, seed, ahead, p_timeout
        self.recorded_target = self.recorded_policy = "bernoulli"

    def counts(self, j: int, size: int) -> tuple[int, int]:
        rng = np.random.default_rng([self.seed, j])
        u = rng.random(size)
        fail = u < self.p
        timeout = ~fail & (rng.random(size) < self.p_timeout)
        return int(fail.sum()), int(timeout.sum())

    def batches(self, first, sizes, batch):
        c = np.array([self.counts(first + i, int(s)) for i, s in enumerate(sizes)], dtype=np.int64)
        rows = {"batch": first + np.arange(len(sizes))}
        return Batches(first, np.asarray(sizes, dtype=np.int64), c[:, 0], c[:, 1], rows)

    def summary(self):
        return "bernoulli"

    def describe(self):
        return {}

    def describe_policy(self):
        return {}


@pytest.mark.parametrize("timeout", ["fail", "exclude"])
def test_the_loop_stops_where_decide_on_all_batches_does(timeout):
    """``sequential`` (rounds of 1, 2, 4, ... batches, the counts so far as one leading batch)
    against ``decide`` on all batches at once: the same verdict, episodes and batches, for 30
    seeded runs (seeds 0..9 x p in {0.05, 0.1, 0.15}) with rounds of at most 1 or 64 batches,
    batches of 20, budget 1,000, 5% timeouts (the exclude runs see batches that count fewer)."""
    s = _settings(batch=20, max_episodes=1000, timeout=timeout)
    seen = set()
    for seed in range(10):
        for p in (0.05, 0.1, 0.15):
            results = []
            for ahead in (1, 64):
                tgt = _Bernoulli(p, seed, ahead, p_timeout=0.05)
                res = sequential(tgt, s)
                results.append((res.verdict, res.episodes, res.failures, res.batches))
            c = np.array([tgt.counts(j, 20) for j in range(50)])
            sizes = 20 - c[:, 1] if timeout == "exclude" else np.full(50, 20)
            fails = c[:, 0] if timeout == "exclude" else c[:, 0] + c[:, 1]
            v = decide(fails, sizes, DELTA, 0.05)
            b = int(v.batches)
            want = (
                ("undecided", "certified", "refuted")[int(v.outcome)],
                int(sizes[:b].sum()),
                int(fails[:b].sum()),
                b,
            )
            assert results[0] == results[1] == want, (seed, p)
            seen.add(want[0])
    assert seen == {"certified", "refuted", "undecided"}  # every way out of the loop was taken


def test_decide_skips_batches_that_counted_nothing():
    """Empty batches (every episode excluded) are no check point; the batch count still counts them."""
    failures, sizes = np.array([0, 0, 0, 0]), np.array([0, 40, 0, 60])
    v = decide(failures, sizes, 0.1, 0.05)
    w = decide(np.array([0, 0]), np.array([40, 60]), 0.1, 0.05)
    assert (int(v.outcome), int(v.episodes)) == (int(w.outcome), int(w.episodes))
    assert int(v.batches) == {1: 2, 2: 4}[int(w.batches)]
    none = decide(np.zeros(3, dtype=int), np.zeros(3, dtype=int), 0.1, 0.05)
    assert int(none.outcome) == UNDECIDED and (float(none.lower), float(none.upper)) == (0.0, 1.0)


# --------------------------------------------------------------------------------------------
# --check


def test_check_reproduces_and_notices_a_change(tmp_path, quick_policies):
    """--check re-runs the recorded inputs: exit 0; an edited count or an edited policy file: 1."""
    path, p_exact = quick_policies[50.0]
    policy = tmp_path / "policy.npy"
    policy.write_bytes(path.read_bytes())
    certify(QUICK, str(policy), _settings(delta=round(p_exact + 0.05, 4)), tmp_path / "w")
    certify(ENV, RISKY, _settings(), tmp_path / "g")
    for d in ("w", "g"):
        res = inproc("certify", "--check", tmp_path / d / "certificate.json")
        assert res.returncode == 0, res.stderr
        assert "check: reproduces" in res.stderr
    cert = json.loads((tmp_path / "g" / "certificate.json").read_text())
    cert["failures"] += 1
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(cert))
    res = inproc("certify", "--check", edited)
    assert res.returncode == 1 and "does NOT reproduce" in res.stderr and "failures" in res.stderr
    np.save(policy, np.zeros_like(np.load(policy)))  # another policy under the same name
    res = inproc("certify", "--check", tmp_path / "w" / "certificate.json")
    assert res.returncode == 1 and "changed since" in res.stderr
    assert check(tmp_path / "g" / "certificate.json").reproduced


# --------------------------------------------------------------------------------------------
# Bad input: one line, exit 2, nothing written


BAD = [
    (["gym:tests.certify_env:certifytest/Nope-v0", SAFE, "--delta", "0.1"], "target gym:"),
    (["experiments/nope.yaml", SAFE, "--delta", "0.1"], "nope.yaml: no such experiment file"),
    ([ENV, "tests.certify_env:nope", "--delta", "0.1"], "has no function nope"),
    (
        [ENV, "tests.certify_env:raises", "--delta", "0.1"],
        "policy tests.certify_env:raises: raised RuntimeError",
    ),
    ([ENV, "tests.certify_env:wrong_count", "--delta", "0.1"], "expected"),
    ([ENV, "policy.csv", "--delta", "0.1"], "policy policy.csv: no such file"),
    ([ENV, SAFE, "--delta", "1.5"], "--delta 1.5: must be a probability"),
    ([ENV, SAFE, "--delta", "0"], "--delta 0.0: must be a probability"),
    ([ENV, SAFE], "--delta: required"),
    ([ENV, SAFE, "--delta", "0.1", "--alpha", "1"], "--alpha 1.0"),
    ([ENV, SAFE, "--delta", "0.1", "--batch", "0"], "--batch 0"),
    ([ENV, SAFE, "--delta", "0.1", "--timeout", "ignore"], "--timeout ignore"),
    ([ENV, SAFE, "--delta", "0.1", "--env-kwargs", "[1]"], "--env-kwargs: a JSON object"),
    ([ENV, SAFE, "--delta", "0.1", "--env-kwargs", '{"nope": 1}'], "gymnasium.make failed"),
    ([ENV, SAFE, "--delta", "0.1", "--select", "eta=15"], "--select: applies to riskrl worlds"),
    ([str(QUICK), SAFE, "--delta", "0.1"], "policy tests.certify_env:action_0: no such file"),
    ([str(QUICK), "{npy}", "--delta", "0.1", "--env-kwargs", '{"a": 1}'], "--env-kwargs: applies to gym"),
    ([str(QUICK), "{npy}", "--delta", "0.1", "--select", "colour=1"], "--select colour=1"),
    (["--check", "{nojson}"], "not a readable certificate.json"),
    (["--check", "{nokey}"], "not a certificate written by riskrl certify"),
    (["--check", "nope.json"], "nope.json: no such file"),
    (["--check", "{nokey}", ENV], "--check: give only the certificate"),
]


@pytest.mark.parametrize(("args", "message"), BAD, ids=[m for _, m in BAD])
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, quick_policies, args, message):
    (tmp_path / "nojson.json").write_text("{not json")
    (tmp_path / "nokey.json").write_text(json.dumps({"verdict": "certified"}))
    subs = {"{npy}": str(quick_policies[15.0][0]), "{nojson}": str(tmp_path / "nojson.json")}
    subs["{nokey}"] = str(tmp_path / "nokey.json")
    args = [subs.get(a, a) for a in args]
    out = tmp_path / "out"
    res = inproc("certify", *args, *([] if "--check" in args else ["--out", out]))
    assert res.returncode == 2, res.stderr
    lines = errors(res)
    assert len(lines) == 1 and message in lines[0], res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists() and not [p for p in tmp_path.iterdir() if ".partial" in p.name]


def test_bad_input_in_a_real_process(tmp_path):
    """The same in a process of its own: a policy raising mid-run, one line, exit 2, no traceback."""
    res = riskrl("certify", ENV, "tests.certify_env:raises", "--delta", 0.1, "--out", tmp_path / "o")
    assert res.returncode == 2 and len(errors(res)) == 1 and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists() and list(tmp_path.iterdir()) == []


def test_riskrl_worlds_certify_without_gymnasium(tmp_path, quick_policies):
    """gymnasium is an optional extra: with it unimportable, a riskrl world certifies and a gym:
    target is one line naming the extra."""
    path, p_exact = quick_policies[15.0]
    code = (
        "import sys; sys.modules['gymnasium'] = None; from riskrl.cli import entry; "
        "sys.argv = ['riskrl', '-q', 'certify'] + sys.argv[1:]; sys.exit(entry())"
    )
    run = lambda *a: subprocess.run(  # noqa: E731
        [sys.executable, "-c", code, *map(str, a)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    res = run(QUICK, path, "--delta", round(p_exact + 0.05, 4), "--out", tmp_path / "w")
    assert res.returncode == 0, res.stderr
    res = run(ENV, SAFE, "--delta", 0.1, "--out", tmp_path / "g")
    assert res.returncode == 2 and "needs gymnasium" in errors(res)[0]


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_during_the_rollouts_leaves_nothing(tmp_path, sig, code):
    """A run that cannot decide soon (p = delta exactly, budget 10 million episodes) is stopped
    once it is rolling out: exit 130 / 143, one line, no output directory, no staging left."""
    out = tmp_path / "o"
    proc = subprocess.Popen(
        [sys.executable, "-m", "riskrl", "-q", "certify", ENV, SAFE, "--delta", "0.05",
         "--max-episodes", "10000000", "--batch", "1000", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    first = proc.stderr.readline()  # printed just before the first batch
    assert first.startswith("riskrl: certify:"), first
    time.sleep(0.5)
    proc.send_signal(sig)
    _, rest = proc.communicate(timeout=60)
    assert proc.returncode == code, rest
    assert len(errors(subprocess.CompletedProcess([], code, "", rest))) == 1 and "Traceback" not in rest
    assert list(tmp_path.iterdir()) == []


def test_force_replaces_only_what_certify_wrote(tmp_path):
    """Real processes. --force onto a directory riskrl did not write (a user's notes) is refused
    in one line and the notes stay; onto certify's own output it replaces it; once the user adds
    a file to that output, --force is refused again and both files stay."""

    def certify(out):
        cmd = [sys.executable, "-m", "riskrl", "-q", "certify", ENV, SAFE, "--delta", str(DELTA), "--out",
               str(out), "--force"]  # fmt: skip
        return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)

    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("precious")
    res = certify(user)
    assert res.returncode == 2 and len(errors(res)) == 1 and "not written by riskrl" in res.stderr, res.stderr
    assert sorted(p.name for p in user.iterdir()) == ["notes.txt"]
    out = tmp_path / "cert"
    assert certify(out).returncode == 0
    assert certify(out).returncode == 0  # its own output: replaced
    (out / "notes.txt").write_text("mine")
    res = certify(out)
    assert res.returncode == 2 and "notes.txt" in res.stderr, res.stderr
    assert (out / "notes.txt").read_text() == "mine" and (out / "certificate.json").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging left


def test_certify_of_a_riskrl_world_runs_without_pandas(tmp_path):
    """Start-up (issue 20: a warm certify under 2 s): certify on a riskrl world never imports
    pandas (~0.25 s); episodes.csv is written by io.write_columns, byte-equal to pandas'."""
    world = world_of(load_experiment(QUICK))
    np.save(tmp_path / "west.npy", np.full(world.model.kind.size, 1, dtype=np.int64))
    argv = ["riskrl", "certify", str(QUICK), "west.npy", "--delta", "0.5", "--out", "c"]
    code = (
        f"import sys; sys.argv = {argv!r}\n"
        "from riskrl.cli import entry\n"
        "try:\n    entry()\nexcept SystemExit:\n    pass\n"
        "print('pandas' in sys.modules)"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's riskrl, whatever is installed
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert out.stdout.splitlines()[-1] == "False", out.stderr
    rows = pd.read_csv(tmp_path / "c" / "episodes.csv")
    rows.to_csv(tmp_path / "again.csv", index=False)
    assert (tmp_path / "again.csv").read_bytes() == (tmp_path / "c" / "episodes.csv").read_bytes()
