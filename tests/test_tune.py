"""`riskrl tune-eta`: mixture algebra, the certificate's error rate, the paper grid, the CLI."""

from __future__ import annotations

import json

import numba
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from riskrl.base import rng as rngmod
from riskrl.base.config import load_experiment
from riskrl.cli import app
from riskrl.pipelines import tune
from riskrl.worlds import world_of
from tests.conftest import PAPER_GRID, grid_raw

cli = CliRunner()


def invoke(*args):
    return cli.invoke(app, [str(a) for a in args])


def _tiny_paper_grid(master: int = 0):
    """The paper grid at a size that tunes in ~0.1 s: 3 seeds x 2,000 episodes, 500 rollouts."""
    return load_experiment(
        PAPER_GRID,
        [
            "train.episodes=2000",
            "train.seeds=3",
            "train.schedule.every=200",
            "risk.mc_episodes=500",
            f"train.seed={master}",
        ],
    )


def test_best_mixture_by_hand():
    # U = (0.3, 0.5), J = (-6, -3), Delta = 0.4: q = (0.5 - 0.4) / 0.2 = 0.5, J = -4.5.
    a, b, q, value = tune.best_mixture(np.array([0.3, 0.5]), np.array([-6.0, -3.0]), 0.4)
    assert (a, b) == (0, 1)
    assert q == pytest.approx(0.5) and q >= 0.5
    assert value == pytest.approx(-4.5)
    assert q * 0.3 + (1 - q) * 0.5 <= 0.4
    # The best pair, not the first: a safer policy lets more weight go to the risky one.
    a, b, q, value = tune.best_mixture(np.array([0.35, 0.2, 0.5]), np.array([-6.0, -6.1, -3.0]), 0.4)
    assert (a, b) == (1, 2) and value > -6.0
    # No riskier policy with a better return: no mixture.
    assert tune.best_mixture(np.array([0.3, 0.5]), np.array([-3.0, -6.0]), 0.4) is None
    assert tune.best_mixture(np.array([0.5, 0.6]), np.array([-6.0, -3.0]), 0.4) is None


@pytest.mark.parametrize(
    "kw",
    [{"delta": 0.0}, {"delta": 1.0}, {"delta": 0.4, "confidence": 1.0}, {"delta": 0.4, "eta_max": 0.0}],
)
def test_settings_check(kw):
    with pytest.raises(tune.TuneError):
        tune.TuneSettings(**kw).check()


def test_search_and_validation_use_separate_streams(monkeypatch):
    """Search rollouts draw from PHASE_SEARCH only; the certificate from PHASE_VALIDATE only."""
    phases = []
    real = tune.rollouts

    def spy(exp, seeds, policy, episodes, phase, master=None):
        phases.append(phase)
        return real(exp, seeds, policy, episodes, phase, master)

    monkeypatch.setattr(tune.search, "rollouts", spy)
    monkeypatch.setattr(tune.certificate, "rollouts", spy)
    res = tune.tune(_tiny_paper_grid(), tune.TuneSettings(delta=0.4, eta_max=64, rel_tol=0.05, exact=False))
    n_search = len(res.trials)
    assert phases[:n_search] == [rngmod.PHASE_SEARCH] * n_search
    assert set(phases[n_search:]) == {rngmod.PHASE_VALIDATE}
    # Bonferroni: every candidate at 1 - (1 - confidence) / K.
    assert res.per_policy_confidence == pytest.approx(1 - 0.05 / len(res.candidates))


def test_certificate_refuses_an_infeasible_delta():
    """At a Delta below every policy's P_fail, a certified policy is always an error.

    Setup: the paper grid, 3 seeds x 2,000 training episodes, 500 search and 500 validation
    rollouts per policy, eta <= 64, rel_tol 0.05, confidence 0.95, Delta = 0.33. The smallest
    P_fail of any policy is 0.33640 (LP), so every certified policy is an error: the known answer
    is "infeasible". Repetitions: master seeds 1000..1099 (100 tunings). Tolerance: at most 12
    errors; if the true error rate were 0.05 the chance of 13 or more is < 0.002 (binomial).
    Sensitivity: the naive rule "some candidate's validation point estimate <= Delta" passes in
    ~half of the repetitions (asserted >= 25), so a certificate that ignored sampling error would
    fail this test. Measured: 0 errors (0 certified), naive rule 50/100. A tuner that never
    certifies passes this test: ``test_certificate_error_rate`` (a feasible Delta) catches it.
    One Numba thread: the results do not depend on it, and tiny kernels run faster without
    thread hand-offs.
    """
    delta, errors, naive, certified = 0.33, 0, 0, 0
    model = None
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        for rep in range(100):
            exp = _tiny_paper_grid(1000 + rep)
            model = model or world_of(exp).model
            res = tune.tune(exp, tune.TuneSettings(delta=delta, eta_max=64, rel_tol=0.05, exact=False))
            naive += any(c.p_fail <= delta for c in res.candidates)
            if res.chosen is not None:
                certified += 1
                errors += _exact_no_goal(model, exp, res, res.candidates[res.chosen]) > delta
    finally:
        numba.set_num_threads(threads)
    assert certified == errors  # Delta is below every policy's P_fail
    assert naive >= 25, f"the setup lost its sensitivity (naive passes {naive}/100)"
    assert errors <= 12, f"{errors}/100 certified policies have exact P_fail > {delta}"


@pytest.mark.slow
def test_certificate_error_rate():
    """At a feasible Delta the tuner certifies often, and a certified policy's exact P_fail
    exceeds Delta in at most ~(1 - confidence) of the certified tunings.

    Setup as in ``test_certificate_refuses_an_infeasible_delta`` (the tiny paper grid, 500 search
    and 500 validation rollouts, eta <= 64, rel_tol 0.05, confidence 0.95) but Delta = 0.40,
    which the East route (exact P(no goal) 0.337-0.374 for the policies chosen) meets and the
    West route (0.461) does not. Repetitions: master seeds 1000..1099 (100 tunings, ~6-12 s).
    Tolerance: at least 60 tunings certify a policy (measured 87; 89 of the 100 bisect), and at
    most 12 of the certified ones have exact P(no goal within the cap) > Delta (if the true rate
    were 0.05, P(>= 13 of <= 100) < 0.002). Measured: 0 errors. Sensitivity (planted in a copy,
    docs/DEVELOPING.md): a tuner that never certifies fails the first assert; one that certifies
    every candidate without checking its bound chooses the West route's better return: 88 errors.
    """
    delta, errors, certified, bisected = 0.40, 0, 0, 0
    model = None
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        for rep in range(100):
            exp = _tiny_paper_grid(1000 + rep)
            model = model or world_of(exp).model
            res = tune.tune(exp, tune.TuneSettings(delta=delta, eta_max=64, rel_tol=0.05, exact=False))
            bisected += any(t.stage == "bisect" for t in res.trials)
            if res.chosen is not None:
                certified += 1
                errors += _exact_no_goal(model, exp, res, res.candidates[res.chosen]) > delta
    finally:
        numba.set_num_threads(threads)
    assert certified >= 60, f"only {certified}/100 tunings certified a policy at Delta = {delta}"
    assert bisected >= 60, f"only {bisected}/100 tunings bisected"
    assert errors <= 12, f"{errors}/{certified} certified policies have exact P_fail > {delta}"


def _exact_no_goal(model, exp, res, c) -> float:
    """Exact P(no goal within risk.max_steps) of candidate c: the event the certificate bounds."""
    policy = res.trials[c.trial].trained.policy[c.row : c.row + 1]
    ex = world_of(exp).exact_values(policy)
    return float(ex["p_fail_exact"][0] + ex["p_timeout_exact"][0])


def test_mixture_certificate_error_rate():
    """The certified mixture's exact P_fail exceeds Delta in at most ~(1 - confidence) of tunings.

    Setup as in ``test_certificate_error_rate`` but Delta = 0.40 and ``mixture=True``; master
    seeds 2000..2099 (100 tunings, ~3.5 s). The mixture's bound is tight at Delta by construction,
    so this is where an optimistic bound shows. Tolerance: at least 50 mixtures formed and at
    most 12 of them with exact P_fail > Delta (as above: P(>= 13) < 0.002 at a true rate of 0.05,
    even over 100). Sensitivity: q computed from the validation point estimates instead of the
    bounds would give exact P_fail > Delta in most of them (asserted >= 25). Measured: 77
    mixtures, 0 errors; the naive q errs in 71.
    """
    delta, errors, naive, mixtures = 0.40, 0, 0, 0
    model = None
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        for rep in range(100):
            exp = _tiny_paper_grid(2000 + rep)
            model = model or world_of(exp).model
            settings = tune.TuneSettings(delta=delta, eta_max=64, rel_tol=0.05, mixture=True, exact=False)
            res = tune.tune(exp, settings)
            m = res.mixture
            if m is None:
                continue
            mixtures += 1
            a, b = res.candidates[m.safe], res.candidates[m.risky]
            pa, pb = _exact_no_goal(model, exp, res, a), _exact_no_goal(model, exp, res, b)
            errors += m.q * pa + (1 - m.q) * pb > delta
            if b.p_fail > a.p_fail:
                q = min(1.0, max(0.0, (b.p_fail - delta) / (b.p_fail - a.p_fail)))
                naive += q * pa + (1 - q) * pb > delta
    finally:
        numba.set_num_threads(threads)
    assert mixtures >= 50
    assert naive >= 25, f"the setup lost its sensitivity (naive mixture errs in {naive}/{mixtures})"
    assert errors <= 12, f"{errors}/{mixtures} certified mixtures have exact P_fail > {delta}"


def test_paper_grid_delta_040(tmp_path):
    """Issue 6 acceptance at the README's numbers (deterministic, master seed 0): the certified
    East policy has exact P_fail 0.344 and travel return -5.82 (as without --mixture), the
    certified mix exact P_fail 0.399 and travel return -4.38, 0.04 from the optimum -4.339."""
    out = tmp_path / "tune"
    res = invoke("tune-eta", PAPER_GRID, "--delta", 0.40, "--mixture", "--out", out)
    assert res.exit_code == 0, res.output  # its time is measured in the README, not asserted here
    assert "trainings" in res.output and "rollouts" in res.output
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["feasible"] and cert["chosen"]["upper_bound"] <= 0.40
    assert cert["chosen"]["start_action"] == "E"
    ex = cert["exact"]
    assert ex["chosen"]["p_fail_exact_uncapped"] <= 0.40
    assert ex["chosen"]["p_no_goal_exact"] <= 0.40
    assert round(ex["chosen"]["p_no_goal_exact"], 3) == 0.344
    assert round(ex["chosen"]["travel_return_exact"], 2) == -5.82
    assert ex["optimum_travel_return"] == pytest.approx(-4.3388, abs=1e-4)
    assert ex["mixture"]["p_no_goal_exact"] <= 0.40
    assert round(ex["mixture"]["p_no_goal_exact"], 3) == 0.399
    assert round(ex["mixture"]["travel_return_exact"], 2) == -4.38
    gap = ex["optimum_travel_return"] - ex["mixture"]["travel_return_exact"]
    assert gap == pytest.approx(ex["mixture"]["gap_to_optimum"]) and round(abs(gap), 2) == 0.04
    assert cert["mixture"]["upper_bound"] <= 0.40 + 1e-9
    trace = pd.read_csv(out / "tune.csv")
    assert trace["eta"].iloc[0] == 0.0 and trace["chosen"].sum() == 1
    assert {"p_fail_search", "p_fail_search_upper", "travel_return_search", "decision"} <= set(trace)
    assert (out / "tune.png").exists()
    # The chosen policy is an ordinary run directory: estimate-risk and report accept it.
    res = invoke("estimate-risk", out / "policy", "--method", "mc,exact")
    assert res.exit_code == 0, res.output
    summary = pd.read_csv(out / "policy" / "risk_summary.csv")
    assert len(summary) == 1 and summary["eta"].iloc[0] == pytest.approx(cert["chosen"]["eta"])
    assert summary["seed"].iloc[0] == cert["chosen"]["seed"]
    assert summary["p_fail_exact"].iloc[0] == pytest.approx(ex["chosen"]["p_fail_exact"])
    assert invoke("report", out / "policy").exit_code == 0


def test_cli_infeasible_exits_3_and_keeps_trace(tmp_path, write_yaml):
    # The corridor #S.G#: every slip is unsafe, P_fail = 0.19 for the only sensible policy.
    path = write_yaml(grid_raw())
    out = tmp_path / "tune"
    res = invoke("tune-eta", path, "--delta", 0.05, "--eta-max", 8, "--out", out)
    assert res.exit_code == 3, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("riskrl: infeasible:")]
    assert len(lines) == 1 and "smallest certified P_fail" in lines[0]
    trace = pd.read_csv(out / "tune.csv")
    assert trace["eta"].max() == 8 and not trace["certified"].any()
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["feasible"] is False and cert["smallest_certified_p_fail"]["upper_bound"] > 0.05
    assert not (out / "policy").exists()


def test_cli_feasible_at_eta_zero(tmp_path, write_yaml):
    path = write_yaml(grid_raw())
    out = tmp_path / "tune"
    res = invoke("tune-eta", path, "--delta", 0.4, "--out", out)
    assert res.exit_code == 0, res.output
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["chosen"]["eta"] == 0.0 and cert["usage"]["trainings"] == 1
    assert cert["exact"]["chosen"]["p_no_goal_exact"] == pytest.approx(0.19)
    assert invoke("estimate-risk", out / "policy").exit_code == 0
    # policy/ is a run directory of its own (its marker lists what estimate-risk added), so the
    # whole tuning is still riskrl's and --force may replace it
    assert invoke("tune-eta", path, "--delta", 0.4, "--out", out, "--force").exit_code == 0
    assert not (out / "policy" / "risk_summary.csv").exists()


@pytest.mark.parametrize(
    "args",
    [
        ["--delta", 0.0],
        ["--delta", 1.0],
        ["--delta", -0.2],
        ["--delta", 0.3, "--confidence", 1.5],
        ["--delta", 0.3, "--eta-max", -1],
        ["--delta", 0.3, "--budget", 0],
        ["--delta", 0.3, "--budget", 10],
    ],
)
def test_cli_bad_input_exits_2(tmp_path, write_yaml, args):
    path = write_yaml(grid_raw())
    res = invoke("tune-eta", path, *args, "--out", tmp_path / "tune")
    assert res.exit_code == 2, res.output
    assert res.output.strip().startswith("riskrl: error:") and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "tune").exists()


def test_budget_stops_the_search():
    exp = _tiny_paper_grid()
    per_eta = exp.train.seeds * (exp.train.episodes + exp.risk.mc_episodes)
    reserve = 2 * exp.train.seeds * exp.risk.mc_episodes
    budget = 4 * per_eta + reserve
    res = tune.tune(exp, tune.TuneSettings(delta=0.4, budget=budget, exact=False))
    assert res.usage.trainings == 4 and res.stop_reason == "budget exhausted"
    assert res.usage.total <= budget


def test_deterministic():
    """Two tunings that bracket and bisect (the tiny paper grid, master seed 1000, Delta 0.40),
    one on 1 Numba thread and one on 2, write the same trace and choose the same policy."""
    exp = _tiny_paper_grid(1000)
    settings = tune.TuneSettings(delta=0.40, eta_max=64, rel_tol=0.05, exact=False)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = tune.tune(exp, settings)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = tune.tune(exp, settings)
    finally:
        numba.set_num_threads(threads)
    stages = [t.stage for t in one.trials]
    assert stages.count("bracket") >= 1 and stages.count("bisect") >= 2, stages
    assert one.chosen is not None and one.lo is not None and one.hi is not None
    pd.testing.assert_frame_equal(tune.trace_frame(exp, one), tune.trace_frame(exp, two))
    assert one.candidates == two.candidates and one.chosen == two.chosen
    assert one.usage == two.usage


def test_cli_continuous_policy_dir(tmp_path):
    """A continuous tuning writes a weights run directory that estimate-risk accepts."""
    path = PAPER_GRID.parent / "quick-continuous.yaml"
    out = tmp_path / "tune"
    sets = ["train.episodes=2000", "train.seeds=2", "train.schedule.every=200", "risk.mc_episodes=2000"]
    args = [a for s in sets for a in ("--set", s)]
    res = invoke("tune-eta", path, "--delta", 0.9, "--eta-max", 64, "--out", out, *args)
    assert res.exit_code == 0, res.output
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["chosen"]["upper_bound"] <= 0.9 and "reference" in cert
    assert (out / "policy" / "weights.npz").exists()
    res = invoke("estimate-risk", out / "policy", "--method", "mc", "--set", "risk.mc_episodes=500")
    assert res.exit_code == 0, res.output


def test_one_world_serves_every_eta_of_a_tune(monkeypatch):
    """tune builds no world per eta: every trial's training, search and certificate rollouts run
    in the world it is given, whose cache of exact values then holds every distinct greedy
    policy tried (one absorbing-chain solve each over the whole tune)."""
    built = []
    real = tune.pipeline.world_of
    monkeypatch.setattr(tune.pipeline, "world_of", lambda exp: built.append(exp) or real(exp))
    exp = _tiny_paper_grid()
    world = world_of(exp)
    seen = []
    real_rollouts = tune.rollouts

    def spy(w, seeds, policy, episodes, phase, master=None):
        seen.append(w)
        return real_rollouts(w, seeds, policy, episodes, phase, master)

    monkeypatch.setattr(tune.search, "rollouts", spy)
    monkeypatch.setattr(tune.certificate, "rollouts", spy)
    res = tune.tune(exp, tune.TuneSettings(delta=0.4, eta_max=64, rel_tol=0.05), world=world)
    assert built == [] and len(res.trials) > 1
    assert seen and all(w is world for w in seen)
    policies = {p.tobytes() for t in res.trials for p in t.trained.policy}
    assert set(world._uncapped) == policies


def test_a_replica_tunes_in_the_world_of_another_master_seed_as_in_its_own():
    """The benchmark tunes each seed's replica (its own train.seed) in the suite's one world:
    the trials, bounds and choice are those of a tune in the replica's own world."""
    base = _tiny_paper_grid(master=0)
    replica = _tiny_paper_grid(master=5)
    settings = tune.TuneSettings(delta=0.4, eta_max=64, rel_tol=0.05, exact=False)
    own = tune.tune(replica, settings)
    shared = tune.tune(replica, settings, world=world_of(base))
    assert [t.eta for t in shared.trials] == [t.eta for t in own.trials]
    for a, b in zip(shared.trials, own.trials, strict=True):
        np.testing.assert_array_equal(a.trained.params, b.trained.params)
        np.testing.assert_array_equal(a.upper, b.upper)
    assert [(c.seed, c.failures, c.upper) for c in shared.candidates] == [
        (c.seed, c.failures, c.upper) for c in own.candidates
    ]
    assert shared.chosen == own.chosen
    other = tune.tune(base, settings)  # the master seed matters: not the same draws
    assert [c.failures for c in other.candidates] != [c.failures for c in own.candidates]
