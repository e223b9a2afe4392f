"""Exact eta breakpoints (riskrl.exact.breakpoints): hand-solvable MDPs, paper grid, learned vs MC."""

from __future__ import annotations

import numpy as np
import pytest

from riskrl.base.config import validate
from riskrl.base.stats import wilson_interval
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, CELL_UNSAFE, GridModel, build_grid
from riskrl.exact.breakpoints import greedy, grid_breakpoints, grid_vertex, optimal_policy
from riskrl.exact.constrained import solve_constrained
from riskrl.exact.grid import evaluate_policy, value_iteration
from riskrl.worlds import world_of
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import train

GOAL_S, UNSAFE_S = 1, 2


def make_model(kind: list[int], moves: dict[int, list[list[tuple[int, float]]]], n_actions: int) -> GridModel:
    """A finite model from ``moves[s][a] = [(next, prob), ...]``; terminal states self-loop."""
    n = len(kind)
    k = max(len(o) for acts in moves.values() for o in acts)
    nxt = np.zeros((n, n_actions, k), dtype=np.int64)
    prob = np.zeros((n, n_actions, k))
    for s in range(n):
        nxt[s] = s
        prob[s, :, 0] = 1.0
    for s, acts in moves.items():
        for a, outs in enumerate(acts):
            for i, (s2, p) in enumerate(outs):
                nxt[s, a, i], prob[s, a, i] = s2, p
            prob[s, a, len(outs) :] = 0.0
    return GridModel(nxt, np.cumsum(prob, axis=2), prob, np.array(kind), 0)


def four_routes() -> GridModel:
    """From the start, with lambda = 1 and R^G = 1 (J = -steps + P_goal):

    A: 1 step, goal 0.5           -> (p, J) = (0.5, -0.5)
    B: 2 steps, goal 0.8          -> (0.2, -1.2)
    C: 2 steps, goal 0.6          -> (0.4, -1.4)   dominated by B: never optimal
    D: 3 steps, goal 0.95         -> (0.05, -2.05)
    Lines J - eta p: A = B at eta 0.7 / 0.3 = 7/3, B = D at 0.85 / 0.15 = 17/3; A and D cross at
    31/9 (between them), where B is above both: the search must find B there.
    """
    kind = [CELL_SAFE, CELL_GOAL, CELL_UNSAFE, CELL_SAFE, CELL_SAFE, CELL_SAFE, CELL_SAFE]
    corridor = lambda g: [[(GOAL_S, g), (UNSAFE_S, 1 - g)]] * 4  # noqa: E731
    moves = {
        0: [[(GOAL_S, 0.5), (UNSAFE_S, 0.5)], [(3, 1.0)], [(4, 1.0)], [(5, 1.0)]],
        3: corridor(0.8),
        4: corridor(0.6),
        5: [[(6, 1.0)]] * 4,
        6: corridor(0.95),
    }
    return make_model(kind, moves, 4)


def test_four_routes_breakpoints_by_hand():
    sf = grid_breakpoints(four_routes(), 1.0, 1.0, 20.0)
    np.testing.assert_allclose(sf.breakpoints, [7 / 3, 17 / 3], atol=1e-12)
    assert [v.policy[0] for v in sf.vertices] == [0, 1, 3]
    np.testing.assert_allclose([v.p_fail for v in sf.vertices], [0.5, 0.2, 0.05], atol=1e-12)
    np.testing.assert_allclose([v.travel_return for v in sf.vertices], [-0.5, -1.2, -2.05], atol=1e-12)
    assert sf.eta_low[0] == 0.0 and sf.eta_high[-1] == 20.0
    # The LP between A and B mixes them with dual 7/3; between B and D with dual 17/3.
    model = four_routes()
    for delta, eta in ((0.35, 7 / 3), (0.1, 17 / 3)):
        sol = solve_constrained(model, 1.0, 1.0, delta)
        assert sol.eta_dual == pytest.approx(eta, abs=1e-9)
        assert list(sol.randomized_states) == [0]
    # Short interval: only the first vertex.
    short = grid_breakpoints(model, 1.0, 1.0, 2.0)
    assert len(short.vertices) == 1 and short.breakpoints.size == 0


def test_greedy_tie_rule():
    q = np.array([[1.0, 1.0 + 1e-13, 0.0, 1.0], [0.0, -1.0, 2.0, 2.0 - 1e-3]])
    np.testing.assert_array_equal(greedy(q), [0, 2])


def test_paper_breakpoints_to_1e6(paper_grid):
    """Just below / above each breakpoint, value iteration's policy is the vertex on that side."""
    model, _ = build_grid(paper_grid.env)
    sf = grid_breakpoints(model, 1.0, 5.0, 100.0)
    np.testing.assert_allclose(
        sf.breakpoints, [1.531885, 3.304162, 26.513505, 45.189463, 49.311841], atol=1e-6
    )
    for k, b in enumerate(sf.breakpoints):
        for eta, want in ((b - 1e-6, sf.vertices[k]), (b + 1e-6, sf.vertices[k + 1])):
            q, _ = value_iteration(model, 1.0, 5.0, eta)
            got = grid_vertex(model, greedy(q), 1.0, 5.0)
            assert got.p_fail == pytest.approx(want.p_fail, abs=1e-10), (k, eta)
            assert got.travel_return == pytest.approx(want.travel_return, abs=1e-9), (k, eta)


def test_learned_policy_exact_matches_monte_carlo(paper_grid):
    """Learned greedy policies (paper grid, 3,000 episodes, 4 seeds, master seed 0, eta 15 / 50):
    the exact P_fail within the 100-step cap must lie in the 99.9% Wilson interval of 20,000 MC
    episodes, and the exact (uncapped) travel return within 4 standard errors of the MC mean.
    """
    raw = paper_grid.to_dict()
    raw["train"].update(episodes=3000, seeds=4)
    raw["risk"].update(mc_episodes=20000, episodes=0)
    exp = validate(raw, "test")
    trained = train(world_of(exp))
    model, _ = build_grid(exp.env)
    res = estimate_risk(world_of(exp), trained.runs, trained.policy, ["mc", "exact"])
    n = res.mc.episodes
    low, high = wilson_interval(res.mc.counts[:, 1], n, 0.999)
    exact = res.exact["p_fail_exact"]
    assert np.all((low <= exact) & (exact <= high)), (low, exact, high)
    mean = res.mc.travel[:, 0] / n
    sd = np.sqrt(res.mc.travel[:, 1] / n - mean**2)
    for r, pol in enumerate(trained.policy):
        # Compare travel returns only where the cap almost never binds (capped and uncapped
        # returns then differ by far less than the tolerance).
        if res.exact["p_timeout_exact"][r] < 1e-6:
            j = evaluate_policy(model, pol).travel_return(1.0, 5.0)[model.start]
            assert abs(mean[r] - j) < 4 * sd[r] / np.sqrt(n[r]), r


def test_zero_step_cost_policies_terminate(paper_grid):
    """lambda = 0 on the paper grid: value iteration's greedy policy parks (never reaches the
    goal); the solvers' convention (surely terminating policies) must give finite steps, and at
    eta = 0 the largest P_goal, 1 - smallest P_fail = 1 - 0.336397.
    """
    model, _ = build_grid(paper_grid.env)
    policy, q = optimal_policy(model, 0.0, 5.0, 0.0)
    v = grid_vertex(model, policy, 0.0, 5.0)
    assert np.isfinite(v.steps)
    assert v.p_goal == pytest.approx(1 - 0.336397, abs=1e-6)
    assert q[model.start].max() == pytest.approx(5 * v.p_goal, abs=1e-6)
    sf = grid_breakpoints(model, 0.0, 5.0, 50.0)
    assert all(np.isfinite(x.steps) for x in sf.vertices)
