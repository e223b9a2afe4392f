"""The CLI on tiny configs: real commands, run-directory contents, and every bad-input case."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from riskrl.cli import app
from riskrl.pipelines import train as train_pipeline
from tests.conftest import grid_raw

cli = CliRunner()


def invoke(*args):
    return cli.invoke(app, [str(a) for a in args])


@pytest.fixture
def exp_file(write_yaml):
    return write_yaml(grid_raw())


def test_help_and_version():
    res = invoke("--help")
    assert res.exit_code == 0
    for cmd in ("train", "estimate-risk", "run"):
        assert cmd in res.output
    assert "Override a config key" in invoke("train", "--help").output
    assert invoke("--version").output.strip().startswith("riskrl ")


def test_risk_summary_interval_is_the_95_percent_wilson_interval_of_its_counts(exp_file, tmp_path):
    """The interval columns of risk_summary.csv, recomputed independently from the counts in the
    same file (k = p_fail_mc * mc_episodes failures of n = mc_episodes) by
    ``scipy.stats.binomtest(k, n).proportion_ci(0.95, method="wilson")``: equal to a relative
    1e-12 (deterministic: master seed 3, 6 policies x 300 MC episodes, P_fail ~0.2 each, where
    the 95% interval is ~0.09 wide and a 50% one ~0.03)."""
    from scipy import stats

    out = tmp_path / "run"
    res = invoke("run", exp_file, "--out", out, "--set", "train.seeds=6", "--set", "risk.mc_episodes=300")
    assert res.exit_code == 0, res.output
    summary = pd.read_csv(out / "risk_summary.csv")
    assert len(summary) == 6 and (summary["mc_episodes"] == 300).all()
    k = summary["p_fail_mc"] * summary["mc_episodes"]
    np.testing.assert_allclose(k, k.round(), atol=1e-9)
    assert (k > 10).all()  # interior counts: the interval is not clipped at 0 or 1
    for row, fails in zip(summary.itertuples(), k.round().astype(int), strict=True):
        ci = stats.binomtest(fails, int(row.mc_episodes)).proportion_ci(0.95, method="wilson")
        np.testing.assert_allclose([row.p_fail_mc_low, row.p_fail_mc_high], [ci.low, ci.high], rtol=1e-12)


def test_train_then_estimate_risk(exp_file, tmp_path):
    out = tmp_path / "run"
    res = invoke("train", exp_file, "--out", out, "--set", "train.seeds=3")
    assert res.exit_code == 0, res.output
    for name in ("config.yaml", "manifest.json", "train.csv", "policy.csv", "q.npz"):
        assert (out / name).exists(), name
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["train"]["seeds"] == 3 and config["risk"]["schedule"]["type"] == "harmonic"
    train = pd.read_csv(out / "train.csv")
    assert list(train.columns[:12]) == [
        "eta",
        "seed",
        "episode",
        "goal_frac",
        "fail_frac",
        "timeout_frac",
        "mean_steps",
        "mean_return",
        "q_start_N",
        "q_start_W",
        "q_start_S",
        "q_start_E",
    ]
    assert len(train) == 3 * 200 // 20
    np.testing.assert_allclose(train[["goal_frac", "fail_frac", "timeout_frac"]].sum(axis=1), 1.0)
    policy = pd.read_csv(out / "policy.csv")
    assert set(policy.columns) == {"eta", "seed", "row", "col", "action"}
    assert len(policy) == 3 * 2  # two non-terminal cells in the corridor, three seeds

    res = invoke("estimate-risk", out, "--set", "risk.mc_episodes=300")
    assert res.exit_code == 0, res.output
    summary = pd.read_csv(out / "risk_summary.csv")
    assert (summary["mc_episodes"] == 300).all()
    for col in (
        "start_action",
        "p_fail_td",
        "p_fail_mc",
        "p_fail_mc_low",
        "p_fail_mc_high",
        "p_timeout_mc",
        "p_fail_exact",
    ):
        assert summary[col].notna().all(), col
    assert (summary["p_fail_mc_low"] <= summary["p_fail_mc"]).all()
    assert (summary["p_fail_mc"] <= summary["p_fail_mc_high"]).all()
    risk = pd.read_csv(out / "risk.csv")
    assert list(risk.columns) == ["eta", "seed", "episode", "p_fail_td"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["phases"]) == {"train", "risk"}
    assert manifest["phases"]["train"]["env_steps"] == int((train["mean_steps"] * 20).round().sum())
    assert len(manifest["seeds"]) == 3
    assert yaml.safe_load((out / "config.yaml").read_text())["risk"]["mc_episodes"] == 300

    # Rerunning one method keeps the others' earlier results while their settings are unchanged...
    before = pd.read_csv(out / "risk_summary.csv")
    res = invoke("estimate-risk", out, "--method", "td", "--set", "risk.episodes=100")
    assert res.exit_code == 0, res.output
    summary = pd.read_csv(out / "risk_summary.csv")
    pd.testing.assert_series_equal(summary["p_fail_mc"], before["p_fail_mc"])
    pd.testing.assert_series_equal(summary["p_fail_exact"], before["p_fail_exact"])
    assert not np.allclose(summary["p_fail_td"], before["p_fail_td"])  # TD rerun on 100 episodes
    # ... and drops them, saying so, when a setting they depend on changed.
    res = invoke("estimate-risk", out, "--method", "td", "--set", "risk.max_steps=5")
    assert res.exit_code == 0 and "earlier mc results dropped: risk.max_steps changed" in res.output
    summary = pd.read_csv(out / "risk_summary.csv")
    assert summary["p_fail_td"].notna().all() and summary["p_fail_mc"].isna().all()
    assert summary["p_fail_exact"].isna().all()
    res = invoke("estimate-risk", out, "--method", "mc")
    assert res.exit_code == 0 and (out / "risk.csv").exists()  # TD's trace is kept
    assert pd.read_csv(out / "risk_summary.csv")["p_fail_td"].notna().all()


def test_run_directory_is_never_overwritten_without_force(exp_file, tmp_path):
    out = tmp_path / "run"
    assert invoke("train", exp_file, "--out", out).exit_code == 0
    stamp = (out / "train.csv").stat().st_mtime_ns
    res = invoke("train", exp_file, "--out", out)
    assert res.exit_code == 2 and "already exists" in res.output
    assert (out / "train.csv").stat().st_mtime_ns == stamp
    assert invoke("train", exp_file, "--out", out, "--force", "--set", "train.seeds=1").exit_code == 0
    assert pd.read_csv(out / "train.csv")["seed"].nunique() == 1
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_interrupted_run_leaves_nothing(exp_file, tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("riskrl.pipelines.train.train_runs", interrupted)
    res = invoke("train", exp_file, "--out", tmp_path / "run")
    assert res.exit_code == 130
    assert list(tmp_path.iterdir()) == [exp_file]


BAD_CASES = {
    "unknown key": ({"train.foo": 1}, "train.foo: unknown key"),
    "wrong type": ({"train.episodes": "many"}, "train.episodes"),
    "probability above 1": ({"env.success_prob": 1.5}, "env.success_prob"),
    "probability below 0": ({"env.success_prob": -0.1}, "env.success_prob"),
    "no start": ({"env.layout": "#..G#"}, "env.layout: has no start"),
    "two starts": ({"env.layout": "#SSG#"}, "2 starts"),
    "ragged layout": ({"env.layout": "#S.G#\n##"}, "ragged"),
    "start on unsafe cell": (
        {"env.layout": "#..G#", "env.start": [0, 0]},
        "env.start: [0, 0] is an unsafe cell",
    ),
    "negative episodes": ({"train.episodes": -1}, "train.episodes"),
    "negative eta": ({"rewards.eta": [-1.0]}, "rewards.eta[0]"),
    "negative TD episodes": ({"risk.episodes": -3}, "risk.episodes"),
    "unknown timeout": ({"risk.timeout": "maybe"}, "risk.timeout"),
    "missing env": ({"env": None}, "env"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_config_is_one_line_exit_2_no_directory(case, write_yaml, tmp_path):
    changes, expected = BAD_CASES[case]
    raw = grid_raw()
    for key, value in changes.items():
        node = raw
        *parents, last = key.split(".")
        for p in parents:
            node = node[p]
        node[last] = value
    path = write_yaml(raw)
    res = invoke("train", path, "--out", tmp_path / "run")
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert str(path) in lines[0] and expected in lines[0], lines[0]
    assert not (tmp_path / "run").exists()


def test_malformed_yaml_and_bad_paths(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nenv: [1,\n")
    res = invoke("train", bad, "--out", tmp_path / "run")
    assert res.exit_code == 2 and "malformed YAML" in res.output and str(bad) in res.output
    res = invoke("train", tmp_path / "missing.yaml")
    assert res.exit_code == 2 and "no such experiment file" in res.output
    res = invoke("estimate-risk", tmp_path / "norun")
    assert res.exit_code == 2 and "no such run directory" in res.output
    (tmp_path / "empty").mkdir()
    res = invoke("estimate-risk", tmp_path / "empty")
    assert res.exit_code == 2 and "not a run directory" in res.output
    assert not (tmp_path / "run").exists()


def test_bad_overrides_and_methods(exp_file, tmp_path):
    res = invoke("train", exp_file, "--set", "train.episodes")
    assert res.exit_code == 2 and "KEY=VALUE" in res.output
    out = tmp_path / "run"
    assert invoke("train", exp_file, "--out", out).exit_code == 0
    res = invoke("estimate-risk", out, "--method", "magic")
    assert res.exit_code == 2 and "--method magic" in res.output
    res = invoke("estimate-risk", out, "--set", "train.episodes=5")
    assert res.exit_code == 2 and "risk.*" in res.output
    res = invoke("estimate-risk", out, "--set", "risk.timeout=never")
    assert res.exit_code == 2 and "risk.timeout" in res.output and "config.yaml" in res.output
    assert not (out / "risk_summary.csv").exists()


def test_console_script_prints_no_traceback(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "riskrl.cli", "train", str(tmp_path / "nope.yaml")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert "Traceback" not in res.stderr and res.stderr.count("\n") == 1


def test_force_never_deletes_a_directory_riskrl_did_not_write(exp_file, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("precious")
    res = invoke("train", exp_file, "--out", out, "--force")
    assert res.exit_code == 2 and "not written by riskrl" in res.output
    assert (out / "notes.txt").read_text() == "precious" and len(list(out.iterdir())) == 1
    res = invoke("train", exp_file, "--out", exp_file)
    assert res.exit_code == 2 and "not a directory" in res.output and "--force" not in res.output


def test_commands_refuse_directories_that_are_not_runs(exp_file, tmp_path):
    solve_like = tmp_path / "solve"
    solve_like.mkdir()
    (solve_like / "config.yaml").write_text((exp_file).read_text())
    for args in (("estimate-risk", solve_like), ("report", solve_like)):
        res = invoke(*args)
        assert res.exit_code == 2 and "no manifest.json" in res.output, args
    assert sorted(p.name for p in solve_like.iterdir()) == ["config.yaml"]


def test_non_finite_numbers_and_set_keys_are_named(exp_file, tmp_path):
    res = invoke("train", exp_file, "--set", "rewards.eta=.inf", "--out", tmp_path / "r")
    assert res.exit_code == 2 and "--set rewards.eta[0]" in res.output and "finite" in res.output
    res = invoke("train", exp_file, "--set", "env.success_prob=.nan", "--out", tmp_path / "r")
    assert res.exit_code == 2 and "--set env.success_prob" in res.output
    res = invoke("train", exp_file, "--set", "train.bogus=3", "--out", tmp_path / "r")
    assert res.exit_code == 2 and "--set train.bogus: unknown key" in res.output
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    "args", [["train", "x.yaml", "--threads", "0"], ["solve", "x.yaml", "--delta", "abc"], ["bogus"]]
)
def test_usage_errors_are_one_line_from_the_console_script(args):
    res = subprocess.run([sys.executable, "-m", "riskrl.cli", *args], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.startswith("riskrl: error: ") and res.stderr.count("\n") == 1, res.stderr


def test_run_interrupted_in_the_risk_phase_says_what_is_kept(exp_file, tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_pipeline, "estimate_risk", interrupted)
    res = invoke("run", exp_file, "--out", tmp_path / "run")
    assert res.exit_code == 130
    assert "training is complete" in res.output and "riskrl estimate-risk" in res.output
    assert (tmp_path / "run" / "manifest.json").exists()
    assert not (tmp_path / "run" / "risk_summary.csv").exists()
