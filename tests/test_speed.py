"""A speed factor in the continuous world (issue 19: ``env.actions: {type: continuous, speed:
true}``): the config, the step (``envs.continuous.move_heading``), the DP reference over K
headings x S speeds, the actor-critic's speed head at full speed against the world without
speed, ``riskrl evaluate`` of (angle, speed) policies and its refusals, the Gymnasium envs.
The actor-critic kernel with the speed head against tests/naive.py, draw for draw, and its
determinism: tests/test_actor_critic.py (their ``speed`` cases)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from riskrl.algorithms.actor_critic import SPEED, mc_mean_heading
from riskrl.algorithms.common import RewardSpec, TDSpec
from riskrl.algorithms.mc import mc_lattice_angles
from riskrl.algorithms.td import td_heading
from riskrl.base import rng
from riskrl.base.config import ConfigError, load_experiment, validate
from riskrl.cli import app
from riskrl.envs.continuous import build_continuous, move_angle, move_heading
from riskrl.worlds import world_of
from tests.test_actor_critic import angle_raw
from tests.test_angle_policies import POL, _eval, corridor_raw, lattice_csv

SPEED_ACTIONS = {"type": "continuous", "speed": True}
QUICK = "experiments/quick-continuous-ac.yaml"
QUICK_SPEED = "experiments/quick-continuous-ac-speed.yaml"


def speed_raw() -> dict:
    raw = angle_raw()
    raw["env"]["actions"] = dict(SPEED_ACTIONS)
    raw["train"]["algorithm"] = "actor_critic"
    return raw


@pytest.fixture
def speed_corridor(tmp_path):
    raw = corridor_raw()
    raw["env"]["actions"] = dict(SPEED_ACTIONS)
    path = tmp_path / "speed.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.fixture
def corridor(tmp_path):
    path = tmp_path / "angles.yaml"
    path.write_text(yaml.safe_dump(corridor_raw()))
    return path


# --------------------------------------------------------------------------------------------
# Config and step


def test_speed_is_recorded_only_when_on():
    """speed: true records speed and reference_speeds (default 4); without it neither key is
    written (config.yaml of a free angle as before), and reference_speeds alone is refused; a
    heading set records ``speeds`` only when it is not 1."""
    acts = validate(speed_raw(), "x").to_dict()["env"]["actions"]
    assert acts == {"type": "continuous", "reference_headings": 64, "speed": True, "reference_speeds": 4}
    plain = angle_raw()
    plain["train"]["algorithm"] = "actor_critic"
    assert validate(plain, "x").to_dict()["env"]["actions"] == {
        "type": "continuous",
        "reference_headings": 64,
    }
    plain["env"]["actions"]["reference_speeds"] = 2
    with pytest.raises(ConfigError, match=r"reference_speeds: applies with speed: true only"):
        validate(plain, "x")
    heads = angle_raw()
    heads["env"]["actions"] = {"type": "headings", "count": 8}
    assert validate(heads, "x").to_dict()["env"]["actions"] == {"type": "headings", "count": 8}
    heads["env"]["actions"]["speeds"] = 2
    assert validate(heads, "x").to_dict()["env"]["actions"]["speeds"] == 2
    assert len(world_of(validate(heads, "x")).action_names) == 16


def test_move_heading_scales_the_step_and_clips_the_speed():
    """200 random steps (seed 2): speed 1 is ``move_angle`` bit for bit; speed 0.3 moves 0.3 of
    the step (to 1e-15); a speed above 1 moves as 1, below 0 as 0 (noise only)."""
    step = np.array([0.1, 0.07])
    gen = np.random.default_rng(2)
    for _ in range(200):
        x, y, theta = *gen.uniform(0, 1, 2), gen.uniform(-7, 7)
        n1, n2 = gen.standard_normal(2)
        full = move_heading(step, 0.02, x, y, theta, 1.0, n1, n2)
        assert full == move_angle(step, 0.02, x, y, theta, n1, n2)
        slow = np.subtract(move_heading(step, 0.02, x, y, theta, 0.3, n1, n2), (x + 0.02 * n1, y + 0.02 * n2))
        fast = np.subtract(full, (x + 0.02 * n1, y + 0.02 * n2))
        np.testing.assert_allclose(slow, 0.3 * fast, rtol=0, atol=1e-15)
        assert move_heading(step, 0.02, x, y, theta, 1.7, n1, n2) == full
        assert move_heading(step, 0.02, x, y, theta, -0.2, n1, n2) == (x + 0.02 * n1, y + 0.02 * n2)


# --------------------------------------------------------------------------------------------
# The DP reference over K headings x S speeds


def test_the_dp_reference_with_one_speed_is_the_headings_reference():
    """The paper world (quick experiments), 30 x 30 cells, 16 headings, eta 15 and 70: with
    reference_speeds 1 the speed world's DP is the world without speed's exactly (V(I) equal,
    the same cell policy); with 4 speeds (moves 0.25 .. 1 of the step, 64 actions) V(I) is at
    least that (the action sets nest), within 1e-9."""
    plain = world_of(load_experiment(QUICK, ["env.actions.reference_headings=16"]))
    one = world_of(
        load_experiment(QUICK_SPEED, ["env.actions.reference_headings=16", "env.actions.reference_speeds=1"])
    )
    four = world_of(load_experiment(QUICK_SPEED, ["env.actions.reference_headings=16"]))
    assert four.dp_reference(30).grid.model.moves.shape == (64, 2)
    assert four._ref_names[:4] == ("0deg@0.25", "0deg@0.5", "0deg@0.75", "0deg@1")
    refs = [w.dp_reference(30) for w in (plain, one, four)]
    for eta in (15.0, 70.0):
        a, b, c = (r.solve(1.0, 5.0, eta) for r in refs)
        assert float(a.q_start.max()) == float(b.q_start.max())
        np.testing.assert_array_equal(a.policy, b.policy)
        assert float(c.q_start.max()) >= float(a.q_start.max()) - 1e-9


# --------------------------------------------------------------------------------------------
# The actor-critic's policy at full speed is the world without speed's


def _weights(world, speed_row=None, seed=4):
    """Near-east heading weights (3 runs, N(0, 0.02) per weight, so mu(s) is about east) of the
    corridor's features; with ``speed_row`` the speed head's row set to it (100: mu_u >= 100,
    logistic exactly 1.0)."""
    f = world.spec.n_features
    w = np.random.default_rng(seed).normal(0.0, 0.02, (3, 2, f))
    if speed_row is None:
        return w
    return np.concatenate([w, np.full((3, 1, f), float(speed_row))], axis=1)


def _corridor_world(speed: bool):
    from riskrl.base.config import validate

    raw = corridor_raw()
    if speed:
        raw["env"]["actions"] = dict(SPEED_ACTIONS)
    return world_of(validate(raw, "x"))


def test_a_speed_head_at_full_speed_judges_as_the_world_without_speed():
    """The corridor: 3 near-east mean-heading policies (seed 4), 2,000 MC rollouts each (PHASE_MC,
    master 0, cap 50) and 300 TD(0) episodes (PHASE_TD): with a speed head saturated at v = 1 on
    the speed world the counts, steps, travel and TD values equal the policies' without speed
    exactly (same streams, same draws at std 0); at v = 0.5 (speed row 0) the counts differ."""
    plain, speedy = _corridor_world(False), _corridor_world(True)
    rewards, streams = RewardSpec(1.0, 5.0), rng.stream_states(0, np.arange(3), rng.PHASE_MC)
    a = mc_mean_heading(plain.model, plain.spec, _weights(plain), rewards, 2000, 50, streams)
    b = mc_mean_heading(speedy.model, speedy.spec, _weights(speedy, 100.0), rewards, 2000, 50, streams)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.counts[:, 0].min() > 0 and a.counts[:, 1].min() > 0, a.counts  # goals and failures
    half = mc_mean_heading(speedy.model, speedy.spec, _weights(speedy, 0.0), rewards, 2000, 50, streams)
    assert not np.array_equal(half.counts, a.counts)
    td = TDSpec(50, True, 100, 1e6)
    td_streams = rng.stream_states(0, np.arange(3), rng.PHASE_TD)
    alpha = np.full(300, 0.05)
    ta = td_heading(plain.model, plain.spec, _weights(plain), alpha, td, td_streams)
    tb = td_heading(speedy.model, speedy.spec, _weights(speedy, 100.0), alpha, td, td_streams)
    np.testing.assert_array_equal(ta[1], tb[1])
    assert ta[2] == tb[2]


def test_train_and_estimate_risk_of_a_speed_world(tmp_path):
    """`riskrl train` + `estimate-risk --method mc` on the speed example (2 seeds, eta 15, 2,000
    episodes, 300 rollouts): weights (2, 3, F), train.csv has q_start_speed in (0, 1)."""
    out = tmp_path / "run"
    sets = ["train.seeds=2", "train.episodes=2000", "rewards.eta=[15]", "risk.mc_episodes=300"]
    cli = CliRunner()
    args = ["train", QUICK_SPEED, "--out", str(out), *[x for s in sets for x in ("--set", s)]]
    res = cli.invoke(app, args)
    assert res.exit_code == 0, res.output
    weights = np.load(out / "weights.npz")["weights"]
    assert weights.shape[:2] == (2, 3) and np.abs(weights[:, SPEED]).max() > 0
    train = pd.read_csv(out / "train.csv")
    assert train["q_start_speed"].between(0, 1).all() and train["q_start_speed"].std() > 0
    res = cli.invoke(app, ["estimate-risk", str(out), "--method", "mc"])
    assert res.exit_code == 0, res.output
    assert pd.read_csv(out / "risk_summary.csv")["p_fail_mc"].between(0, 1).all()


# --------------------------------------------------------------------------------------------
# evaluate


def test_full_speed_policies_evaluate_as_angle_policies(corridor, speed_corridor, tmp_path):
    """The corridor (4,000 rollouts, --seed 0 on both worlds: the same streams): east at speed 1
    on the speed world, as a callable and as an ``x, y, angle, speed`` lattice, gives the P_fail
    of east on the world without speed exactly; to the goal at half speed differs from full."""
    east = _eval(corridor, POL + "east", tmp_path / "a", seed=0)
    full = _eval(speed_corridor, POL + "east_full_speed", tmp_path / "b", seed=0)
    assert (full.p_fail_mc, full.steps_mc) == (east.p_fail_mc, east.steps_mc)
    assert full.start_action == "0@1"
    lat = tmp_path / "full.csv"
    lattice_csv(lat, None, values=np.zeros, seed=0)
    frame = pd.read_csv(lat)
    frame["speed"] = 1.0
    frame.to_csv(lat, index=False)
    row = _eval(speed_corridor, str(lat), tmp_path / "c", seed=0)
    plain_lat = _eval(
        corridor, lattice_csv(tmp_path / "plain.csv", None, values=np.zeros, seed=0), tmp_path / "d", seed=0
    )
    assert row.p_fail_mc == plain_lat.p_fail_mc
    slow = _eval(speed_corridor, POL + "to_goal_half_speed", tmp_path / "e", seed=0)
    assert slow.steps_mc != full.steps_mc


def test_a_speed_policy_in_the_dp_model():
    """The DP model (30 x 30 cells) of the moves ``riskrl evaluate --method dp`` steps a speed
    policy by (``angle_eval.step_moves``: v * step * (cos, sin)): east at speed 1
    on the speed world has exactly the DP values of east on the world without speed; to the
    goal at half speed moves half as far per step, so it takes more steps than at full speed.
    Fails if a speed policy's DP moves ignore or misread the speed column."""
    from riskrl.worlds.angle_dp import move_dp_values
    from riskrl.worlds.angle_eval import step_moves
    from riskrl.worlds.foreign import Selection
    from tests.test_angle_policies import world_of_raw

    raw = corridor_raw()
    plain = world_of_raw(raw)
    raw["env"]["actions"] = dict(SPEED_ACTIONS)
    fast = world_of_raw(raw)

    def dp(world, name):
        pol = world.foreign.read_policy(POL + name, Selection())
        return move_dp_values(world, lambda s: step_moves(world, pol, s), math.nan, lambda _: None, 30)

    east, full = dp(plain, "east"), dp(fast, "east_full_speed")
    assert list(east) == list(full) and all(full[k] == east[k] for k in east), (east, full)
    assert dp(fast, "to_goal_half_speed")["steps_dp"] > dp(plain, "to_goal")["steps_dp"]


def test_the_lattice_kernel_takes_speeds():
    """mc_lattice_angles with an (R, NX, NY, 2) table of speed 1 is the (R, NX, NY) angle table's
    Monte Carlo exactly (the quick world, east everywhere, 500 rollouts)."""
    model = build_continuous(load_experiment(QUICK_SPEED).env)
    angles = np.full((1, 6, 6), -math.pi / 2)
    lattice = np.array([0.1, 0.1, 0.1, 0.1])
    streams = rng.stream_states(0, np.arange(1), rng.PHASE_MC)
    a = mc_lattice_angles(model, angles, lattice, RewardSpec(1.0, 5.0), 500, 100, streams)
    b = mc_lattice_angles(
        model, np.stack([angles, np.ones_like(angles)], -1), lattice, RewardSpec(1.0, 5.0), 500, 100, streams
    )
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        ("east", "returned shape (1,) for 1 states; this world's action is (angle, speed)"),
        ("speed_too_high", "returned speed 1.5 for state 0; expected a factor in [0, 1]"),
        ("speed_nan", "returned (angle, speed) (0.0, nan) for state 0; expected finite numbers"),
    ],
)
def test_bad_speed_policies_are_one_line_exit_2(speed_corridor, tmp_path, policy, message):
    out = tmp_path / "e"
    res = CliRunner().invoke(app, ["evaluate", str(speed_corridor), POL + policy, "--out", str(out)])
    assert res.exit_code == 2 and message in res.output and POL + policy in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1 and not out.exists()


def test_bad_speed_lattices_are_one_line_exit_2(corridor, speed_corridor, tmp_path):
    base = pd.read_csv(lattice_csv(tmp_path / "east.csv", None, values=np.zeros))
    base.to_csv(tmp_path / "nospeed.csv", index=False)
    base.assign(speed=1.0).to_csv(tmp_path / "speed.csv", index=False)
    bad = base.assign(speed=1.0)
    bad.loc[5, "speed"] = 1.2
    bad.to_csv(tmp_path / "high.csv", index=False)
    cases = [
        (speed_corridor, "nospeed.csv", "expected x, y, angle, speed (radians, speed factors in [0, 1]"),
        (speed_corridor, "high.csv", "line 7: speed 1.2 is outside [0, 1]"),
        (corridor, "speed.csv", "has a speed column, but this world has no speed factor"),
    ]
    for world, name, message in cases:
        out = tmp_path / "e"
        res = CliRunner().invoke(app, ["evaluate", str(world), str(tmp_path / name), "--out", str(out)])
        assert res.exit_code == 2 and message in res.output and name in res.output, res.output
        assert len(res.output.strip().splitlines()) == 1 and not out.exists()


# --------------------------------------------------------------------------------------------
# Gymnasium


def test_the_gymnasium_envs_of_a_speed_world(speed_corridor):
    """riskrl/Continuous-v0 on the speed corridor: Box((-pi, 0), (pi, 1), (2,)), check_env
    passes; a misshapen action is a ValueError. The native vector env, 3 copies (seed 5, 60 steps
    of random (angle, speed) in [-1, 1] x [-0.2, 1.2]: speeds outside [0, 1] are clipped):
    every step equals ``move_heading`` + ``classify`` with its own draws replayed, autoresets
    included; one copy equals the single env step for step over its first episode."""
    gym = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import riskrl.gym  # noqa: F401
    from riskrl.envs.continuous import classify
    from riskrl.gym.continuous import ContinuousEnv
    from riskrl.gym.vector import ContinuousVectorEnv

    single = ContinuousEnv(experiment=str(speed_corridor))
    box = gym.spaces.Box(np.array([-np.pi, 0.0]), np.array([np.pi, 1.0]), (2,), np.float64)
    assert single.action_space == box
    check_env(single, skip_render_check=True)
    with pytest.raises(ValueError, match="shape \\(2,\\)"):
        single.step(np.array([0.0]))
    acts = np.random.default_rng(0).uniform([-1.0, -0.2], [1.0, 1.2], (60, 2))
    obs, _ = single.reset(seed=3)
    vec = ContinuousVectorEnv(1, experiment=str(speed_corridor))
    assert vec.single_action_space == box and vec.action_space.shape == (1, 2)
    vobs, _ = vec.reset(seed=3)
    np.testing.assert_array_equal(obs, vobs[0])
    for a in acts:
        obs, reward, term, trunc, info = single.step(a)
        vobs, vreward, vterm, vtrunc, vinfo = vec.step(a[None])
        np.testing.assert_array_equal(obs, vobs[0])
        assert (reward, term, trunc, info["outcome"]) == (
            vreward[0],
            vterm[0],
            vtrunc[0],
            vinfo["outcome"][0],
        )
        if term or trunc:
            break
    venv = ContinuousVectorEnv(3, experiment=str(speed_corridor))
    state, _ = venv.reset(seed=5)
    twin = np.random.default_rng()
    twin.bit_generator.state = venv.np_random.bit_generator.state
    m, done, outcomes = venv.model, np.zeros(3, bool), set()
    for k in range(60):
        a = np.random.default_rng(k).uniform([-1.0, -0.2], [1.0, 1.2], (3, 2))
        noise = twin.standard_normal((3, 2))
        obs, reward, term, trunc, info = venv.step(a)
        for i in range(3):
            if done[i]:
                state[i], done[i] = m.start, False
                assert (obs[i] == m.start).all()
                continue
            x2, y2 = move_heading(m.step, m.noise_std, state[i, 0], state[i, 1], a[i, 0], a[i, 1], *noise[i])
            kind = classify(m.box, m.obstacles, m.goals, m.segment, state[i, 0], state[i, 1], x2, y2)
            assert term[i] == (kind != 0)
            state[i] = (x2, y2)
            np.testing.assert_array_equal(obs[i], np.clip(state[i], venv.low, venv.high))
            done[i] = term[i] or trunc[i]
            outcomes.add(info["outcome"][i])
    assert {"goal", "fail"} <= outcomes
    for bad in (np.zeros((3, 1)), np.array([[0.0, 1.0], [np.nan, 1.0], [0.0, 1.0]])):
        with pytest.raises(ValueError, match="speed factor"):
            venv.step(bad)
