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


def test_the_example_uses_only_the_gymnasium_api():
    tree = ast.parse(EXAMPLE.read_text())
    riskrl_imports = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            riskrl_imports |= {a.name for a in node.names if a.name.startswith("riskrl")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("riskrl"):
            riskrl_imports.add(node.module)
    assert riskrl_imports == {"riskrl.gym"}


def test_the_example_trains_and_riskrl_evaluate_judges_it(tmp_path):
    pytest.importorskip("gymnasium")
    policy = tmp_path / "q_policy.npy"
    res = subprocess.run(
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
