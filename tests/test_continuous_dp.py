"""DP reference for continuous worlds (riskrl.exact.continuous_dp)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm
from typer.testing import CliRunner

from riskrl.algorithms.common import RewardSpec
from riskrl.base.config import validate
from riskrl.cli import app
from riskrl.envs.continuous import ACTIONS, CELL_SAFE
from riskrl.exact.continuous_dp import (
    ContinuousReference,
    evaluate_dp,
    interval_masses,
    mc_cell_policy,
)
from riskrl.worlds import world_of


def continuous_raw(**env) -> dict:
    """The paper's Section III domain (reference README), eta 15 and 70."""
    return {
        "name": "paper-continuous-test",
        "env": {
            "type": "continuous",
            "box": [0.1, 0.1, 0.7, 0.7],
            "obstacles": [[0.2, 0.2, 0.4, 0.6]],
            "goals": [[0.2, 0.1, 0.3, 0.2]],
            "start": [0.25, 0.65],
            "step": [0.1, 0.1],
            "noise_std": float(np.sqrt(0.0005)),
            **env,
        },
        "rewards": {"step_cost": 1.0, "goal_reward": 5.0, "eta": [15.0, 70.0]},
        "train": {"algorithm": "sarsa", "episodes": 1000, "seeds": 1, "log_every": 100},
        "risk": {"episodes": 0, "max_steps": 100, "mc_episodes": 20000},
    }


@pytest.fixture(scope="module")
def paper():
    return validate(continuous_raw(), "paper-continuous")


def test_interval_masses():
    edges = np.linspace(0.0, 1.0, 11)
    m = interval_masses(np.array([0.5, 0.02]), edges, 0.05)
    assert m[0, 4] == pytest.approx(norm.cdf(0.0) - norm.cdf(-2.0), abs=1e-12)
    assert m[1].sum() == pytest.approx(norm.cdf(0.98 / 0.05) - norm.cdf(-0.02 / 0.05), abs=1e-12)
    np.testing.assert_array_equal(interval_masses(np.array([0.55]), edges, 0.0)[0], np.eye(10)[5])


def test_noise_free_corridor_is_exact():
    """Zero noise, no obstacle: from (0.15, 0.45) the goal [0.6, 0.7] x [0.1, 0.7] is 5 E-steps
    away; the DP must take them (P_fail 0, 5 steps), and Monte Carlo must agree exactly.
    """
    raw = continuous_raw(
        box=[0.1, 0.1, 0.7, 0.7],
        obstacles=[],
        goals=[[0.6, 0.1, 0.7, 0.7]],
        start=[0.15, 0.45],
        noise_std=0.0,
    )
    exp = validate(raw, "corridor")
    ref = ContinuousReference.build(world_of(exp).model, 12)
    sol = ref.solve(exp.rewards.step_cost, exp.rewards.goal_reward, 10.0)
    assert sol.start_action == 3  # E
    dp = evaluate_dp(ref.grid, ref.kernel, sol)
    assert dp["p_fail_dp"] == pytest.approx(0.0, abs=1e-12)
    assert dp["steps_dp"] == pytest.approx(5.0, abs=1e-12)
    assert sol.q_start.max() == pytest.approx(-5.0 + 5.0, abs=1e-9)
    mc = mc_cell_policy(ref.grid.model, sol, RewardSpec(1.0, 5.0), 1000, 100, 0)
    assert mc["p_fail"] == 0.0 and mc["steps"] == 5.0 and mc["travel_return"] == 0.0


def test_cell_kinds_follow_geometry(paper):
    ref = ContinuousReference.build(world_of(paper).model, 60)
    cx, cy = ref.grid.centres()
    i, j = np.searchsorted(cx, 0.3), np.searchsorted(cy, 0.4)  # inside the obstacle
    assert ref.grid.kind[i, j] != CELL_SAFE
    assert ref.grid.kind[np.searchsorted(cx, 0.55), np.searchsorted(cy, 0.4)] == CELL_SAFE


def test_resolution_convergence(paper):
    """Halving the cell size from 60 to 120 cells per axis changes the DP model's P_fail from I
    by < 0.01 at eta = 15 and 70 (deterministic; measured ~0.006). Default resolution is 120.
    """
    for eta in (15.0, 70.0):
        p = []
        for n in (60, 120):
            ref = ContinuousReference.build(world_of(paper).model, n)
            sol = ref.solve(paper.rewards.step_cost, paper.rewards.goal_reward, eta)
            p.append(evaluate_dp(ref.grid, ref.kernel, sol)["p_fail_dp"])
        assert abs(p[0] - p[1]) < 0.01, (eta, p)


def test_east_reference_safer_than_paper(paper):
    """eta = 70 at resolution 60: the DP policy goes East and, in the true dynamics (20,000 MC
    episodes, master seed 0, 95% Wilson interval), has P_fail ~0.29, far below the paper's
    learned ~0.48; Monte Carlo and the DP model agree within 0.015 (discretisation + noise).
    """
    ref = ContinuousReference.build(world_of(paper).model, 60)
    sol = ref.solve(paper.rewards.step_cost, paper.rewards.goal_reward, 70.0)
    row = world_of(paper).optimal_row(ref, sol)
    assert row["start_action"] == "E"
    assert row["p_fail_high"] < 0.33
    assert row["p_fail_low"] > 0.25
    assert abs(row["p_fail"] - row["p_fail_dp"]) < 0.015
    assert row["mc_episodes"] == 20000


def test_solve_cli_continuous(write_yaml, tmp_path):
    exp_file = write_yaml(continuous_raw())
    out = tmp_path / "c"
    args = ["solve", str(exp_file), "--resolution", "24", "--eta-max", "30", "--out", str(out)]
    res = CliRunner().invoke(app, [*args, "--set", "risk.mc_episodes=2000"])
    assert res.exit_code == 0, res.output
    opt = pd.read_csv(out / "optimal.csv")
    assert list(opt["eta"]) == [15.0, 70.0] and (opt["resolution"] == 24).all()
    assert (opt["p_fail_low"] <= opt["p_fail"]).all() and (opt["p_fail"] <= opt["p_fail_high"]).all()
    bp = pd.read_csv(out / "breakpoints.csv")
    assert bp["eta_low"].iloc[0] == 0.0 and bp["eta_high"].iloc[-1] == 30.0
    assert (bp["eta_low"].iloc[1:].to_numpy() == bp["eta_high"].iloc[:-1].to_numpy()).all()
    assert (out / "eta_step.png").exists()
    bad = CliRunner().invoke(app, ["solve", str(exp_file), "--delta", "0.3", "--out", str(tmp_path / "d")])
    assert bad.exit_code == 2 and "--delta" in bad.output
    assert not (tmp_path / "d").exists()


def test_cell_policy_mc_matches_tile_policy_mc(paper):
    """The DP policy written as one-hot tile weights (tiles = DP cells) and rolled out by the
    learners' own Monte Carlo kernel (algorithms.mc.mc_continuous, its own stream) agrees with
    mc_cell_policy: 20,000 episodes each, |difference in P_fail| < 4 combined standard errors.
    """
    import dataclasses
    import math

    from riskrl.algorithms.features import TILE, FeatureSpec
    from riskrl.algorithms.mc import mc_continuous
    from riskrl.base import rng as rngmod

    n = 60
    ref = ContinuousReference.build(world_of(paper).model, n)
    sol = ref.solve(paper.rewards.step_cost, paper.rewards.goal_reward, 70.0)
    box = ref.grid.model.box
    hx, hy = (box[2] - box[0]) / n, (box[3] - box[1]) / n
    i0 = int(math.floor((paper.env.start[0] - box[0]) / hx))
    j0 = int(math.floor((paper.env.start[1] - box[1]) / hy))
    # The tile policy acts at I as I's cell does; make the cell policy do the same.
    sol = dataclasses.replace(sol, start_action=int(sol.policy[i0, j0]))
    spec = FeatureSpec(TILE, box[0], box[1], hx, hy, n + 1, n + 1, 1, 1, (n + 1) ** 2, 1.0)
    w = np.zeros((1, 4, (n + 1) ** 2))
    full = np.zeros((n + 1, n + 1), dtype=np.int64)
    full[:n, :n] = sol.policy
    w[0, full.ravel(), np.arange((n + 1) ** 2)] = 1.0
    episodes = 20000
    theirs = mc_continuous(
        ref.grid.model,
        spec,
        w,
        RewardSpec(1.0, 5.0),
        episodes,
        100,
        rngmod.stream_states(7, np.arange(1), rngmod.PHASE_MC),
    )
    p_theirs = theirs.counts[0, 1] / episodes
    ours = mc_cell_policy(ref.grid.model, sol, RewardSpec(1.0, 5.0), episodes, 100, 0)
    p = 0.5 * (p_theirs + ours["p_fail"])
    se = math.sqrt(2 * p * (1 - p) / episodes)
    assert abs(p_theirs - ours["p_fail"]) < 4 * se, (p_theirs, ours["p_fail"])
    assert 0.2 < p < 0.4  # the East route, not a degenerate policy


def test_reference_breakpoints_finds_routes_between_sweep_points(paper):
    """Paper domain, resolution 60, a sweep of only the two etas 0 and 25 (N at 0, E at 25): the
    start action is S on ~[4.26, 5.90] and W on ~[5.90, 14.48] in between (direct DP solves at
    eta 5 and 10), so the sweep must report N, S, W, E in that order, with the W route's P_fail
    ~0.6 (not E's), and every row must carry the policy a direct DP solve finds inside it.
    """
    ref = ContinuousReference.build(world_of(paper).model, 60)
    bp = world_of(paper).dp_breakpoints(25.0, ref, n_eta=2)
    routes = bp["start_action"][bp["start_action"] != bp["start_action"].shift()]
    assert list(routes) == ["N", "S", "W", "E"]
    assert (bp["eta_low"].iloc[1:].to_numpy() == bp["eta_high"].iloc[:-1].to_numpy()).all()
    assert (np.diff(bp["p_fail"]) <= 1e-9).all()  # P_fail of the optimum is non-increasing in eta
    for eta, action in [(5.0, "S"), (10.0, "W"), (20.0, "E")]:
        sol = ref.solve(paper.rewards.step_cost, paper.rewards.goal_reward, eta)
        row = bp[(bp["eta_low"] <= eta) & (eta < bp["eta_high"])].iloc[0]
        assert row["start_action"] == action == ACTIONS[sol.start_action], (eta, row)
        assert row["p_fail"] == pytest.approx(evaluate_dp(ref.grid, ref.kernel, sol)["p_fail_dp"], abs=1e-6)
    w = bp[bp["start_action"] == "W"]
    assert 0.58 < w["p_fail"].min() and w["p_fail"].max() < 0.61
    assert w["eta_low"].min() == pytest.approx(5.9, abs=0.05)
    assert w["eta_high"].max() == pytest.approx(14.485, abs=0.01)


def test_the_dp_sweep_is_solved_once_per_reference_world_and_eta_max(monkeypatch):
    """ContinuousWorld.dp_sweep (the benchmark asks for it per world, Delta and tune run): two
    worlds that differ only in training options share one computation; another eta_max, step
    cost or noise is computed anew; a caller's change to the returned frame does not reach the
    next caller. Fails if the memo is keyed too loosely (wrong frames shared) or not at all."""
    from riskrl.base.config import load_experiment
    from riskrl.worlds import continuous as wc
    from tests.conftest import ROOT

    calls = []

    def fake(self, eta_max, ref, progress=None, n_eta=0):
        calls.append((self.exp.env.noise_std, self.exp.rewards.step_cost, eta_max))
        return pd.DataFrame({"p_fail": [0.5], "travel_return": [float(len(calls))]})

    monkeypatch.setattr(wc, "_SWEEPS", {})
    monkeypatch.setattr(wc.ContinuousWorld, "dp_breakpoints", fake)
    monkeypatch.setattr(wc.ContinuousWorld, "dp_reference", lambda self, resolution=None: None)
    exp = load_experiment(ROOT / "experiments" / "quick-continuous-ac.yaml")

    def world(**sets):
        raw = exp.model_dump()
        for key, value in sets.items():
            section, name = key.split("__")
            raw[section][name] = value
        return world_of(validate(raw, "test"))

    first = world().dp_sweep(200)
    first.loc[0, "p_fail"] = 9.0  # the caller's copy
    again = world(train__seeds=7).dp_sweep(200)
    assert len(calls) == 1 and again["p_fail"].tolist() == [0.5]
    world().dp_sweep(100)
    world(rewards__step_cost=2.0).dp_sweep(200)
    world(env__noise_std=0.05).dp_sweep(200)
    assert len(calls) == 4, calls
