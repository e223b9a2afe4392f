"""examples/: the Gymnasium Q-learning agent runs (small budget) and riskrl evaluate judges it."""

from __future__ import annotations

import ast
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from riskrl.base.config import load_experiment
from riskrl.cli import app
from riskrl.worlds import world_of
from tests.conftest import PAPER_GRID, ROOT

EXAMPLE = ROOT / "examples" / "q_learning_gym.py"


def _riskrl_imports(path) -> set[str]:
    """The riskrl modules a script imports."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("riskrl")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("riskrl"):
            found.add(node.module)
    return found


def test_the_example_uses_only_the_gymnasium_api():
    assert _riskrl_imports(EXAMPLE) == {"riskrl.gym"}


def test_the_example_trains_and_riskrl_evaluate_judges_it(tmp_path):
    pytest.importorskip("gymnasium")
    policy = tmp_path / "q_policy.npy"
    res = res_train = subprocess.run(
        [sys.executable, EXAMPLE, "--episodes", "1500", "--out", policy],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "saved the greedy policy" in res.stdout
    actions = np.load(policy)
    assert actions.shape == (64,)
    out = tmp_path / "eval"
    res = CliRunner().invoke(
        app, ["evaluate", str(PAPER_GRID), str(policy), "--out", str(out), "--set", "risk.mc_episodes=2000"]
    )
    assert res.exit_code == 0, res.output
    row = pd.read_csv(out / "evaluation.csv").iloc[0]
    exact = world_of(load_experiment(PAPER_GRID)).exact_values(actions[None], travel=True)
    assert row.p_fail_exact == exact["p_fail_exact"][0]
    assert row.p_fail_mc_low <= row.p_fail_mc <= row.p_fail_mc_high
    # It learned: deterministic (seed 0), the greedy policy of 1,500 episodes takes the East
    # route, exact P_fail 0.3468 (measured; 200 random policies, seed 0: P_fail 0.77 to 1.0).
    assert "1,500 episodes at eta = 15: 0.993 of them failed" in res_train.stdout
    assert row.p_fail_exact == pytest.approx(0.34677, abs=1e-5)
    assert row.travel_return_exact_uncapped == pytest.approx(-6.2541, abs=1e-4)
    assert row.travel_return_exact == exact["travel_return_exact_capped"][0]  # within 100 steps


PID_EXAMPLE = ROOT / "examples" / "pid_lagrangian_gym.py"


def _load_example(path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_pid_example_uses_only_the_gymnasium_api():
    assert _riskrl_imports(PID_EXAMPLE) == {"riskrl.gym", "riskrl.gym.safety"}


def test_the_pid_example_multiplier_is_riskrls_pid():
    """Two implementations of Stooke et al.'s PID Lagrangian written apart (the example's, in
    plain Python as a user would, and algorithms.multipliers.update): the same eta after each
    of 200 random batch costs (seed 3), gains chosen so that every term matters."""
    pytest.importorskip("gymnasium")
    from riskrl.algorithms.multipliers import MultiplierSpec, initial_state, update

    example = _load_example(PID_EXAMPLE)
    gains = {"kp": 7.0, "ki": 1.5, "kd": 30.0, "ema": 0.8, "d_delay": 4, "eta_max": 60.0}
    mine = example.PIDLagrangian(0.3, **gains)
    spec = MultiplierSpec(method="pid", **gains)
    state = initial_state(spec, 1)
    costs = np.random.default_rng(3).uniform(0.0, 0.8, size=200)
    etas = []
    for c in costs:
        state = update(spec, state, np.array([c]), np.array([0.3]))
        assert mine.update(float(c)) == pytest.approx(float(state.eta[0]), abs=1e-12)
        etas.append(mine.eta)
    assert 0.0 < max(etas) <= 60.0 and min(etas) < max(etas)


@pytest.mark.slow
def test_the_pid_example_trains_and_riskrl_evaluate_judges_it(tmp_path):
    """The README's run, deterministic: 50,000 episodes at limit 0.40, seed 0 (the example's
    defaults, ~8 s): eta ends at 18.3, exact P_fail 0.338, travel return -6.04 (the README's
    rounding; J* = -4.34 is tests/test_tune.py's optimum)."""
    pytest.importorskip("gymnasium")
    policy = tmp_path / "pid_policy.npy"
    args = ["--episodes", "50000", "--limit", "0.4", "--seed", "0", "--out", policy]
    res = subprocess.run(
        [sys.executable, PID_EXAMPLE, *args],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "eta after 50 updates:" in res.stdout and res.stdout.split("\n")[0].endswith(", 18.3 (last five)")
    actions = np.load(policy)
    out = tmp_path / "eval"
    res = CliRunner().invoke(
        app, ["evaluate", str(PAPER_GRID), str(policy), "--method", "exact", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    row = pd.read_csv(out / "evaluation.csv").iloc[0]
    exact = world_of(load_experiment(PAPER_GRID)).exact_values(actions[None], travel=True)
    assert row.p_fail_exact_uncapped == exact["p_fail_exact_uncapped"][0]
    assert round(row.p_fail_exact_uncapped, 3) == 0.338
    assert round(exact["travel_return_exact"][0], 2) == -6.04


SAC_EXAMPLE = ROOT / "examples" / "sb3_sac_continuous.py"


def test_the_sac_example_uses_only_the_gymnasium_api():
    """examples/sb3_sac_continuous.py knows riskrl only as Gymnasium ids (runs without sb3)."""
    assert _riskrl_imports(SAC_EXAMPLE) == {"riskrl.gym"}


@pytest.mark.sb3
def test_the_sac_example_trains_and_riskrl_evaluate_judges_it(tmp_path):
    """Only where the sb3 extra is installed (skipped otherwise; never a test dependency): 300
    SAC steps on riskrl/Continuous-v0 of quick-continuous-ac.yaml (Box(-pi, pi, (1,))), the zip
    judged by riskrl evaluate at eta 70 (500 Monte Carlo episodes, the DP model at 120 cells): a
    valid row with a Wilson interval, the agent's DP values beside the DP optimum over 64
    headings (whose J no cell policy beats)."""
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("gymnasium")
    model = tmp_path / "sac.zip"
    args = ["--timesteps", "300", "--out", model, "--evaluate", "--mc-episodes", "500"]
    res = subprocess.run(
        [sys.executable, SAC_EXAMPLE, *args], capture_output=True, text=True, cwd=ROOT, timeout=600
    )
    assert res.returncode == 0, res.stderr
    assert "trained SAC for 300 steps" in res.stdout and "SAC, Monte Carlo (500 episodes)" in res.stdout
    assert "SAC, DP model (120 cells per axis)" in res.stdout and "DP optimum over 64 headings" in res.stdout
    row = pd.read_csv(tmp_path / "sac-evaluate" / "evaluation.csv").iloc[0]
    assert row.policy_kind == "callable" and row.mc_episodes == 500 and row.eta == 70
    assert row.p_fail_mc_low <= row.p_fail_mc <= row.p_fail_mc_high
    assert row.lagrangian_dp_optimal_uncapped >= row.lagrangian_dp_uncapped - 1e-6
