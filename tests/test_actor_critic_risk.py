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
QUICK_SPEED = "experiments/quick-continuous-ac-speed.yaml"


@pytest.mark.parametrize(
    ("risk_policy", "speed"), [("mean", False), ("stochastic", False), ("mean", True), ("stochastic", True)]
)
def test_td_and_mc_agree_on_a_continuous_action_policy(risk_policy, speed):
    """The quick world, eta 15, 2 seeds x 100,000 training episodes (master seed 0, ~1 s): each
    policy's TD(0) P_fail (20,000 episodes, constant alpha 0.02 / 8 tilings) and Monte Carlo
    P_fail (20,000 rollouts) agree within 0.03. Measured: mean heading TD 0.254 / 0.220, MC
    0.261 / 0.226; stochastic TD 0.747 / 0.742, MC 0.752 / 0.748 (MC's standard error ~0.003,
    TD's bias from the tiles ~0.005). The two policies differ: P_fail below 0.4 for the mean
    heading, above 0.6 for the stochastic policy (std 0.35 rad), so the option is used. With a
    speed factor (experiments/quick-continuous-ac-speed.yaml, the speed head's u sampled with the
    same std in the stochastic policy) likewise, but TD(0) needs 100,000 episodes at alpha
    0.005 (at 20,000 x 0.02 it was 0.152 / 0.233 against MC 0.201 / 0.257: slower steps, more
    of them per tile); measured: mean TD 0.196 / 0.251, MC 0.201 / 0.257; stochastic TD 0.677 /
    0.684, MC 0.668 / 0.674 (~2 s)."""
    episodes, alpha = (100000, 0.005) if speed else (20000, 0.02)
    exp = load_experiment(
        QUICK_SPEED if speed else QUICK,
        [
            "train.seeds=2", "rewards.eta=[15]", f"train.actor_critic.risk_policy={risk_policy}",
            f"risk.episodes={episodes}", "risk.mc_episodes=20000", "risk.schedule.type=constant",
            f"risk.schedule.value={alpha}",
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


def tiny_constrained(method: str, speed: bool = False):
    """OPEN_NORTH (an open box, the goal strip 0.7 north of the start; tests/test_actor_critic.py),
    tiles 0.2 wide x 2 tilings, the default actor-critic options, 1 seed (master 3) x 3,000
    episodes, constant alpha 0.2, an update every 250 episodes from eta 10, Delta 0.001 and 0.9,
    tracking by 200 MC rollouts; dual lr 20, PID its default gains. ~1 s."""
    from riskrl.base.config import validate
    from tests.test_actor_critic import OPEN_NORTH

    raw = {
        "name": "tiny-ac", "env": dict(OPEN_NORTH),
        "features": {"type": "tile", "low": [0, 0], "high": [0.6, 1.0], "width": [0.2, 0.2], "tilings": 2},
        "rewards": {"step_cost": 1.0, "goal_reward": 5.0},
        "train": {
            "algorithm": "actor_critic", "episodes": 3000, "seeds": 1, "seed": 3, "max_steps": 100,
            "log_every": 50, "schedule": {"type": "constant", "value": 0.2},
        },
        "risk": {"episodes": 0, "max_steps": 100, "mc_episodes": 0},
        "constraint": {
            "delta": [0.001, 0.9], "method": method, "update_every": 250, "eta_init": 10.0,
            "eval_episodes": 200,
        },
    }  # fmt: skip
    if method == "dual":
        raw["constraint"]["lr"] = 20.0
    if speed:
        raw["env"]["actions"] = {"type": "continuous", "speed": True}
    return validate(raw, "tiny")


def test_dual_ascent_runs_the_actor_critic_with_a_speed_factor():
    """tiny_constrained with a speed factor: dual ascent's rule holds update by update (eta moves
    by lr * (c - Delta)), the snapshots hold the speed head (3, F), every tracked P_fail is a
    probability; the speed head moved."""
    world = world_of(tiny_constrained("dual", speed=True))
    res = train(world)
    on = res.online
    steps = np.diff(np.concatenate([on.eta, on.final_eta[:, None]], axis=1), axis=1)
    np.testing.assert_allclose(steps, 20.0 * (on.fail_frac - res.runs.group[:, None]), atol=1e-9)
    assert on.snapshots.shape[2:] == (3, world.spec.n_features)
    assert np.all((on.p_fail >= 0) & (on.p_fail <= 1))
    assert np.abs(np.asarray(res.policy)[:, 2]).max() > 0


def test_dual_ascent_drives_the_actor_critic_to_meet_a_small_delta():
    """Dual ascent with the actor-critic (tiny_constrained): every update moves eta by lr * (c -
    Delta), c the chunk's failure rate of the training episodes from I (the kernel's log); the
    Delta 0.001 run starts failing at once (c = 1), eta rises until the policy reaches the goal,
    then falls (c = 0 < Delta), and its last tracked P_fail is <= 0.05. Measured: eta 10, 30.0,
    50.0, 59.8, then -0.02 per update (c 1, 1, 0.49, 0, ...); tracked P_fail 0 from update 3.
    The Delta 0.9 run stays at eta <= 32, where this budget learns to fail at once (c = 1):
    eta rises by 2 per update."""
    world = world_of(tiny_constrained("dual"))
    res = train(world)
    on = res.online
    low = int(np.argmin(res.runs.group))
    steps = np.diff(np.concatenate([on.eta, on.final_eta[:, None]], axis=1), axis=1)
    want = 20.0 * (on.fail_frac - res.runs.group[:, None])
    np.testing.assert_allclose(steps, want, atol=1e-9)  # no clipping in this run
    rise = np.flatnonzero(steps[low] < 0)
    assert rise.size and rise[0] >= 1 and (steps[low, : rise[0]] > 0).all(), steps[low]
    assert (steps[low, rise[0] :] < 0).all() and on.p_fail[low, -1] <= 0.05, on.p_fail[low]
    assert on.snapshots.shape[2:] == (2, world.spec.n_features)


def test_pid_raises_eta_while_the_actor_critic_fails_above_delta():
    """The PID Lagrangian with the actor-critic (tiny_constrained, default gains kp 20, ki 2): in
    every update where the chunk's failure rate c exceeds Delta, eta rises, and the run with the
    smaller Delta ends with the larger eta. Measured: c = 1 throughout (this budget at eta 10-41
    learns to fail at once); eta 10 -> 43.2 (Delta 0.001), 10 -> 13.3 (Delta 0.9)."""
    world = world_of(tiny_constrained("pid"))
    res = train(world)
    on = res.online
    steps = np.diff(np.concatenate([on.eta, on.final_eta[:, None]], axis=1), axis=1)
    above = on.fail_frac > res.runs.group[:, None]
    assert above.any() and (steps[above] > 0).all(), (steps, on.fail_frac)
    low = int(np.argmin(res.runs.group))
    assert on.final_eta[low] > on.final_eta[1 - low]
    assert np.all((on.p_fail >= 0) & (on.p_fail <= 1))
