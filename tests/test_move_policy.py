"""``exact.move_policy``: a cell policy with an arbitrary move per cell in the DP model, checked
against ``continuous_dp.evaluate_dp`` of the same policy as a K-heading world's (the same numbers)
and against Monte Carlo of it in the true dynamics (``algorithms.mc.mc_lattice_angles``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from riskrl.algorithms.common import RewardSpec
from riskrl.algorithms.mc import mc_lattice_angles
from riskrl.base import rng as rngmod
from riskrl.base.config import validate
from riskrl.base.stats import wilson_interval
from riskrl.exact.continuous_dp import DPSolution, evaluate_dp
from riskrl.exact.move_policy import evaluate_moves
from riskrl.worlds import world_of
from tests.test_continuous import PAPER

K = 8  # headings of the comparison world
KEYS = ("p_fail_dp", "p_goal_dp", "steps_dp", "p_running_dp")
CAPPED = ("p_fail_dp_capped", "p_goal_dp_capped", "steps_dp_capped", "p_timeout_dp_capped")


def heading_world(count: int = K):
    raw = yaml.safe_load(PAPER.read_text())
    raw["env"]["actions"] = {"type": "headings", "count": count}
    return world_of(validate(raw, PAPER))


def angle_moves(model, angles: np.ndarray) -> np.ndarray:
    """(..., 2) moves step * (cos theta, sin theta) of angles (wrapped to [-pi, pi) first, as a
    heading-angle policy's are)."""
    theta = np.mod(angles + math.pi, 2 * math.pi) - math.pi
    return np.stack([model.step[0] * np.cos(theta), model.step[1] * np.sin(theta)], axis=-1)


def test_heading_k_as_the_angle_2_pi_k_over_K_gives_evaluate_dps_numbers():
    """An 8-heading world's cell policies at 40 cells per axis (the DP optimum at eta 15 and 70,
    and the latter with 30% of its cells' headings drawn uniformly, numpy seed 4, start heading
    5): given as the angles
    2 pi k / K (moves from cos / sin of the wrapped angle, not the world's table), every value
    of ``evaluate_moves`` equals ``evaluate_dp``'s within 1e-12, capped (H = 100) and uncapped.
    Fails if the moves' dx / dy are swapped, the start takes a cell's move or the kinds differ."""
    world = heading_world()
    ref = world.dp_reference(40)
    rw = world.exp.rewards
    n = ref.grid.n
    policies = [ref.solve(rw.step_cost, rw.goal_reward, eta) for eta in (15.0, 70.0)]
    gen = np.random.default_rng(4)
    draws = np.where(gen.random((n, n)) < 0.3, gen.integers(0, K, size=(n, n)), policies[1].policy)
    policies.append(DPSolution(0.0, draws, 5, np.zeros(K), np.zeros((n, n)), 0))
    for sol in policies:
        want = evaluate_dp(ref.grid, ref.kernel, sol, max_steps=20_000, horizon=100)
        angles = 2 * math.pi * sol.policy / K
        moves = angle_moves(world.model, angles)
        start = angle_moves(world.model, np.array(2 * math.pi * sol.start_action / K))
        got = evaluate_moves(ref.grid, moves, start, max_steps=20_000, horizon=100)
        assert set(got) == set(want)
        for key in KEYS + CAPPED:
            assert got[key] == pytest.approx(want[key], abs=1e-12), (sol.eta, key, got[key], want[key])
        assert 0.05 < want["p_fail_dp"] < 0.95  # informative: neither always failing nor safe


def test_the_start_moves_by_its_own_move_and_the_cap_counts_steps():
    """The start's move is its own: the same cells (east) with the start heading north (out of
    the box from I = (0.25, 0.65)) fail in the first step, east does not; H = 1 is the first
    step alone (expected steps 1, the outcomes adding up to 1)."""
    world = heading_world()
    ref = world.dp_reference(30)
    n = ref.grid.n
    moves = angle_moves(world.model, np.zeros((n, n)))  # east everywhere
    east = evaluate_moves(ref.grid, moves, angle_moves(world.model, np.array(0.0)), horizon=1)
    north = evaluate_moves(ref.grid, moves, angle_moves(world.model, np.array(math.pi / 2)), horizon=1)
    assert east["steps_dp_capped"] == north["steps_dp_capped"] == 1.0
    assert north["p_fail_dp_capped"] > 0.9 > 0.1 > east["p_fail_dp_capped"]  # north leaves the box
    assert east["p_fail_dp_capped"] + east["p_goal_dp_capped"] + east["p_timeout_dp_capped"] == pytest.approx(
        1.0, abs=1e-12
    )
    with pytest.raises(ValueError, match="moves must be"):
        evaluate_moves(ref.grid, moves[:, :-1], np.zeros(2))


def test_the_dp_value_of_an_angle_lattice_is_its_monte_carlo_within_the_discretisation():
    """The 8-heading DP optimum at eta 70 on 60 cells per axis, as an angle lattice (the cells'
    angles 2 pi k / K): its DP-model P_fail within the cap (100 steps) against Monte Carlo of the
    same lattice in the true dynamics (``mc_lattice_angles``, 20,000 episodes, master seed 11,
    seed index 0): within the 99% Wilson interval widened by 0.01, the discretisation's size on
    this world (docs/exact-results.md: DP model vs MC of the compass optimum differ by ~0.004 at
    60 cells). P_goal likewise."""
    world = heading_world()
    ref = world.dp_reference(60)
    rw = world.exp.rewards
    sol = ref.solve(rw.step_cost, rw.goal_reward, 70.0)
    angles = 2 * math.pi * sol.policy / K
    model = world.model
    moves = angle_moves(model, angles)
    box = model.box
    lattice = np.array([box[0], box[1], (box[2] - box[0]) / 60, (box[3] - box[1]) / 60])
    i, j = np.floor((model.start - lattice[:2]) / lattice[2:]).astype(int)  # I acts as its cell
    dp = evaluate_moves(ref.grid, moves, moves[i, j], max_steps=20_000, horizon=100)
    n = 20_000
    streams = rngmod.stream_states(11, np.array([0]), rngmod.PHASE_MC)
    mc = mc_lattice_angles(model, angles[None], lattice, RewardSpec.from_config(rw), n, 100, streams)
    for outcome, key in ((1, "p_fail_dp_capped"), (0, "p_goal_dp_capped")):
        low, high = wilson_interval(int(mc.counts[0, outcome]), n, 0.99)
        assert low - 0.01 <= dp[key] <= high + 0.01, (key, dp[key], low, high)
    assert 0.1 < dp["p_fail_dp_capped"] < 0.9
