"""Free heading angles in the continuous world (issue 19, second part): the config and the angle
step (``envs.continuous.move_angle``), the Lagrangian actor-critic kernel
(``algorithms.actor_critic``) against the plain-Python reference of ``tests/naive.py`` (same
draws), its determinism across threads and seed subsets, and a learning check."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from riskrl.algorithms.actor_critic import (
    ACTOR,
    CRITIC,
    SPEED,
    ActorCriticSpec,
    actor_critic,
    mc_mean_heading,
)
from riskrl.algorithms.common import RewardSpec
from riskrl.algorithms.features import build_features
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng
from riskrl.base.config import ConfigError, Features, Schedule, validate
from riskrl.base.config_envs import ContinuousEnv
from riskrl.envs.continuous import angle_step, build_continuous, continuous_step, heading_table, wrap_angle
from riskrl.worlds.training import runs_of
from tests import naive
from tests.test_continuous import paper_raw

CONTINUOUS = {"type": "continuous"}


def angle_raw(**overrides) -> dict:
    raw = paper_raw(**overrides)
    raw["env"]["actions"] = dict(CONTINUOUS)
    return raw


# --------------------------------------------------------------------------------------------
# Config and step


def angle_env(**changes) -> ContinuousEnv:
    return ContinuousEnv.model_validate(angle_raw()["env"] | changes)


def test_continuous_actions_are_recorded_and_sarsa_refuses_them():
    env = angle_env()
    assert env.actions.type == "continuous"
    assert env.model_dump(mode="json")["actions"] == CONTINUOUS | {"reference_headings": 64}  # recorded
    model = build_continuous(env)
    assert model.moves.shape == (0, 2) and model.headings.shape == (0, 2)
    raw = angle_raw()
    raw["train"]["algorithm"] = "sarsa"
    with pytest.raises(ConfigError, match=r"train\.algorithm: sarsa needs a finite action set"):
        validate(raw, "x")


def test_angle_step_is_the_heading_step_at_each_heading_and_wraps():
    """At theta_k = 2 pi k / 16 the angle step moves as heading k of 16 (to 1e-15: the angle is
    wrapped to [-pi, pi) first, which may change cos / sin by an ulp); 500 random steps (seed 1)
    of the paper world with segment collision give the same end kinds. An angle and the same
    angle plus or minus 2 pi move the same to 1e-15."""
    model = build_continuous(angle_env(collision="segment"))
    heads = build_continuous(angle_env(collision="segment", actions={"type": "headings", "count": 16}))
    np.testing.assert_array_equal(heads.headings, heading_table(16))
    gen = np.random.default_rng(1)
    for _ in range(500):
        x, y = gen.uniform(0.05, 0.65, 2)
        k = int(gen.integers(16))
        n1, n2 = gen.standard_normal(2)
        got = angle_step(model, x, y, 2.0 * math.pi * k / 16, n1, n2)
        want = continuous_step(heads, x, y, k, n1, n2)
        np.testing.assert_allclose(got[:2], want[:2], rtol=0, atol=1e-15)
        assert got[2] == want[2]
        theta = gen.uniform(-math.pi, math.pi)
        for shifted in (theta + 2.0 * math.pi, theta - 2.0 * math.pi, theta + 6.0 * math.pi):
            np.testing.assert_allclose(
                angle_step(model, x, y, shifted, n1, n2)[:2], angle_step(model, x, y, theta, n1, n2)[:2],
                rtol=0, atol=1e-15,
            )  # fmt: skip


# --------------------------------------------------------------------------------------------
# The kernel against the plain-Python reference (same draws)

SMALL_TILES = {"type": "tile", "low": [0, 0], "high": [0.7, 0.7], "width": [0.2, 0.2], "tilings": 2}


SMALL_WORLD = {
    "type": "continuous",
    "box": [0, 0, 0.7, 0.7],
    "obstacles": [[0.3, 0.3, 0.4, 0.45]],
    "goals": [[0.55, 0.25, 0.7, 0.45]],
    "start": [0.15, 0.35],
    "collision": "segment",
    "actions": CONTINUOUS,
}


def small_setup(
    max_steps=15, episodes=120, std=0.6, ratio=0.5, gamma=0.98, explore=0.0, natural=False, speed=False,
    std_final=0.0,
):  # fmt: skip
    """A box with an obstacle between the start and a goal to the east (segment collision), 2
    coarse tilings, short episodes: goals, failures and truncations all occur. speed: the
    actions also take a speed factor (``{type: continuous, speed: true}``)."""
    world = SMALL_WORLD | {"actions": CONTINUOUS | {"speed": True}} if speed else SMALL_WORLD
    env = ContinuousEnv.model_validate(world)
    feat = Features.model_validate(SMALL_TILES)
    alpha = schedule_values(Schedule.model_validate({"type": "harmonic", "every": 20, "offset": 1}), episodes)
    settings = ActorCriticSpec(gamma, max_steps, 20, 1e6, std, ratio, explore, natural, std_final)
    return env, feat, alpha, settings


def naive_env_of(env) -> dict:
    keys = ("box", "obstacles", "goals", "start", "step", "noise_std", "collision")
    return {k: getattr(env, k) for k in keys}


@pytest.mark.parametrize(
    ("explore", "natural", "speed", "std_final"),
    [
        (0.0, False, False, 0.0), (0.5, True, False, 0.0), (0.0, False, True, 0.0), (0.5, True, True, 0.0),
        (0.0, False, False, 0.1), (0.5, True, True, 0.1),
    ],
)  # fmt: skip
def test_kernel_equals_reference_draw_for_draw(explore, natural, speed, std_final):
    """Small world, 2 seeds x 2 etas (3, 40) x 120 episodes, max_steps 15 (some truncations), gamma 0.98,
    sigma 0.6: the weights after the last episode equal the reference's to 1e-12 and the log
    (outcome counts, steps) exactly; q_start (v(I), mu(I)) to 1e-12. Also with half the episodes
    from exploring starts and the natural gradient (the default options), and with the speed
    head (weights (3, F), one more normal per step; q_start's third column the greedy speed), and
    with the std annealed from 0.6 to 0.1 (std_final; the plain gradient's 1 / sigma^2 too)."""
    env, feat, alpha, settings = small_setup(
        explore=explore, natural=natural, speed=speed, std_final=std_final
    )
    model, spec = build_continuous(env), build_features(feat)
    eta = np.array([3.0, 3.0, 40.0, 40.0])
    seeds = np.array([0, 1, 0, 1])
    streams = rng.stream_states(7, seeds, rng.PHASE_TRAIN)
    w, log, diverged = actor_critic(model, spec, RewardSpec(1.0, 5.0), eta, alpha, settings, streams)
    assert w.shape == (4, 3 if speed else 2, spec.n_features) and not diverged.any()
    nfeat = {"type": "tile", "low": feat.low, "high": feat.high, "width": feat.width, "tilings": 2}
    for r in range(4):
        gen = naive.generator(7, int(seeds[r]), rng.PHASE_TRAIN)
        weights, episodes = naive.one_step_actor_critic(
            naive_env_of(env),
            nfeat,
            1.0,
            5.0,
            0.98,
            eta[r],
            0.6,
            0.5,
            alpha,
            15,
            gen,
            explore,
            natural,
            speed,
            std_final,
        )
        np.testing.assert_allclose(w[r, ACTOR], weights[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(w[r, CRITIC], weights[1], rtol=0, atol=1e-12)
        if speed:
            np.testing.assert_allclose(w[r, SPEED], weights[2], rtol=0, atol=1e-12)
        outcomes = np.array([e[0] for e in episodes])
        from_i = np.array([e[4] for e in episodes])  # the log counts the episodes from I only
        assert from_i.all() if explore == 0 else 0.3 < from_i.mean() < 0.7
        for block in range(log.counts.shape[1]):
            sl = slice(block * 20, (block + 1) * 20)
            mine = [e for e in episodes[sl] if e[4]]
            want = np.bincount(outcomes[sl][from_i[sl]], minlength=3).tolist()
            assert log.counts[r, block].tolist() == want
            assert log.steps[r, block] == sum(e[1] for e in episodes[sl])  # all env steps
            np.testing.assert_allclose(log.ret[r, block], sum(e[2] for e in mine), atol=1e-9)
            np.testing.assert_allclose(log.q_start[r, block], episodes[sl][-1][3], rtol=0, atol=1e-12)
    assert np.abs(w[:, ACTOR]).max() > 0.01, "the actor should have moved"
    if speed:
        assert np.abs(w[:, SPEED]).max() > 0.01, "the speed head should have moved"
    totals = log.counts.sum(axis=(0, 1))
    assert totals.min() > 0, f"the test should see goals, failures and truncations: {totals}"


@pytest.mark.parametrize(("std", "speed"), [(0.0, False), (0.4, False), (0.0, True), (0.4, True)])
def test_mean_heading_monte_carlo_equals_reference(std, speed):
    """The small world, the weights of 4 runs after 120 episodes (as above): 300 rollouts of each
    policy (the mean heading, std 0; the stochastic policy, std 0.4), capped at 15 steps, from
    the PHASE_MC stream: counts and steps exact; also with the speed head."""
    env, feat, alpha, settings = small_setup(speed=speed)
    model, spec = build_continuous(env), build_features(feat)
    eta = np.array([3.0, 3.0, 40.0, 40.0])
    seeds = np.array([0, 1, 0, 1])
    train = rng.stream_states(7, seeds, rng.PHASE_TRAIN)
    w, _, _ = actor_critic(model, spec, RewardSpec(1.0, 5.0), eta, alpha, settings, train)
    streams = rng.stream_states(7, seeds, rng.PHASE_MC)
    mc = mc_mean_heading(model, spec, w, RewardSpec(1.0, 5.0), 300, 15, streams, group=eta, std=std)
    nfeat = {"type": "tile", "low": feat.low, "high": feat.high, "width": feat.width, "tilings": 2}
    for r in range(4):
        gen = naive.generator(7, int(seeds[r]), rng.PHASE_MC)
        counts, steps = naive.monte_carlo_mean_heading(
            naive_env_of(env),
            nfeat,
            list(w[r, ACTOR]),
            300,
            15,
            gen,
            std,
            list(w[r, SPEED]) if speed else None,
        )
        assert mc.counts[r].tolist() == counts and mc.steps[r] == steps
    occurring = ((mc.counts > 0).sum(axis=0) > 0).sum()
    assert occurring >= (2 if speed else 3), f"the outcomes should vary: {mc.counts}"  # speed: slow, no goal


def test_actor_critic_config_is_checked():
    """actor_critic needs continuous actions; train.actor_critic is for it only and is recorded
    only for it; with a constraint section its exploring starts must leave episodes from I."""
    raw = angle_raw()
    raw["train"]["algorithm"] = "actor_critic"
    exp = validate(raw, "x")
    assert exp.to_dict()["train"]["actor_critic"] == {
        "std": 0.35, "actor_ratio": 0.1, "explore": 0.5, "natural": True, "risk_policy": "mean",
    }  # fmt: skip
    assert "actor_critic" not in validate(paper_raw(), "x").to_dict()["train"]
    compass = paper_raw()
    compass["train"]["algorithm"] = "actor_critic"
    with pytest.raises(ConfigError, match=r"train\.algorithm: actor_critic needs env\.actions"):
        validate(compass, "x")
    sarsa = paper_raw()
    sarsa["train"]["actor_critic"] = {"std": 0.3}
    with pytest.raises(ConfigError, match=r"train\.actor_critic: only for"):
        validate(sarsa, "x")
    raw["train"]["actor_critic"] = {"std": 0.0}
    with pytest.raises(ConfigError, match=r"train\.actor_critic\.std"):
        validate(raw, "x")
    raw["train"]["actor_critic"] = {"explore": 1.0}
    raw["rewards"]["eta"] = None
    raw["constraint"] = {"delta": [0.3], "update_every": 100}
    with pytest.raises(ConfigError, match=r"train\.actor_critic\.explore: must be < 1 with a constraint"):
        validate(raw, "x")
    raw["train"]["actor_critic"] = None
    assert validate(raw, "x").constraint is not None  # online multipliers are wired to it


# --------------------------------------------------------------------------------------------
# Determinism: threads, seed subsets, chunks


class EveryN:
    def __init__(self, n: int):
        self.n = n

    def next(self, done: int, total: int) -> int:
        return self.n


@pytest.mark.parametrize(
    ("explore", "natural", "speed"), [(0.0, False, False), (0.5, True, False), (0.5, True, True)]
)
def test_runs_are_bit_identical_across_threads_seed_subsets_and_chunks(explore, natural, speed):
    """Small world, 6 seeds x 1 eta (8) x 120 episodes: 1 and 2 threads, all runs or only seeds
    {1, 4}, one call or chunks of 40 episodes give the same weights and logs, bit for bit; with
    the first options and with the defaults (exploring starts, natural gradient), and with the
    speed head."""
    import numba

    env, feat, alpha, settings = small_setup(explore=explore, natural=natural, speed=speed)
    model, spec, rewards = build_continuous(env), build_features(feat), RewardSpec(1.0, 5.0)
    seeds = np.arange(6)
    streams = rng.stream_states(11, seeds, rng.PHASE_TRAIN)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = actor_critic(model, spec, rewards, np.full(6, 8.0), alpha, settings, streams)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = actor_critic(model, spec, rewards, np.full(6, 8.0), alpha, settings, streams)
        chunked = actor_critic(model, spec, rewards, np.full(6, 8.0), alpha, settings, streams, EveryN(40))
        sub = actor_critic(model, spec, rewards, np.full(2, 8.0), alpha, settings, streams[[1, 4]])
    finally:
        numba.set_num_threads(before)
    for other in (two, chunked):
        np.testing.assert_array_equal(one[0], other[0])
        for a, b in zip(one[1], other[1], strict=True):
            np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(one[0][[1, 4]], sub[0])
    for a, b in zip(one[1], sub[1], strict=True):
        np.testing.assert_array_equal(a[[1, 4]], b)
    assert len({one[0][r].tobytes() for r in range(6)}) == 6, "seeds should differ"


# --------------------------------------------------------------------------------------------
# Learning


OPEN_NORTH = {
    "type": "continuous",
    "box": [0, 0, 0.6, 1.0],
    "goals": [[0, 0.85, 0.6, 1.0]],
    "start": [0.3, 0.15],
    "actions": CONTINUOUS,
}


def test_mean_heading_at_the_start_turns_to_the_goal():
    """An open box with the goal strip to the north (heading pi / 2), the start 0.7 below it;
    the policy starts at mu = 0 (east), pi / 2 away. eta 10, step cost 1, goal reward 5, sigma
    0.5, critic alpha 0.2 (constant), actor ratio 0.05, tiles 0.2 wide x 2 tilings, 1500
    episodes, 8 seeds (master 3). Measured: |mu(I) - pi/2| 0.03..0.52 (mean 0.25: the return is
    flat near pi / 2, every heading within ~0.5 reaches the goal in as many steps), last block
    396 / 400 goals. Checked: every seed within 0.75 of pi / 2, their mean within 0.4, and
    >= 95% of the last 50 episodes of all seeds at the goal."""
    env = ContinuousEnv.model_validate(OPEN_NORTH)
    feat = Features.model_validate(
        {"type": "tile", "low": [0, 0], "high": [0.6, 1.0], "width": [0.2, 0.2], "tilings": 2}
    )
    episodes = 1500
    settings = ActorCriticSpec(1.0, 100, 50, 1e6, 0.5, 0.05)
    streams = rng.stream_states(3, np.arange(8), rng.PHASE_TRAIN)
    w, log, diverged = actor_critic(
        build_continuous(env), build_features(feat), RewardSpec(1.0, 5.0), np.full(8, 10.0),
        np.full(episodes, 0.2), settings, streams,
    )  # fmt: skip
    assert not diverged.any()
    mu = np.array([wrap_angle(m) for m in log.q_start[:, -1, 1]])
    err = np.abs(mu - math.pi / 2)
    assert err.max() < 0.75 and err.mean() < 0.4, err
    last = log.counts[:, -1].sum(axis=0)
    assert last[0] >= 0.95 * last.sum(), last


# --------------------------------------------------------------------------------------------
# The commands: train.algorithm actor_critic, estimate-risk --method mc


def test_train_and_estimate_risk_mc_on_the_quick_experiment(tmp_path, monkeypatch):
    """experiments/quick-continuous-ac.yaml at 2 seeds x 300 episodes: train writes the weights
    (R, 2, F) and train.csv's v / mu columns; estimate-risk --method mc writes P_fail of the
    mean-heading policy, equal to mc_mean_heading's on the same streams; td is refused (exit 2)."""
    from typer.testing import CliRunner

    from riskrl.algorithms.actor_critic import mc_mean_heading
    from riskrl.base.config import load_experiment
    from riskrl.cli import app
    from riskrl.worlds import world_of

    out = tmp_path / "run"
    sets = ["--set", "train.episodes=300", "--set", "train.seeds=2", "--set", "risk.mc_episodes=400"]
    cli = CliRunner()
    res = cli.invoke(app, ["train", "experiments/quick-continuous-ac.yaml", "--out", str(out), *sets])
    assert res.exit_code == 0, res.output
    assert "actor-critic" in res.output and "mean heading" in res.output
    weights = np.load(out / "weights.npz")["weights"]
    exp = load_experiment(out / "config.yaml")
    world = world_of(exp)
    assert weights.shape == (4, 2, world.spec.n_features)
    train = pd.read_csv(out / "train.csv")
    assert {"q_start_v", "q_start_mu"} <= set(train.columns)
    res = cli.invoke(app, ["estimate-risk", str(out), "--method", "mc"])
    assert res.exit_code == 0, res.output
    risk = pd.read_csv(out / "risk_summary.csv")
    assert (risk["mc_episodes"] == 400).all() and (risk["start_action"] == "mu").all()
    runs = runs_of(world.exp)
    mc = mc_mean_heading(
        world.model, world.spec, weights, RewardSpec(1.0, 5.0), 400, exp.risk.max_steps,
        runs.streams(exp.train.seed, rng.PHASE_MC),
    )  # fmt: skip
    np.testing.assert_array_equal(risk["p_fail_mc"].to_numpy(), mc.counts[:, 1] / 400)
    res = cli.invoke(app, ["estimate-risk", str(out), "--method", "td", "--set", "risk.episodes=200"])
    assert res.exit_code == 0, res.output
    assert pd.read_csv(out / "risk_summary.csv")["p_fail_td"].between(0, 1.05).all()
    # report: the heading field and the mean-heading paths are drawn (tests/test_angle_policies.py),
    # the paths figure's DP optimum at 30 cells per axis (tests/test_free_angle_paths.py)
    from riskrl.report import continuous_paths

    monkeypatch.setattr(continuous_paths, "RESOLUTION", 30)
    res = cli.invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    assert "skipped policy" not in res.output
    assert {p.name for p in (out / "figures").iterdir()} >= {
        "world.png",
        "training_outcomes.png",
        "policy.png",
    }


def test_solve_a_free_angle_over_its_reference_headings(tmp_path):
    """`riskrl solve` on a free-angle experiment solves the DP over env.actions.reference_headings
    K headings (here 4, 20 x 20 cells, eta 15, sweep on [0, 20], 500 rollouts): optimal.csv names
    headings (q_start_0deg ...) and its V(I) is the same world's over {type: headings, count: 4}
    (the reference is that DP, not an approximation of it)."""
    from typer.testing import CliRunner

    from riskrl.base.config import load_experiment
    from riskrl.cli import app
    from riskrl.worlds import world_of

    out = tmp_path / "solve"
    sets = ["env.actions.reference_headings=4", "rewards.eta=[15]", "risk.mc_episodes=500"]
    args = ["solve", "experiments/quick-continuous-ac.yaml", "--out", str(out), "--resolution", "20"]
    res = CliRunner().invoke(app, [*args, "--eta-max", "20", *[x for s in sets for x in ("--set", s)]])
    assert res.exit_code == 0, res.output
    opt = pd.read_csv(out / "optimal.csv")
    assert {f"q_start_{a}deg" for a in (0, 90, 180, 270)} <= set(opt.columns)
    assert opt["start_action"].str.endswith("deg").all()
    assert set(pd.read_csv(out / "optimal_policy.csv")["action"]) <= {"0deg", "90deg", "180deg", "270deg"}
    heads = load_experiment(
        "experiments/quick-continuous-ac.yaml",
        ["env.actions={type: headings, count: 4}", "train.algorithm=sarsa", "train.actor_critic=null"],
    )
    sol = world_of(heads).dp_reference(20).solve(1.0, 5.0, 15.0)
    assert opt["v_start"].iloc[0] == pytest.approx(float(sol.q_start.max()), abs=1e-12)


def test_the_free_angle_reference_improves_as_its_headings_grow():
    """The paper world (the quick experiment's), 30 x 30 cells, eta 15 and 70: the DP
    reference's V(I) (= -J) over reference_headings K = 4, 8, 16 never falls (the heading sets
    nest, so the optimum over more headings is at least as good), within 1e-9, and 16 headings
    beat 4 by more than 1. Measured: eta 15 -12.32, -8.67, -5.58; eta 70 -29.70, -20.35, -13.88
    (cf. docs/continuous-results.md at 120 cells)."""
    from riskrl.base.config import load_experiment
    from riskrl.worlds import world_of

    for eta in (15.0, 70.0):
        values = []
        for k in (4, 8, 16):
            exp = load_experiment(
                "experiments/quick-continuous-ac.yaml", [f"env.actions.reference_headings={k}"]
            )
            values.append(float(world_of(exp).dp_reference(30).solve(1.0, 5.0, eta).q_start.max()))
        assert np.all(np.diff(values) >= -1e-9), (eta, values)
        assert values[-1] > values[0] + 1.0, (eta, values)  # and finer headings do help here


def test_the_gymnasium_env_of_a_free_angle_has_a_box_action_and_steps_by_the_angle():
    """riskrl/Continuous-v0 on quick-continuous-ac.yaml: Box(-pi, pi, (1,)) actions (check_env
    passes); 50 steps of random angles (seed 0, some outside [-pi, pi), wrapped) end where the
    formula x + beta1 cos(theta) + sigma n1 (y likewise) says with the env's own two normal draws
    (tolerance 1e-12); a non-finite or misshapen angle is refused (the native vector env:
    tests/test_angle_policies.py)."""
    gym = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import riskrl.gym  # noqa: F401 (registers the ids)

    path = "experiments/quick-continuous-ac.yaml"
    from tests.conftest import ROOT

    env = gym.make("riskrl/Continuous-v0", experiment=str(ROOT / path), max_steps=0)
    u = env.unwrapped
    assert isinstance(env.action_space, gym.spaces.Box) and env.action_space.shape == (1,)
    check_env(u, skip_render_check=True)
    gen = np.random.default_rng(0)
    beta, sigma = u.model.step, u.model.noise_std
    compared, terminated = 0, True
    while compared < 50:
        if terminated:  # a new episode in the open region east of the obstacle
            obs, _ = env.reset(seed=compared, options={"start": (0.55, 0.4)})
            twin = np.random.default_rng()
            twin.bit_generator.state = u.np_random.bit_generator.state  # the env's draws, replayed
        theta = float(gen.uniform(-4.0, 4.0))
        n1, n2 = twin.standard_normal(2)
        move = np.array([beta[0] * math.cos(theta), beta[1] * math.sin(theta)])
        want = obs + move + sigma * np.array([n1, n2])
        obs, _, terminated, _, _ = env.step(np.array([theta]))
        np.testing.assert_allclose(obs, want, rtol=0, atol=1e-12)
        compared += 1
    for bad in (np.array([np.nan]), np.array([0.0, 1.0])):
        with pytest.raises(ValueError, match="finite heading angle"):
            env.step(bad)
