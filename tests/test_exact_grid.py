"""The exact grid solver on a hand-computed corridor and on the paper grid's published digits."""

import numpy as np
import pytest

from riskrl.base.config import validate
from riskrl.envs.grid import build_grid
from riskrl.exact.grid import evaluate_policy, evaluate_policy_horizon, value_iteration
from tests.conftest import grid_raw

N, W, S, E = range(4)


@pytest.fixture
def corridor_model(corridor):
    model, shape = build_grid(corridor.env)
    return model, shape.n_cols


def test_value_iteration_on_the_corridor_by_hand(corridor_model):
    """#####/#S.G#/#####, success 0.9, lambda 1, R^G 5, eta 10.

    From '.', E: 0.9 * (-1 + 5) + 0.1 * (-1 - 10) = 2.5; every other action is worse.
    From S, E: 0.9 * (-1 + 2.5) + 0.1 * (-11) = 0.25; N, W, S hit an unsafe cell surely: -11.
    """
    model, n_cols = corridor_model
    s, mid = model.start, model.start + 1
    q, v = value_iteration(model, 1.0, 5.0, 10.0)
    np.testing.assert_allclose(q[mid, E], 2.5)
    np.testing.assert_allclose(q[s], [-11.0, -11.0, -11.0, 0.25])
    # W from '.' goes back to S: 0.9 * (-1 + 0.25) + 0.1 * (-11) = -1.775.
    np.testing.assert_allclose(q[mid, W], -1.775)
    np.testing.assert_allclose(v[s], 0.25)


def test_policy_evaluation_on_the_corridor_by_hand(corridor_model):
    """Always E: P_fail = 0.1 + 0.9 * 0.1 = 0.19, P_goal = 0.81, steps = 1 + 0.9 = 1.9."""
    model, _ = corridor_model
    policy = np.full(model.kind.size, E)
    ev = evaluate_policy(model, policy)
    np.testing.assert_allclose(ev.p_fail[model.start], 0.19)
    np.testing.assert_allclose(ev.p_goal[model.start], 0.81)
    np.testing.assert_allclose(ev.steps[model.start], 1.9)
    np.testing.assert_allclose(ev.travel_return(1.0, 5.0)[model.start], -1.9 + 5 * 0.81)
    # Within one step: 0.1 failed, nobody arrived, 0.9 still running; 1 step taken. Within two:
    # all ended, 1 + 0.9 steps (the capped expectation equals the uncapped one here).
    np.testing.assert_allclose(evaluate_policy_horizon(model, policy, 1), (0.1, 0.0, 0.9, 1.0))
    np.testing.assert_allclose(evaluate_policy_horizon(model, policy, 2), (0.19, 0.81, 0.0, 1.9))


def test_randomised_policy_mixes_linearly(corridor_model):
    """At S: E with prob. 1/2, W (fails surely) with 1/2: P_fail = 0.5 + 0.5 * 0.19."""
    model, _ = corridor_model
    pi = np.zeros((model.kind.size, 4))
    pi[:, E] = 1.0
    pi[model.start] = [0.0, 0.5, 0.0, 0.5]
    np.testing.assert_allclose(evaluate_policy(model, pi).p_fail[model.start], 0.5 + 0.5 * 0.19)


def test_a_policy_that_never_terminates():
    """No unsafe border: W at S is clamped in place forever."""
    exp = validate(grid_raw(layout="S.G"), "x")
    model, _ = build_grid(exp.env)
    ev = evaluate_policy(model, np.full(3, W))
    assert ev.p_fail[0] == 0.0 and ev.p_goal[0] == 0.0 and np.isinf(ev.steps[0])
    assert ev.travel_return(1.0, 5.0)[0] == -np.inf
    assert evaluate_policy_horizon(model, np.full(3, W), 50) == (0.0, 0.0, 1.0, 50.0)  # every step


def test_paper_grid_digits(paper_grid):
    """../shared/reference/README.md: P_fail 0.46083 (eta 15) and 0.33660 (eta 50), and Q*(I, .)."""
    model, _ = build_grid(paper_grid.env)
    start = model.start
    expected = {15.0: (0.46083, -9.6384, -10.7262, W), 50.0: (0.33660, -25.7675, -22.9556, E)}
    for eta, (p_fail, q_w, q_e, action) in expected.items():
        q, _ = value_iteration(model, 1.0, 5.0, eta)
        policy = q.argmax(axis=1)
        assert policy[start] == action
        assert round(q[start, W], 4) == q_w and round(q[start, E], 4) == q_e
        assert round(evaluate_policy(model, policy).p_fail[start], 5) == p_fail
