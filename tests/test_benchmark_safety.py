"""`riskrl benchmark`'s training-time safety and anytime curves (issue 21): the failure counts are
the training logs' own, recomputed here from independent train() / tune() / learn_online() calls
of the same replicas; the anytime curve ends at the final judgement bit for bit and its other
checkpoint is the benchmark run at that budget."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_TIMEOUT, RewardSpec, TrainSpec
from riskrl.algorithms.multipliers import MultiplierSpec
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng
from riskrl.base.config import ConfigError, load_experiment
from riskrl.pipelines import benchmark as B
from riskrl.pipelines import benchmark_anytime as BA
from riskrl.pipelines import benchmark_methods as BM
from riskrl.pipelines.tune import TuneSettings, tune
from riskrl.worlds import Runs, world_of
from riskrl.worlds.training import learn_online, train
from tests.conftest import PAPER_GRID

BUDGET, DELTA = 8000, 0.4
# Training episodes capped at 25 steps: some end at the cap, which timeout: fail counts as failed.
SET = ["train.max_steps=25"]
JUDGED = ["travel_return", "p_fail", "p_fail_low", "p_fail_high", "regret", "violation", "feasible"]


def _suite(tmp_path, **kw):
    raw = {
        "name": "tiny-safety",
        "seeds": 2,
        "budget": BUDGET,
        "mc_episodes": 1000,
        "fixed_eta": {"etas": [0, 15, 50]},
        "tune": {"trials": 4},
        "dual": {"update_every": 1000, "snapshots": 3},
        "pid": {"update_every": 1000, "snapshots": 3},
        "anytime": {"checkpoints": 2, "first": 0.5},  # budgets 4000 and 8000
        "worlds": [{"name": "paper", "experiment": str(PAPER_GRID), "deltas": [DELTA], "set": SET}],
        **kw,
    }
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("safety")
    out, res = B.benchmark(_suite(tmp), tmp / "out")
    return tmp, out, res


def _failed(log) -> int:
    """Failed episodes of a log, counted here: unsafe, or capped (the paper grid's timeout: fail)."""
    return int(log.counts[:, :, OUTCOME_FAIL].sum() + log.counts[:, :, OUTCOME_TIMEOUT].sum())


def _row(res, method, seed):
    f = res.frame
    return f[(f["method"] == method) & (f["seed"] == seed)].iloc[0]


def test_training_failures_equal_the_sum_of_the_train_logs_failure_counts(result):
    """fixed-eta: every eta's run of the replica; tune-eta: every trial; dual: the one online run
    (its cum_violation from that run's per-update failure fractions)."""
    _, _, res = result
    exp = load_experiment(PAPER_GRID, SET)
    world = world_of(exp)
    assert exp.risk.timeout == "fail"
    for s in (0, 1):
        etas = np.array([0.0, 15.0, 50.0])
        e = BM.replica(exp, s, BUDGET // 3)
        trained = train(world, Runs(etas, np.arange(1)), train=e.train)
        assert trained.log.counts[:, :, OUTCOME_TIMEOUT].sum() > 0  # the cap is exercised
        row = _row(res, "fixed-eta", s)
        assert row["train_failures"] == _failed(trained.log) > 0
        assert row["train_fail_frac"] == _failed(trained.log) / (3 * (BUDGET // 3))
        assert np.isnan(row["cum_violation"])

        settings = TuneSettings(
            delta=DELTA, confidence=0.95, eta_max=1000.0, mixture=False, episodes=250, max_trials=4,
            exact=False,
        )  # fmt: skip
        tuned = tune(BM.replica(exp, s, BUDGET // 4), settings, world=world)
        assert len(tuned.trials) > 1  # the sum is over several trainings
        assert _row(res, "tune-eta", s)["train_failures"] == sum(_failed(t.trained.log) for t in tuned.trials)

        on = _online(exp, B.load_suite(result[0] / "suite.yaml"), DELTA, s)
        for name in ("dual", "dual-mix"):
            row = _row(res, name, s)
            assert (
                row["train_failures"] == _failed(on.log)
                and row["train_fail_frac"] == _failed(on.log) / BUDGET
            )
            cum = sum(max(0.0, c - DELTA) for c in on.fail_frac[0] if np.isfinite(c))
            assert row["cum_violation"] == pytest.approx(cum, abs=1e-12)


def _online(exp, suite, delta, seed):
    """The dual run of replica ``seed`` at ``delta``, set up here as the benchmark documents it."""
    spec = MultiplierSpec.from_config(suite.dual, "dual", exp.risk.timeout == "fail")
    rewards, settings = RewardSpec.from_config(exp.rewards), TrainSpec.from_config(exp.train)
    values = schedule_values(exp.train.schedule, suite.budget)
    streams = rng.stream_states(seed, np.array([0]), rng.PHASE_TRAIN)
    return learn_online(world_of(exp), np.array([delta]), rewards, settings, values, streams, spec)


def test_cumulative_violation_sums_only_the_updates_above_delta(result):
    """Uncapped paper grid at Delta 0.7: the training failure fraction falls from 1 to about 0.68
    over the 8 updates (the setup is checked to cross Delta), and cum_violation is the sum of
    max(0, cost - Delta) over them, not of |cost - Delta| nor of every cost."""
    exp = load_experiment(PAPER_GRID)
    suite = B.load_suite(result[0] / "suite.yaml")
    got = BM.online(world_of(exp), suite, [0.7], "dual", [0, 1])
    for s in (0, 1):
        cost = _online(exp, suite, 0.7, s).fail_frac[0]
        assert (cost < 0.7).any() and (cost > 0.7).any()
        last, mix = got[(0.7, s)]
        want = float(np.sum(np.maximum(0.0, cost - 0.7)))
        assert last.cum_violation == mix.cum_violation == pytest.approx(want, abs=1e-12)


def test_the_anytime_curves_last_point_is_the_final_judgement(result):
    """Bit-equal: anytime.csv's last checkpoint against benchmark.csv, as written and in memory."""
    _, out, res = result
    curve = pd.read_csv(out / "anytime.csv")
    final = pd.read_csv(out / "benchmark.csv")
    assert sorted(curve["budget"].unique()) == [BUDGET // 2, BUDGET]
    assert len(curve) == 2 * len(final)  # one row per (method, seed) and checkpoint
    last = curve[curve["checkpoint"] == 1].reset_index(drop=True)
    keys = ["world", "delta", "method", "seed"]
    both = last.merge(final, on=keys, suffixes=("", "_final"), validate="1:1")
    assert len(both) == len(final)
    for c in [*JUDGED, "train_episodes", "env_steps", "train_failures"]:
        assert (both[c] == both[f"{c}_final"]).all(), c
    mem = res.anytime[res.anytime["checkpoint"] == 1].reset_index(drop=True)
    for c in JUDGED:
        assert (mem[c].to_numpy() == res.frame[c].to_numpy()).all(), c


def test_an_anytime_checkpoint_is_the_method_run_at_that_budget(result, tmp_path):
    """The first checkpoint (budget 4000) is what a suite with budget 4000 returns, row for row;
    regret_auc is the trapezoid over log budget of the two points (their mean)."""
    _, _, res = result
    _, half = B.benchmark(_suite(tmp_path, budget=BUDGET // 2, anytime=None), tmp_path / "half")
    assert half.anytime is None and "regret_auc" not in half.frame  # no anytime: key, nothing of it
    assert not any(p.name.startswith("anytime") for p in (tmp_path / "half").iterdir())
    first = res.anytime[res.anytime["checkpoint"] == 0].reset_index(drop=True)
    assert (first["method"] == half.frame["method"]).all() and (first["seed"] == half.frame["seed"]).all()
    for c in [*JUDGED, "train_episodes", "env_steps", "train_failures"]:
        assert (first[c].to_numpy() == half.frame[c].to_numpy()).all(), c
    last = res.anytime[res.anytime["checkpoint"] == 1].reset_index(drop=True)
    np.testing.assert_allclose(res.frame["regret_auc"], (first["regret"] + last["regret"]) / 2, rtol=1e-12)
    np.testing.assert_allclose(res.frame["violation_auc"], (first["violation"] + last["violation"]) / 2)
    # Not a constant: the curves move between the checkpoints somewhere.
    assert (first["regret"] != last["regret"]).any()


def test_the_anytime_figures_and_the_leaderboard_column(result):
    from riskrl.report.leaderboard import leaderboard_markdown

    _, out, res = result
    for name in ("anytime.png", "anytime_paper.png", "regret_steps.png"):
        assert (out / name).stat().st_size > 10_000, name
    md = leaderboard_markdown(res.frame)
    frac = res.frame.groupby("method")["train_fail_frac"].mean()
    for m, x in frac.items():
        assert f"| {m} | " in md and f"| {x:.1%} |" in md
    assert "train failures (frac)" in (out / "benchmark.md").read_text()


def test_checkpoints_are_log_spaced_and_end_at_the_budget():
    assert BA.checkpoints(20000, BA.Anytime(checkpoints=3, first=0.1)) == [2000, 6324, 20000]
    assert BA.checkpoints(20000, BA.Anytime(checkpoints=1)) == [20000]
    assert BA.checkpoints(100_000, BA.Anytime())[:2] == [1000, 1668]


@pytest.mark.parametrize(
    "anytime, message",
    [
        ({"checkpoints": 5, "first": 0.0001}, "anytime.first: the first checkpoint"),  # 0 episodes
        ({"checkpoints": 40, "first": 0.999}, "anytime: checkpoints"),  # not distinct
        ({"checkpoints": 2, "every": 3}, "anytime.every"),
    ],
)
def test_bad_anytime_sections_get_one_line(tmp_path, anytime, message):
    with pytest.raises(ConfigError, match=message) as err:
        B.benchmark(_suite(tmp_path, anytime=anytime), tmp_path / "out")
    assert "\n" not in str(err.value) and not (tmp_path / "out").exists()
