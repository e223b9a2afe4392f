"""``riskrl evaluate --method dp`` of heading-angle policies (``worlds.angle_dp``): the policy in
the DP model and the free angle's DP optimum over its ``reference_headings`` K headings."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from riskrl.cli import app
from riskrl.worlds.angle_dp import heading_moves, move_dp_values
from riskrl.worlds.continuous_eval import dp_values
from riskrl.worlds.foreign import Selection
from tests.test_angle_policies import POL, corridor_raw, lattice_csv, world_of_raw

RES = 30  # cells per axis of the DP grid in the direct tests (the CLI's is 120)
quiet = lambda _: None  # noqa: E731


def angle_world(headings: int = 8, **risk):
    raw = corridor_raw()
    raw["env"]["actions"]["reference_headings"] = headings
    raw["risk"].update(risk)
    return world_of_raw(raw)


def test_a_constant_angle_in_the_dp_model_is_the_compass_action():
    """pi/2, pi, -pi/2, 0 at every cell (callables) in the free-angle corridor against the compass
    corridor's N, W, S, E (``continuous_eval.dp_values``, the K-action ``evaluate_dp``) on the
    same 30 x 30 grid: every DP column equal within 1e-12 (the moves differ by cos(pi / 2) ~
    6e-17). Fails if the angle world's grid, start move or column names differ."""
    angle, compass = angle_world(), world_of_raw(corridor_raw({"type": "compass"}))
    for k, name in enumerate(("north", "west", "south", "east")):
        pol = angle.foreign.read_policy(POL + name, Selection())
        got = move_dp_values(
            angle, lambda s, pol=pol: heading_moves(angle.model.step, _angles(pol, s)), math.nan, quiet, RES
        )
        want = dp_values(compass, compass.foreign.read_policy(f"{POL}compass_{k}", Selection()), quiet, RES)
        assert list(got) == list(want)
        for key, value in want.items():
            assert got[key] == pytest.approx(value, abs=1e-12), (name, key, got[key], value)
    assert 0.05 < want["p_fail_dp"] < 0.5  # east: informative


def _angles(pol, states):
    from riskrl.worlds.angle_eval import angles_of

    return angles_of(pol, states)


def test_the_optimum_is_the_k_heading_worlds_and_the_optimal_policy_reaches_it():
    """At eta 15 with 8 reference headings: the optimum's uncapped J equals value iteration's
    V(I) of the 8-heading world (1e-6: its tolerance), and a callable acting as that optimum
    (its heading's angle at each cell centre, its start heading at I exactly) has the optimum's
    own P_fail and J (1e-9); to_goal, a worse policy, has a lower J. Fails if the optimum is
    solved at another eta, over other headings, or the policy's J is not travel - eta P_fail."""
    world, eta = angle_world(8), 15.0
    ref = world.dp_reference(RES)
    rw = world.exp.rewards
    sol = ref.solve(rw.step_cost, rw.goal_reward, eta)
    cx, cy = ref.grid.centres()
    hx, hy = cx[1] - cx[0], cy[1] - cy[0]

    def optimal(states):
        i = np.clip(np.floor((states[:, 0] - ref.grid.edges_x[0]) / hx).astype(int), 0, RES - 1)
        j = np.clip(np.floor((states[:, 1] - ref.grid.edges_y[0]) / hy).astype(int), 0, RES - 1)
        k = sol.policy[i, j]
        k[np.all(states == world.model.start, axis=1)] = sol.start_action
        return heading_moves(world.model.step, 2 * math.pi * k / 8)

    row = move_dp_values(world, optimal, eta, quiet, RES)
    assert row["optimal_headings"] == 8 and row["optimal_start_action"] == f"{45 * sol.start_action:g}deg"
    assert row["lagrangian_dp_optimal_uncapped"] == pytest.approx(sol.q_start.max(), abs=1e-6)
    for suffix in ("", "_uncapped"):
        for key in ("p_fail_dp", "travel_return_dp", "lagrangian_dp"):
            assert row[key + suffix] == pytest.approx(row[f"{key}_optimal{suffix}"], abs=1e-9), key + suffix
        j = row[f"travel_return_dp{suffix}"] - eta * row[f"p_fail_dp{suffix}"]
        assert row[f"lagrangian_dp{suffix}"] == pytest.approx(j, abs=1e-12)
    pol = world.foreign.read_policy(POL + "to_goal", Selection())
    worse = move_dp_values(world, lambda s: heading_moves(world.model.step, _angles(pol, s)), eta, quiet, RES)
    assert worse["lagrangian_dp_uncapped"] < worse["lagrangian_dp_optimal_uncapped"] - 0.05
    assert worse["p_fail_dp_optimal"] == row["p_fail_dp_optimal"]  # the same optimum


def test_a_lattice_is_sampled_at_the_cell_centres(tmp_path):
    """A lattice CSV of angles (0.02 cells) in the DP model is the callable it samples, at the DP
    grid's centres and at I: east's lattice and callable give the same numbers exactly (a constant
    angle); to_goal's lattice differs from its callable (the lattice's angle is its cell's)."""
    world, eta = angle_world(4), 15.0
    rows = {}
    for name in ("east", "to_goal"):
        fn = getattr(__import__("tests.angle_policies", fromlist=[name]), name)
        for kind, text in (("callable", POL + name), ("lattice", lattice_csv(tmp_path / f"{name}.csv", fn))):
            pol = world.foreign.read_policy(text, Selection())
            moves = lambda s, pol=pol: heading_moves(world.model.step, _angles(pol, s))  # noqa: E731
            rows[name, kind] = move_dp_values(world, moves, eta, quiet, RES)
    assert rows["east", "callable"] == rows["east", "lattice"]
    assert rows["to_goal", "callable"]["p_fail_dp"] != rows["to_goal", "lattice"]["p_fail_dp"]
    assert rows["to_goal", "callable"]["p_fail_dp"] == pytest.approx(
        rows["to_goal", "lattice"]["p_fail_dp"], abs=0.02
    )


def test_evaluate_of_an_angle_lattice_gives_the_dp_columns_and_the_optimum(tmp_path):
    """``riskrl evaluate`` with the default methods (mc, dp) of east as a lattice CSV with an eta
    column (4 reference headings, the DP at 120 cells): a compass policy's DP columns, then the
    Lagrangians and the optimum, in this order; the summary prints the optimum."""
    raw = corridor_raw(episodes=500)
    raw["env"]["actions"]["reference_headings"] = 4
    exp = tmp_path / "angles.yaml"
    exp.write_text(yaml.safe_dump(raw))
    lattice = lattice_csv(tmp_path / "east.csv", None, values=np.zeros)
    pd.read_csv(lattice).assign(eta=15.0).to_csv(lattice, index=False)
    out = tmp_path / "e"
    res = CliRunner().invoke(app, ["evaluate", str(exp), lattice, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "DP optimum over 4 headings at eta 15, uncapped: P_fail" in res.output
    row = pd.read_csv(out / "evaluation.csv").iloc[0]
    assert row.methods == "mc,dp" and "p_fail_mc" in row
    cols = [c for c in row.index if "_dp" in c or c.startswith("optimal")]
    assert cols == [
        "p_fail_dp", "p_timeout_dp", "p_goal_dp", "steps_dp", "travel_return_dp",
        "p_fail_dp_uncapped", "p_goal_dp_uncapped", "steps_dp_uncapped", "p_running_dp_uncapped",
        "travel_return_dp_uncapped", "lagrangian_dp", "lagrangian_dp_uncapped",
        "p_fail_dp_optimal", "travel_return_dp_optimal", "lagrangian_dp_optimal",
        "p_fail_dp_optimal_uncapped", "travel_return_dp_optimal_uncapped",
        "lagrangian_dp_optimal_uncapped", "optimal_start_action", "optimal_headings",
    ]  # fmt: skip
    assert row.resolution == 120 and row.optimal_headings == 4 and row.optimal_start_action == "0deg"
    assert row.lagrangian_dp_optimal_uncapped >= row.lagrangian_dp_uncapped - 1e-9
    assert 0.05 < row.p_fail_dp < 0.5 and abs(row.p_fail_dp - row.p_fail_mc) < 0.1
    assert row.lagrangian_dp == pytest.approx(row.travel_return_dp - 15 * row.p_fail_dp, abs=1e-6)
