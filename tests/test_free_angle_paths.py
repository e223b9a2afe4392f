"""The paths figure of a free-heading run (``report.continuous_paths``): the DP optimum's
noise-free path (``cell_policy_path``: I's start action, then each cell's action, the noise-free
step) beside the seeds' mean-heading paths. Deterministic (no sampling): no tolerances beyond
float round-off."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL
from riskrl.base.config import validate
from riskrl.cli import app
from riskrl.envs.continuous import build_continuous
from riskrl.report.continuous_paths import cell_policy_path, dp_paths
from riskrl.report.data import load_run
from riskrl.worlds import world_of
from tests.test_continuous import paper_raw


def open_box(actions: dict, goal=(0.5, 0.9, 0.6, 1.0), start=(0.05, 0.05)) -> dict:
    """The unit box without obstacles, steps of 0.1, one goal."""
    raw = paper_raw()
    raw["name"] = "open-box"
    raw["env"] = {
        "type": "continuous",
        "box": [0.0, 0.0, 1.0, 1.0],
        "obstacles": [],
        "goals": [list(goal)],
        "start": list(start),
        "step": [0.1, 0.1],
        "noise_std": 0.02,
        "actions": actions,
    }
    raw["features"] = None
    if actions["type"] == "continuous":
        raw["train"]["algorithm"] = "actor_critic"
        raw["train"]["actor_critic"] = {"std": 0.5, "actor_ratio": 0.05}
    return raw


def test_the_path_takes_the_start_action_then_each_cells_action():
    """4 headings (E, N, W, S) on a 10 x 10 grid of 0.1 cells: every cell says E but column 5
    says N and cell (0, 0), I's own, says S. From I = (0.05, 0.05) the start action E, east to
    x = 0.55 (5 steps), then north to the goal at (0.55, 0.95) (9 steps). An off-by-one cell
    index turns a column early (and misses the goal); I's cell's S instead of the start action
    leaves the box at once."""
    model = build_continuous(validate(open_box({"type": "headings", "count": 4}), "x").env)
    policy = np.zeros((10, 10), dtype=np.int64)  # [i, j]: i along x
    policy[5, :] = 1
    policy[0, 0] = 3
    pts, outcome = cell_policy_path(model, policy, 0, 100)
    want = [(0.05 + 0.1 * k, 0.05) for k in range(6)] + [(0.55, 0.05 + 0.1 * k) for k in range(1, 10)]
    assert outcome == OUTCOME_GOAL
    np.testing.assert_allclose(pts, want, atol=1e-12)
    # The cap: 3 steps taken, still in the safe set.
    pts, outcome = cell_policy_path(model, policy, 0, 3)
    assert len(pts) == 4 and outcome not in (OUTCOME_GOAL, OUTCOME_FAIL)


def test_the_dp_path_on_an_open_box_reaches_the_goal_by_the_reference_moves():
    """A free angle's DP over 8 reference headings (24 cells per axis, eta 15): its noise-free
    path from (0.1, 0.1) reaches the goal [0.8, 1]^2 in at most 12 steps (10 diagonal steps of
    length 0.1 are the least), each step one of the 8 moves."""
    raw = open_box(
        {"type": "continuous", "reference_headings": 8}, goal=(0.8, 0.8, 1.0, 1.0), start=(0.1, 0.1)
    )
    world = world_of(validate(raw, "x"))
    ref = world.dp_reference(24)
    sol = ref.solve(1.0, 5.0, 15.0)
    moves = ref.grid.model.moves
    assert moves.shape == (8, 2)
    pts, outcome = cell_policy_path(ref.grid.model, sol.policy, sol.start_action, 100)
    assert outcome == OUTCOME_GOAL
    assert 10 <= len(pts) - 1 <= 12
    steps = np.diff(pts, axis=0)
    assert all(np.abs(moves - s).max(axis=1).min() < 1e-12 for s in steps)


@pytest.mark.parametrize("speed", [False, True], ids=["angle", "angle-speed"])
def test_report_of_a_free_angle_run_draws_the_dp_optimums_path(tmp_path, monkeypatch, speed):
    """quick-continuous-ac.yaml at 2 seeds x 300 episodes, 8 reference headings (with a speed
    factor: 8 x 2 moves), the DP at 30 cells per axis (the figure's 120 take seconds): riskrl
    report writes paths_noise_free.png, says it solves the DP, and the figure's DP path at each
    eta is cell_policy_path of the reference's solution there."""
    from riskrl.report import continuous_paths
    from tests.conftest import ROOT

    monkeypatch.setattr(continuous_paths, "RESOLUTION", 30)

    out = tmp_path / "run"
    sets = ["train.episodes=300", "train.seeds=2", "risk.mc_episodes=100", "env.actions.reference_headings=8"]
    if speed:
        sets += ["env.actions.speed=true", "env.actions.reference_speeds=2"]
    cli = CliRunner()
    args = [a for s in sets for a in ("--set", s)]
    res = cli.invoke(
        app, ["train", str(ROOT / "experiments" / "quick-continuous-ac.yaml"), "--out", str(out), *args]
    )
    assert res.exit_code == 0, res.output
    res = cli.invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    assert "the DP optimum's path at eta = 70" in res.output
    assert (out / "figures" / "paths_noise_free.png").stat().st_size > 10_000
    data = load_run(out)
    got = dp_paths(data)
    ref = data.world.dp_reference(30)
    assert ref.grid.model.moves.shape == (16 if speed else 8, 2)
    assert [d["eta"] for d in got] == [15.0, 70.0]
    for d in got:
        sol = ref.solve(1.0, 5.0, d["eta"])
        pts, outcome = cell_policy_path(ref.grid.model, sol.policy, sol.start_action, data.exp.risk.max_steps)
        np.testing.assert_array_equal(d["points"], pts)
        assert d["outcome"] == outcome == OUTCOME_GOAL
        assert d["p_fail_dp"] == ref.evaluate(sol)["p_fail_dp"]
