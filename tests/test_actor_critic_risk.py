"""Risk of actor-critic policies (issue 19): TD(0) and Monte Carlo of the mean-heading and of
the stochastic policy (``train.actor_critic.risk_policy``) agree."""

from __future__ import annotations

import numpy as np
import pytest

from riskrl.base.config import load_experiment
from riskrl.worlds import world_of
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import train

QUICK = "experiments/quick-continuous-ac.yaml"


@pytest.mark.parametrize("risk_policy", ["mean", "stochastic"])
def test_td_and_mc_agree_on_a_continuous_action_policy(risk_policy):
    """The quick world, eta 15, 2 seeds x 100,000 training episodes (master seed 0, ~1 s): each
    policy's TD(0) P_fail (20,000 episodes, constant alpha 0.02 / 8 tilings) and Monte Carlo
    P_fail (20,000 rollouts) agree within 0.03. Measured: mean heading TD 0.254 / 0.220, MC
    0.261 / 0.226; stochastic TD 0.747 / 0.742, MC 0.752 / 0.748 (MC's standard error ~0.003,
    TD's bias from the tiles ~0.005). The two policies differ: P_fail below 0.4 for the mean
    heading, above 0.6 for the stochastic policy (std 0.35 rad), so the option is used."""
    exp = load_experiment(
        QUICK,
        [
            "train.seeds=2", "rewards.eta=[15]", f"train.actor_critic.risk_policy={risk_policy}",
            "risk.episodes=20000", "risk.mc_episodes=20000", "risk.schedule.type=constant",
            "risk.schedule.value=0.02",
        ],
    )  # fmt: skip
    world = world_of(exp)
    res = train(world)
    risk = estimate_risk(world, res.runs, res.policy)
    td, mc = risk.p_fail_td, risk.mc.counts[:, 1] / 20000
    assert np.abs(td - mc).max() <= 0.03, (td, mc)
    if risk_policy == "mean":
        assert (mc < 0.4).all(), mc
    else:
        assert (mc > 0.6).all(), mc
