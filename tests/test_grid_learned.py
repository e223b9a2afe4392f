"""Learned results on the paper grid against the exact solver (full paper scale, ~2 s warm).

10 seeds x 100,000 episodes (experiments/paper-grid.yaml, master seed 0), then TD(0) and Monte
Carlo with 100,000 episodes each per policy.
"""

import numpy as np
import pytest

from riskrl.envs.grid import ACTIONS, build_grid
from riskrl.exact.grid import evaluate_policy_horizon
from riskrl.worlds import world_of
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import train


@pytest.fixture(scope="module")
def learned(request):
    from riskrl.base.config import load_experiment
    from tests.conftest import PAPER_GRID

    exp = load_experiment(PAPER_GRID)
    res = train(world_of(exp))
    risk = estimate_risk(world_of(exp), res.runs, res.policy)
    return exp, res, risk


@pytest.mark.slow
def test_greedy_start_action_matches_the_paper(learned):
    """The README's numbers (deterministic, master seed 0): 9 of 10 seeds learn W at eta = 15
    and E at eta = 50 (seed 7 the other way round at both)."""
    _, res, _ = learned
    start = np.asarray(ACTIONS)[res.start_action].reshape(2, 10)
    assert (start[0] == "W").sum() == 9, start[0]
    assert (start[1] == "E").sum() == 9, start[1]


@pytest.mark.slow
def test_mc_and_td_agree_with_the_exact_p_fail_of_the_same_policy(learned):
    """MC: n = 100,000 per policy, |p_mc - p_exact| <= 5 binomial sd (<= 0.008).

    TD(0): the final step size is 1/100, so V(I) keeps a spread of about
    sqrt(alpha / 2 * p (1 - p)) ~ 0.035: per policy |p_td - p_exact| <= 0.12 (3.5 sd), and the mean
    error over the 20 policies <= 0.03.
    """
    exp, res, risk = learned
    model, _ = build_grid(exp.env)
    exact = risk.exact["p_fail_exact"] + risk.exact["p_timeout_exact"]  # timeout: fail
    for r in range(res.runs.n):
        p = evaluate_policy_horizon(model, res.policy[r], exp.risk.max_steps)[0]
        assert p == pytest.approx(risk.exact["p_fail_exact"][r])
    mc = risk.mc_table()
    sd = np.sqrt(exact * (1 - exact) / mc["mc_episodes"])
    assert np.all(np.abs(mc["p_fail_mc"] - risk.exact["p_fail_exact"]) <= 5 * sd + 1e-12)
    assert np.all(np.abs(risk.p_fail_td - exact) <= 0.12)
    assert abs(np.mean(risk.p_fail_td - exact)) <= 0.03


@pytest.mark.slow
def test_learned_q_of_the_greedy_action_is_near_q_star(learned):
    """Median over seeds of the greedy action's Q(I, .) within 1.0 of Q* (reference digits).

    The other action is visited less as epsilon decays and stays biased low (about -12 against
    Q*(I, E) = -10.73 at eta = 15, as in the paper's Fig. 2), so only the greedy one is checked.
    """
    _, res, _ = learned
    q_start = res.log.q_start[:, -1].reshape(2, 10, 4)
    assert abs(np.median(q_start[0, :, 1]) - (-9.6384)) < 1.0  # eta = 15, W
    assert abs(np.median(q_start[1, :, 3]) - (-22.9556)) < 1.0  # eta = 50, E
    assert np.median(q_start[0, :, 3]) < -10.7262  # biased low, never above Q*
