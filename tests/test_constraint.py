"""Experiments with a ``constraint:`` section (eta learned online) through the commands.

Independent truths used here: a multiplier held fixed (lr = 0) must reproduce the fixed-eta
learner bit for bit, through the kernels and through `riskrl train`; the logged greedy P_fail
and the snapshot mixture must equal exact policy evaluation of the saved policies; a sweep cell
must equal one `riskrl train`.
"""

from __future__ import annotations

import hashlib
import subprocess

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from riskrl import io
from riskrl.algorithms.common import RewardSpec, TrainSpec
from riskrl.algorithms.multipliers import MultiplierSpec, last_trained_eta, sarsa_online
from riskrl.algorithms.sarsa import sarsa
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng
from riskrl.base.config import ConfigError, dump_yaml, load_experiment, validate
from riskrl.cli import app
from riskrl.exact.constrained import solve_constrained
from riskrl.pipelines import train as train_pipeline
from riskrl.worlds import world_of
from riskrl.worlds.base import trained_risk_keys
from tests.conftest import PAPER_GRID, ROOT

QUICK_GRID = ROOT / "experiments" / "quick-grid.yaml"
QUICK_CONTINUOUS = ROOT / "experiments" / "quick-continuous.yaml"
cli = CliRunner()


def invoke(*args):
    return cli.invoke(app, [str(a) for a in args])


def constrained(path, **constraint) -> dict:
    """The raw experiment of ``path`` with eta learned online (``constraint``) instead."""
    raw = yaml.safe_load(path.read_text())
    del raw["rewards"]["eta"]
    raw["constraint"] = {"delta": [0.35, 0.5], "update_every": 1000, **constraint}
    return raw


@pytest.fixture
def grid_file(tmp_path):
    raw = constrained(QUICK_GRID)
    raw["train"].update(episodes=10_000, seeds=2)
    raw["risk"].update(episodes=2000, mc_episodes=2000)
    path = tmp_path / "cg.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


# --------------------------------------------------------------------------------------------
# Config


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda r: r["rewards"].update(eta=[15]), "rewards.eta: give either fixed etas or a constraint"),
        (lambda r: r.pop("constraint"), "rewards.eta: required key is missing"),
        (
            lambda r: r["constraint"].update(delta=[0.4, 1.0]),
            "constraint.delta[1]: Input should be less than 1",
        ),
        (
            lambda r: r["constraint"].update(update_every=150),
            "constraint.update_every: 150 must be a multiple",
        ),
        (lambda r: r["constraint"].update(update_every=10**6), "constraint.update_every: 1000000 must be <="),
        (
            lambda r: r["constraint"].update(method="adam"),
            "constraint.method: Input should be 'dual' or 'pid'",
        ),
        (
            lambda r: r["constraint"].update(eta_init=5, eta_max=1),
            "constraint.eta_init: 5 is above eta_max 1",
        ),
        (
            lambda r: r["constraint"].update(delta=[0.3, 0.3]),
            "constraint.delta: delta values must be distinct",
        ),
        (lambda r: r["constraint"].update(gain=1), "constraint.gain: unknown key"),
    ],
)
def test_bad_constraint_sections_name_the_key(edit, message):
    raw = constrained(QUICK_GRID)
    edit(raw)
    with pytest.raises(ConfigError) as err:
        validate(raw, "x.yaml")
    assert str(err.value).startswith("x.yaml: ") and message in str(err.value), str(err.value)


def test_constraint_config_round_trips_and_keys_the_runs():
    exp = validate(constrained(QUICK_GRID, delta=0.4), "x.yaml")
    assert exp.constraint.delta == [0.4] and exp.run_key == "delta" and exp.run_groups == [0.4]
    again = validate(yaml.safe_load(dump_yaml(exp)), "again")
    assert again == exp and "eta" not in again.to_dict()["rewards"]
    assert "constraint" not in load_experiment(QUICK_GRID).to_dict()  # fixed-eta files unchanged


# --------------------------------------------------------------------------------------------
# Kernels


@pytest.mark.parametrize("update_every", [100, 1000])
def test_sarsa_with_a_held_multiplier_is_the_fixed_eta_kernel(update_every):
    """lr = 0 from eta_init = 15: the chunked continuous learner is plain SARSA, bit for bit,
    including runs that diverge (max_weight 16.8 stops 7 of these 8 seeds, after 223 to 1,331
    episodes: inside the first chunk and after several)."""
    exp = load_experiment(QUICK_CONTINUOUS, ["train.episodes=3000"])
    world = world_of(exp)
    values = schedule_values(exp.train.schedule, 3000)
    streams = rng.stream_states(0, np.arange(8), rng.PHASE_TRAIN)
    settings = TrainSpec(1.0, 1000, 100, 16.8)
    rewards = RewardSpec.from_config(exp.rewards)
    spec = MultiplierSpec(lr=0.0, eta_init=15.0, update_every=update_every)
    on = sarsa_online(
        world.model, world.spec, rewards, np.full(8, 0.3), values, values, settings, spec, streams
    )
    w, log, diverged = sarsa(
        world.model, world.spec, rewards, np.full(8, 15.0), values, values, settings, streams
    )
    assert diverged.any() and not diverged.all(), diverged  # the test covers both kinds of run
    np.testing.assert_array_equal(on.params, w)
    np.testing.assert_array_equal(on.diverged, diverged)
    for a, b in zip(on.log, log, strict=True):
        np.testing.assert_array_equal(a, b)
    # After a run diverged its chunks hold no episode: no cost, and eta is left where it was.
    assert np.isnan(on.fail_frac[diverged, -1]).all() and not np.isnan(on.fail_frac[~diverged]).any()


# --------------------------------------------------------------------------------------------
# riskrl train / estimate-risk / report on a constrained experiment


def test_train_writes_the_multiplier_log_consistent_with_the_saved_policies(grid_file, tmp_path):
    out = tmp_path / "run"
    res = invoke("train", grid_file, "--out", out)
    assert res.exit_code == 0, res.output
    exp = load_experiment(grid_file)
    world = world_of(exp)
    train = pd.read_csv(out / io.TRAIN_CSV)
    log = pd.read_csv(out / io.MULTIPLIER_CSV)
    summary = pd.read_csv(out / io.MULTIPLIER_SUMMARY_CSV)
    assert list(train.columns[:4]) == ["delta", "seed", "episode", "eta"]
    assert len(log) == 2 * 2 * 10 and list(summary[["delta", "seed"]].itertuples(index=False)) == [
        (0.35, 0), (0.35, 1), (0.5, 0), (0.5, 1)
    ]  # fmt: skip
    # train.csv's eta of each block is the eta of the update interval that holds it.
    update = (train["episode"] - 1) // 1000 + 1
    merged = train.assign(update=update).merge(log, on=["delta", "seed", "update"], suffixes=("", "_log"))
    assert len(merged) == len(train)
    np.testing.assert_array_equal(merged["eta"], merged["eta_log"])
    # eta moves by lr * (fail_frac - Delta) per update (dual ascent, lr = 5, from 0, clipped).
    for key, run in log.groupby(["delta", "seed"]):
        eta, used = 0.0, []
        for c, d in zip(run["fail_frac"], run["delta"], strict=True):
            used.append(eta)
            eta = min(1000.0, max(0.0, eta + 5.0 * (c - d)))
        np.testing.assert_allclose(run["eta"], used, rtol=0, atol=1e-12)
        assert summary.set_index(["delta", "seed"]).loc[key, "eta_last"] == used[-1]
        assert summary.set_index(["delta", "seed"]).loc[key, "eta_final"] == pytest.approx(eta, abs=1e-12)
    with np.load(out / world.params_file) as z:
        q, snapshots, last_eta = z["q"], z["snapshots"], z["eta"]
    np.testing.assert_allclose(last_eta, summary["eta_last"])
    policy = world.policy_from_params(q)
    np.testing.assert_array_equal(snapshots[:, -1], policy)  # the last snapshot is the final policy
    exact = world.exact_values(policy)["p_fail_exact_uncapped"]
    np.testing.assert_allclose(
        log.groupby(["delta", "seed"])["p_fail_greedy"].last(), exact, rtol=0, atol=1e-12
    )
    members = np.stack([world.exact_values(s, travel=True)["travel_return_exact"] for s in snapshots])
    np.testing.assert_allclose(summary["travel_return_mixture"], members.mean(axis=1), atol=1e-12)
    np.testing.assert_allclose(
        summary["eta_star"], [26.513504851998047] * 2 + [3.3041616599851826] * 2, atol=1e-6
    )
    assert (summary["feasible_mixture"] == (summary["p_fail_mixture"] <= summary["delta"])).all()
    for d in (0.35, 0.5):  # J*: the LP's optimum, as riskrl solve --delta
        sol = solve_constrained(world.model, 1.0, 5.0, d)
        np.testing.assert_allclose(
            summary.loc[summary["delta"] == d, "j_star"], sol.travel_return, atol=1e-12
        )


def test_a_held_multiplier_trains_exactly_the_fixed_eta_run(tmp_path, write_yaml):
    """constraint {lr: 0, eta_init: 15} through `riskrl train` == rewards.eta 15."""
    fixed = yaml.safe_load(QUICK_GRID.read_text())
    fixed["rewards"]["eta"] = [15.0]
    fixed["train"].update(episodes=5000, seeds=2)
    held = constrained(QUICK_GRID, delta=[0.4], lr=0.0, eta_init=15.0)
    held["train"].update(episodes=5000, seeds=2)
    for name, raw in (("fixed", fixed), ("held", held)):
        assert invoke("train", write_yaml(raw, f"{name}.yaml"), "--out", tmp_path / name).exit_code == 0
    with np.load(tmp_path / "fixed" / "q.npz") as a, np.load(tmp_path / "held" / "q.npz") as b:
        np.testing.assert_array_equal(a["q"], b["q"])
    a = pd.read_csv(tmp_path / "fixed" / io.TRAIN_CSV)
    b = pd.read_csv(tmp_path / "held" / io.TRAIN_CSV)
    pd.testing.assert_frame_equal(a.drop(columns="eta"), b.drop(columns=["delta", "eta"]))
    assert (b["eta"] == 15.0).all()


def test_estimate_risk_and_report_work_on_constrained_runs(grid_file, tmp_path):
    out = tmp_path / "run"
    assert invoke("run", grid_file, "--out", out).exit_code == 0
    rs = pd.read_csv(out / io.RISK_SUMMARY_CSV)
    assert list(rs.columns[:3]) == ["delta", "seed", "eta"]
    summary = pd.read_csv(out / io.MULTIPLIER_SUMMARY_CSV)
    np.testing.assert_allclose(rs["eta"], summary["eta_last"])
    np.testing.assert_allclose(rs["p_fail_exact_uncapped"], summary["p_fail_last"], atol=1e-12)
    # A second estimate of one method keeps the other methods' columns (runs keyed by delta).
    res = invoke("estimate-risk", out, "--method", "mc", "--set", "risk.mc_episodes=1000")
    assert res.exit_code == 0, res.output
    again = pd.read_csv(out / io.RISK_SUMMARY_CSV)
    np.testing.assert_array_equal(again["p_fail_td"], rs["p_fail_td"])
    assert (again["mc_episodes"] == 1000).all()
    res = invoke("report", out)
    assert res.exit_code == 0, res.output
    for name in ("multiplier_eta", "multiplier_p_fail", "q_convergence", "p_fail_td", "policy"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000, name
    md = (out / "summary.md").read_text()
    assert "| Delta |" in md and "## Online multiplier: dual" in md
    table = pd.read_csv(out / "summary.csv")
    assert list(table["delta"]) == [0.35, 0.5]
    # riskrl evaluate picks one run's policy from policy.csv by Delta and seed, and says so.
    res = invoke(
        "evaluate", grid_file, out / "policy.csv", "--delta", "0.5", "--seed", "1", "--method", "exact",
        "--out", tmp_path / "ev",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    ev = pd.read_csv(tmp_path / "ev" / "evaluation.csv")
    mine = rs[(rs["delta"] == 0.5) & (rs["seed"] == 1)]
    assert ev["delta"].iloc[0] == 0.5 and ev["seed"].iloc[0] == 1
    assert ev["p_fail_exact_uncapped"].iloc[0] == pytest.approx(
        mine["p_fail_exact_uncapped"].iloc[0], abs=1e-12
    )
    np.testing.assert_allclose(table["eta_last_mean"], summary.groupby("delta")["eta_last"].mean())


def test_continuous_constrained_run_tracks_the_greedy_policy_by_monte_carlo(tmp_path, write_yaml):
    raw = constrained(QUICK_CONTINUOUS, method="pid", eval_episodes=200)
    raw["train"].update(episodes=4000, seeds=2)
    raw["risk"].update(episodes=2000, mc_episodes=2000)
    out = tmp_path / "run"
    res = invoke("run", write_yaml(raw), "--out", out)
    assert res.exit_code == 0, res.output
    log = pd.read_csv(out / io.MULTIPLIER_CSV)
    summary = pd.read_csv(out / io.MULTIPLIER_SUMMARY_CSV)
    # Monte Carlo of 200 rollouts: multiples of 1/200 in [0, 1].
    k = log["p_fail_greedy"] * 200
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert log["p_fail_greedy"].between(0, 1).all() and summary["eta_star"].isna().all()
    assert invoke("report", out).exit_code == 0
    assert (out / "figures" / "multiplier_p_fail.png").exists()


def test_frontier_takes_delta_or_eta_and_says_so(grid_file, tmp_path):
    res = invoke("frontier", grid_file, "--out", tmp_path / "f")
    assert res.exit_code == 2 and "give --eta SPEC (fixed etas) or --delta SPEC" in res.output
    res = invoke("frontier", grid_file, "--delta", "0.3,1.2", "--out", tmp_path / "f")
    assert res.exit_code == 2 and "--delta 0.3,1.2: every Delta must be in (0, 1)" in res.output
    res = invoke(
        "frontier", grid_file, "--delta", "0.4,0.5", "--out", tmp_path / "f", "--set", "train.seeds=1"
    )
    assert res.exit_code == 0, res.output
    frame = pd.read_csv(tmp_path / "f" / "frontier.csv")
    assert list(frame.columns[:3]) == ["delta", "seed", "eta"] and list(frame["delta"]) == [0.4, 0.5]
    res = invoke("frontier", grid_file, "--eta", "10,30", "--out", tmp_path / "g", "--set", "train.seeds=1")
    assert res.exit_code == 0, res.output
    assert list(pd.read_csv(tmp_path / "g" / "frontier.csv")["eta"]) == [10.0, 30.0]


def test_solve_of_a_constrained_grid_experiment_solves_its_deltas(grid_file, tmp_path):
    res = invoke("solve", grid_file, "--out", tmp_path / "s")
    assert res.exit_code == 0, res.output
    con = pd.read_csv(tmp_path / "s" / "constrained.csv")
    assert list(con["delta"]) == [0.35, 0.5] and con["feasible"].all()
    assert not (tmp_path / "s" / "optimal.csv").exists()  # no fixed eta to solve for


def test_a_sweep_cell_of_a_constrained_experiment_is_one_train(grid_file, tmp_path, write_yaml):
    sweep = write_yaml(
        {
            "name": "s",
            "experiment": str(grid_file),
            "command": "run",
            "grid": {"constraint.method": ["pid"]},
            "seeds_per_task": 1,
        },
        "sweep.yaml",
    )
    assert invoke("sweep", sweep, "--out", tmp_path / "sw").exit_code == 0
    assert (
        invoke("run", grid_file, "--out", tmp_path / "one", "--set", "constraint.method=pid").exit_code == 0
    )
    for name in (io.MULTIPLIER_CSV, io.MULTIPLIER_SUMMARY_CSV, io.TRAIN_CSV, io.RISK_SUMMARY_CSV):
        a = (tmp_path / "sw" / "cells" / "c000" / name).read_bytes()
        assert a == (tmp_path / "one" / name).read_bytes(), name


# The README's online-multiplier table (experiments/paper-grid-dual.yaml, master seed 0,
# deterministic), at its rounding: (Delta, method) -> eta at the end "mean ± sd", P_fail last /
# mixture, travel return last / mixture, feasible last / mixture (of 10).
README_ONLINE = {
    (0.35, "dual"): ("44.59 ± 2.66", "0.349 / 0.341", "-5.81 / -6.10", "9 / 8"),
    (0.40, "dual"): ("21.02 ± 4.04", "0.338 / 0.338", "-6.11 / -6.11", "10 / 10"),
    (0.50, "dual"): ("10.69 ± 6.78", "0.425 / 0.445", "-3.70 / -3.64", "10 / 9"),
    (0.35, "pid"): ("26.80 ± 2.27", "0.339 / 0.344", "-6.06 / -5.92", "10 / 9"),
    (0.40, "pid"): ("18.06 ± 5.21", "0.353 / 0.364", "-5.64 / -5.34", "9 / 8"),
    (0.50, "pid"): ("7.71 ± 0.32", "0.461 / 0.461", "-2.73 / -2.73", "10 / 10"),
}


def test_online_multiplier_on_the_paper_grid_meets_delta_via_train(tmp_path):
    """The issue's acceptance check through `riskrl train` (10 seeds x 100,000 episodes, the
    paper grid, all three Deltas, both methods; ~3 s + ~2 s): multiplier_summary.csv gives the
    README's table exactly at its rounding (eta's sd with ddof 1, as summary.md), and at Delta
    0.40 in at least 7 of 10 seeds eta at the end is within [eta*/2, 2 eta*] (eta* = 26.51).
    (The README's other acceptance bound, the mixture no riskier than the optimum's riskier route
    0.4608 + 0.005, is implied by feasibility, which the table pins down.)"""
    for method in ("dual", "pid"):
        out = tmp_path / method
        res = invoke(
            "train", ROOT / "experiments" / "paper-grid-dual.yaml", "--out", out,
            "--set", f"constraint.method={method}",
        )  # fmt: skip
        assert res.exit_code == 0, res.output
        summary = pd.read_csv(out / io.MULTIPLIER_SUMMARY_CSV)
        for delta, s in summary.groupby("delta"):
            got = (
                f"{s['eta_last'].mean():.2f} ± {s['eta_last'].std(ddof=1):.2f}",
                f"{s['p_fail_last'].mean():.3f} / {s['p_fail_mixture'].mean():.3f}",
                f"{s['travel_return_last'].mean():.2f} / {s['travel_return_mixture'].mean():.2f}",
                f"{int(s['feasible_last'].sum())} / {int(s['feasible_mixture'].sum())}",
            )
            assert got == README_ONLINE[(round(delta, 2), method)], (delta, method, got)
        s = summary[summary["delta"] == 0.4]
        star = s["eta_star"].iloc[0]
        assert star == pytest.approx(26.51, abs=0.01)
        assert s["eta_last"].between(star / 2, 2 * star).sum() >= 7, s["eta_last"].tolist()


def test_paper_grid_dual_file_is_the_paper_grid(tmp_path):
    a = load_experiment(PAPER_GRID).model_dump()
    b = load_experiment(ROOT / "experiments" / "paper-grid-dual.yaml").model_dump()
    for section in ("env", "train", "risk"):
        assert a[section] == b[section], section


def test_pid_holds_the_multiplier_of_a_run_that_diverged():
    """PID (whose P term would otherwise keep decaying): after a SARSA run diverges its eta, and
    the eta it reports, stay where they were. Under PID eta, and with it |w|, grows: max_weight
    33 stops some of these 8 seeds late in training and not the others."""
    exp = load_experiment(QUICK_CONTINUOUS, ["train.episodes=3000"])
    world = world_of(exp)
    values = schedule_values(exp.train.schedule, 3000)
    streams = rng.stream_states(0, np.arange(8), rng.PHASE_TRAIN)
    spec = MultiplierSpec(method="pid", update_every=100)
    rewards = RewardSpec.from_config(exp.rewards)
    settings = TrainSpec(1.0, 1000, 100, 33.0)
    delta = np.full(8, 0.3)
    on = sarsa_online(world.model, world.spec, rewards, delta, values, values, settings, spec, streams)
    assert 0 < on.diverged.sum() < 8, on.diverged
    stopped = np.flatnonzero(np.isnan(on.fail_frac).any(axis=1))  # chunks left without episodes
    assert stopped.size and set(stopped) <= set(np.flatnonzero(on.diverged))
    for r in stopped:
        stop = int(np.flatnonzero(np.isnan(on.fail_frac[r]))[0])  # the first chunk without episodes
        held = on.eta[r, stop]
        assert (on.eta[r, stop:] == held).all() and on.final_eta[r] == held, on.eta[r]
    live = np.flatnonzero(~on.diverged)
    assert (np.diff(on.eta[live], axis=1) != 0).any()  # the others go on learning
    # The eta a run's final weights were trained at: its last chunk with episodes, not the
    # multiplier after that chunk's update (which the held runs report as eta_final).
    trained_at = last_trained_eta(on.eta, on.fail_frac)
    for r in stopped:
        stop = int(np.flatnonzero(np.isnan(on.fail_frac[r]))[0])
        assert trained_at[r] == on.eta[r, stop - 1]
    np.testing.assert_array_equal(trained_at[live], on.eta[live, -1])


def test_a_frontier_sweep_over_multiplier_settings_validates_with_its_delta_option(tmp_path, write_yaml):
    """options.delta makes every cell constrained: a swept constraint.* key is valid there (the
    cells are checked as the command loads them, with --delta applied)."""
    sweep = write_yaml(
        {
            "name": "f",
            "experiment": str(QUICK_GRID),
            "command": "frontier",
            "options": {"delta": "0.35,0.5"},
            "grid": {"constraint.method": ["dual", "pid"]},
            "set": ["train.seeds=1", "train.episodes=5000", "risk.mc_episodes=1000"],
        },
        "sweep.yaml",
    )
    res = invoke("sweep", sweep, "--out", tmp_path / "sw")
    assert res.exit_code == 0, res.output
    table = pd.read_csv(tmp_path / "sw" / "sweep.csv")
    assert set(table["constraint.method"]) == {"dual", "pid"} and set(table["delta"]) == {0.35, 0.5}


def test_a_frontier_sweep_refuses_keys_its_eta_or_delta_option_overwrites(tmp_path, write_yaml):
    sweep = write_yaml(
        {
            "name": "f",
            "experiment": str(QUICK_GRID),
            "command": "frontier",
            "options": {"eta": "5,30"},
            "grid": {"constraint.method": ["dual", "pid"]},
        },
        "sweep.yaml",
    )
    res = invoke("sweep", sweep, "--out", tmp_path / "sw")
    assert (
        res.exit_code == 2
        and "constraint.method has no effect in a frontier sweep with options.eta" in res.output
    )
    assert not (tmp_path / "sw").exists()


# --------------------------------------------------------------------------------------------
# config.yaml reproduces the training (estimate-risk rewrites it with its overrides)


def riskrl(*args) -> subprocess.CompletedProcess:
    """The command in this process (Typer's runner: the CLI's own messages and exit codes, no
    start-up of a process for each)."""
    res = CliRunner().invoke(app, [str(a) for a in args])
    return subprocess.CompletedProcess(args, res.exit_code, res.stdout, res.stderr)


def hashes(run) -> dict[str, str]:
    files = [p for p in sorted(run.rglob("*")) if p.is_file()]
    return {str(p.relative_to(run)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def test_estimate_risk_keeps_config_yaml_reproducing_a_constrained_training(tmp_path, write_yaml):
    """train (constrained grid; train.max_steps = 4, so training episodes are capped and
    risk.timeout decides their cost), estimate-risk --set of keys training did not read,
    retrain from the run's config.yaml: the same files. An override of risk.timeout, which
    training read, is refused in one line (exit 2) and leaves the run as it was."""
    raw = constrained(QUICK_GRID)
    raw["train"].update(episodes=4000, seeds=2, max_steps=4)
    raw["risk"].update(episodes=1000, mc_episodes=1000, log_every=100)
    run, again = tmp_path / "run", tmp_path / "again"
    assert riskrl("train", write_yaml(raw), "--out", run).returncode == 0
    res = riskrl("estimate-risk", run, "--set", "risk.max_steps=7", "--set", "risk.mc_episodes=500")
    assert res.returncode == 0, res.stderr
    assert yaml.safe_load((run / io.CONFIG).read_text())["risk"]["max_steps"] == 7  # rewritten
    assert riskrl("train", run / io.CONFIG, "--out", again).returncode == 0
    for name in (io.MULTIPLIER_CSV, io.MULTIPLIER_SUMMARY_CSV, "train.csv", "policy.csv"):
        assert (run / name).read_bytes() == (again / name).read_bytes(), name
    with np.load(run / "q.npz") as a, np.load(again / "q.npz") as b:
        assert sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a)

    before = hashes(run)
    res = riskrl("estimate-risk", run, "--set", "risk.episodes=500", "--set", "risk.timeout=exclude")
    assert res.returncode == 2 and res.stdout == ""
    assert (
        res.stderr.startswith(
            "riskrl: error: --set risk.timeout=exclude: training of this constrained run read risk.timeout "
            "(the multiplier's cost rule)"
        )
        and f"{run / io.CONFIG}" in res.stderr
        and res.stderr.count("\n") == 1
    )
    assert hashes(run) == before and sorted(p.name for p in run.iterdir()) == sorted(before)
    # Overriding it with the value training read changes nothing: allowed.
    exp = io.read_config(run, ["risk.timeout=fail"])
    train_pipeline.refuse_trained_overrides(run, world_of(exp), ["risk.timeout=fail"])


def test_estimate_risk_refuses_the_rollout_cap_a_continuous_constrained_training_read(tmp_path, write_yaml):
    """The continuous world tracks each update's P_fail by rollouts capped at risk.max_steps:
    estimate-risk may not change it (a grid tracks exactly, uncapped: it may)."""
    raw = constrained(QUICK_CONTINUOUS, method="pid", eval_episodes=100, update_every=500)
    raw["train"].update(episodes=1000, seeds=1)
    raw["risk"].update(episodes=500, mc_episodes=500)
    run = tmp_path / "run"
    assert riskrl("train", write_yaml(raw), "--out", run).returncode == 0
    before = hashes(run)
    res = riskrl("estimate-risk", run, "--set", "risk.max_steps=7")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith(
        "riskrl: error: --set risk.max_steps=7: training of this constrained run read"
    )
    assert hashes(run) == before
    world = world_of(io.read_config(run))
    assert set(trained_risk_keys(world)) == {"risk.timeout", "risk.max_steps"}
    unconstrained = world_of(load_experiment(QUICK_CONTINUOUS))
    assert trained_risk_keys(unconstrained) == {}
