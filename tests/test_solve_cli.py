"""`riskrl solve` and `riskrl frontier` as real commands, and their bad-input cases."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from riskrl.cli import app
from riskrl.pipelines.frontier import parse_etas
from tests.conftest import PAPER_GRID, grid_raw

cli = CliRunner()


def invoke(*args):
    return cli.invoke(app, [str(a) for a in args])


def test_solve_paper_grid(tmp_path):
    out = tmp_path / "solve"
    res = invoke("solve", PAPER_GRID, "--delta", 0.34, 0.4, 0.46, "--eta-max", 100, "--out", out)
    assert res.exit_code == 0, res.output  # its time (< 10 s asked) is measured in the README
    for name in (
        "optimal.csv",
        "optimal_policy.csv",
        "breakpoints.csv",
        "constrained.csv",
        "constrained_policy.csv",
        "eta_step.png",
        "exact_frontier.png",
        "config.yaml",
    ):
        assert (out / name).exists(), name
    bp = pd.read_csv(out / "breakpoints.csv")
    np.testing.assert_allclose(
        bp["eta_low"].iloc[1:], [1.531885, 3.304162, 26.513505, 45.189463, 49.311841], atol=1e-6
    )
    assert bp["eta_high"].iloc[-1] == 100
    opt = pd.read_csv(out / "optimal.csv").set_index("eta")
    assert opt.loc[15.0, "start_action"] == "W" and opt.loc[50.0, "start_action"] == "E"
    assert opt.loc[15.0, "p_fail"] == pytest.approx(0.46083, abs=5e-6)
    assert opt.loc[50.0, "p_fail"] == pytest.approx(0.33660, abs=5e-6)
    assert opt.loc[15.0, "q_start_W"] == pytest.approx(-9.6384, abs=5e-5)
    assert opt.loc[50.0, "q_start_E"] == pytest.approx(-22.9556, abs=5e-5)
    # The paper's eta = 50 sits 0.69 above the breakpoint 49.312.
    assert 50.0 - opt.loc[50.0, "eta_low"] == pytest.approx(0.688, abs=1e-3)
    con = pd.read_csv(out / "constrained.csv").set_index("delta")
    assert con["feasible"].all()
    assert round(con.loc[0.4, "travel_return"], 3) == -4.339
    assert round(con.loc[0.4, "eta_policy_travel_return"], 3) == -5.888
    pol = pd.read_csv(out / "constrained_policy.csv")
    probs = pol[["p_N", "p_W", "p_S", "p_E"]].to_numpy()
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-12)
    pol_opt = pd.read_csv(out / "optimal_policy.csv")
    assert list(pol_opt.columns) == ["eta", "seed", "row", "col", "action"]


def test_solve_infeasible_delta(tmp_path):
    out = tmp_path / "s"
    res = invoke("solve", PAPER_GRID, "--delta", 0.1, "--out", out)
    assert res.exit_code == 0, res.output
    con = pd.read_csv(out / "constrained.csv")
    assert not con["feasible"].iloc[0]
    assert con["min_p_fail"].iloc[0] == pytest.approx(0.336397, abs=1e-6)
    assert "infeasible" in res.output


@pytest.mark.parametrize(
    "args, message",
    [
        (["--delta", "1.5"], "--delta 1.5"),
        (["--delta", "0.3", "abc"], "not a number"),
        (["stray"], "unexpected argument"),
        (["--eta-max", "-1"], "--eta-max"),
        (["--resolution", "50"], "--resolution"),
    ],
)
def test_solve_bad_input(tmp_path, args, message):
    out = tmp_path / "s"
    res = invoke("solve", PAPER_GRID, *args, "--out", out)
    assert res.exit_code == 2, res.output
    assert message in res.output
    assert not out.exists()
    assert not list(tmp_path.glob(".s.partial*"))


def test_solve_missing_file(tmp_path):
    res = invoke("solve", tmp_path / "nope.yaml", "--out", tmp_path / "s")
    assert res.exit_code == 2 and "no such experiment file" in res.output


def test_parse_etas():
    assert parse_etas("0:200:41")[:3] == [0.0, 5.0, 10.0]
    assert len(parse_etas("0:200:41")) == 41
    assert parse_etas("5,10,20,50") == [5.0, 10.0, 20.0, 50.0]
    assert parse_etas("7") == [7.0]
    for bad in ("1:2", "a,b", "-1,2", "5,5", "3:1:4", "0:1:0", ""):
        with pytest.raises(ValueError):
            parse_etas(bad)


def test_frontier_tiny(write_yaml, tmp_path):
    exp_file = write_yaml(grid_raw())
    out = tmp_path / "front"
    res = invoke("frontier", exp_file, "--eta", "0,2,10", "--out", out)
    assert res.exit_code == 0, res.output
    df = pd.read_csv(out / "frontier.csv")
    cols = ["eta", "seed", "p_fail_mc", "p_fail_mc_low", "p_fail_mc_high", "travel_return_mc", "steps_mc"]
    assert set(cols) <= set(df.columns)
    assert sorted(df["eta"].unique()) == [0.0, 2.0, 10.0]
    assert len(df) == 3 * 2  # 3 etas x 2 seeds
    assert (df["p_fail_mc_low"] <= df["p_fail_mc"]).all() and (df["p_fail_mc"] <= df["p_fail_mc_high"]).all()
    assert (out / "frontier.png").exists() and (out / "breakpoints.csv").exists()


def test_frontier_bad_eta(write_yaml, tmp_path):
    exp_file = write_yaml(grid_raw())
    out = tmp_path / "front"
    res = invoke("frontier", exp_file, "--eta", "0:10", "--out", out)
    assert res.exit_code == 2 and "START:STOP:COUNT" in res.output
    assert not out.exists()
