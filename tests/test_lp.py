"""Occupancy-measure LP of Problem 1 (riskrl.exact.lp): hand-solvable MDP and the paper grid."""

from __future__ import annotations

import numpy as np
import pytest

from riskrl.base.config import load_experiment
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, CELL_UNSAFE, GridModel, build_grid
from riskrl.exact.breakpoints import grid_breakpoints
from riskrl.exact.constrained import solve_constrained
from riskrl.exact.grid import evaluate_policy


def two_route(goal_reward: float = 1.0) -> GridModel:
    """Start 0; goal 1; unsafe 2; corridor 3.

    Action 0 (short): from 0 to the goal w.p. 0.5, unsafe w.p. 0.5 (1 step).
    Action 1 (long): from 0 to the corridor 3; from 3 either action: goal 0.9, unsafe 0.1.
    With lambda = 1, R^G = 1: short (p, J) = (0.5, -0.5), long (0.1, -1.1); the lines
    J - eta p cross at eta = 0.6 / 0.4 = 1.5.
    """
    next_state = np.array(
        [
            [[1, 2], [3, 3]],
            [[1, 1], [1, 1]],
            [[2, 2], [2, 2]],
            [[1, 2], [1, 2]],
        ]
    )
    prob = np.array(
        [
            [[0.5, 0.5], [1.0, 0.0]],
            [[1.0, 0.0], [1.0, 0.0]],
            [[1.0, 0.0], [1.0, 0.0]],
            [[0.9, 0.1], [0.9, 0.1]],
        ]
    )
    cdf = np.cumsum(prob, axis=2)
    kind = np.array([CELL_SAFE, CELL_GOAL, CELL_UNSAFE, CELL_SAFE])
    return GridModel(next_state, cdf, prob, kind, 0)


def test_two_route_mixes_routes_and_dual_is_breakpoint():
    model = two_route()
    sol = solve_constrained(model, 1.0, 1.0, 0.3)
    # p = 0.5 q + 0.1 (1 - q) = 0.3 -> q = 1/2; J = (-0.5 - 1.1) / 2 = -0.8.
    assert sol.feasible
    assert sol.p_fail == pytest.approx(0.3, abs=1e-9)
    assert sol.travel_return == pytest.approx(-0.8, abs=1e-9)
    assert sol.steps == pytest.approx(1.5, abs=1e-9)
    np.testing.assert_allclose(sol.policy[0], [0.5, 0.5], atol=1e-9)
    assert list(sol.randomized_states) == [0]
    assert sol.eta_dual == pytest.approx(1.5, abs=1e-9)
    sf = grid_breakpoints(model, 1.0, 1.0, 10.0)
    np.testing.assert_allclose(sf.breakpoints, [1.5], atol=1e-9)
    assert sol.eta_dual == pytest.approx(sf.breakpoints[0], abs=1e-9)


def test_two_route_slack_and_infeasible():
    model = two_route()
    loose = solve_constrained(model, 1.0, 1.0, 0.7)
    assert loose.feasible and loose.eta_dual == pytest.approx(0.0, abs=1e-12)
    assert loose.travel_return == pytest.approx(-0.5, abs=1e-9)
    assert loose.randomized_states.size == 0
    assert loose.policy[0, 0] == 1.0
    tight = solve_constrained(model, 1.0, 1.0, 0.05)
    assert not tight.feasible
    assert tight.min_p_fail == pytest.approx(0.1, abs=1e-9)
    assert tight.travel_return == pytest.approx(-1.1, abs=1e-9)
    assert tight.policy[0, 1] == 1.0


def test_zero_step_cost_picks_terminating_policy():
    # lambda = 0: J = R^G P_goal; the long route wins outright (0.9 > 0.5) with p = 0.1.
    sol = solve_constrained(two_route(), 0.0, 1.0, 0.5)
    assert sol.travel_return == pytest.approx(0.9, abs=1e-9)
    assert sol.steps == pytest.approx(2.0, abs=1e-9)


@pytest.fixture(scope="module")
def paper():
    exp = load_experiment("experiments/paper-grid.yaml")
    model, _ = build_grid(exp.env)
    return model, grid_breakpoints(model, 1.0, 5.0, 100.0)


def test_paper_grid_delta_040(paper):
    model, sf = paper
    sol = solve_constrained(model, 1.0, 5.0, 0.40)
    assert sol.feasible
    assert round(sol.travel_return, 3) == -4.339
    assert sol.p_fail == pytest.approx(0.40, abs=1e-7)
    # The constraint binds between the West and East policies: the dual is their breakpoint.
    assert sol.eta_dual == pytest.approx(26.5135, abs=1e-4)
    assert sol.randomized_states.size == 1
    # The best deterministic eta-policy meeting Delta = 0.40 is the East route at -5.888.
    k = sf.best_meeting(0.40)
    assert round(sf.vertices[k].travel_return, 3) == -5.888


def test_lp_policy_reproduces_lp_values(paper):
    model, _ = paper
    for delta in (0.34, 0.40, 0.46):
        sol = solve_constrained(model, 1.0, 5.0, delta)
        ev = evaluate_policy(model, sol.policy)
        s = model.start
        assert ev.p_fail[s] == pytest.approx(sol.p_fail, abs=1e-7)
        assert ev.travel_return(1.0, 5.0)[s] == pytest.approx(sol.travel_return, abs=1e-6)
        assert np.allclose(sol.policy.sum(axis=1), 1.0)


def test_lp_value_is_concave_hull_of_vertices(paper):
    """Strong duality: the LP optimum lies on the hull through the breakpoint vertices."""
    model, sf = paper
    p = np.array([v.p_fail for v in sf.vertices])[::-1]  # increasing
    j = np.array([v.travel_return for v in sf.vertices])[::-1]
    for delta in np.linspace(p[0], 0.99, 13):
        sol = solve_constrained(model, 1.0, 5.0, float(delta))
        hull = np.interp(delta, p, j)  # flat (= J at eta 0) beyond the riskiest vertex
        assert sol.travel_return == pytest.approx(hull, abs=1e-6), delta


def test_zero_step_cost_with_a_parking_action():
    """lambda = 0 and a free self-loop in the corridor: the LP's policy still terminates surely
    (fewest-steps second stage), and a Delta below every terminating policy's P_fail is reported
    infeasible although parking forever (P_fail 0, travel return 0) would meet it: the LP covers
    surely terminating policies only (documented in riskrl.exact.lp).
    """
    base = two_route()
    nxt, prob = base.next_state.copy(), base.prob.copy()
    nxt[3, 1] = [3, 3]  # action 1 in the corridor: stay put
    prob[3, 1] = [1.0, 0.0]
    model = GridModel(nxt, np.cumsum(prob, axis=2), prob, base.kind, 0)
    sol = solve_constrained(model, 0.0, 1.0, 0.3)
    assert sol.travel_return == pytest.approx(0.9, abs=1e-9)
    assert sol.steps == pytest.approx(2.0, abs=1e-9)
    assert sol.policy[3, 0] == 1.0
    ev = evaluate_policy(model, sol.policy)
    assert np.isfinite(ev.steps[0])
    tight = solve_constrained(model, 0.0, 1.0, 0.05)
    assert not tight.feasible and tight.min_p_fail == pytest.approx(0.1, abs=1e-9)
