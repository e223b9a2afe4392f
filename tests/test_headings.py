"""K-heading action sets in the continuous world (issue 19, first part): the config, the step,
SARSA / TD(0) / MC over K headings against the plain-Python references of ``tests/naive.py``
(same draws), the DP reference over K headings, the commands on a heading experiment."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng
from riskrl.base.config import ConfigError, validate
from riskrl.cli import app
from riskrl.envs.continuous import ACTIONS, build_continuous, continuous_step
from riskrl.exact.continuous_dp import ContinuousReference
from riskrl.worlds import world_of
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import train
from tests import naive
from tests.test_continuous import naive_env, naive_feat, paper_raw

TILES = {"type": "tile", "low": [0, 0], "high": [0.7, 0.7], "width": [0.1, 0.1]}


def heading_raw(count: int, **overrides) -> dict:
    raw = paper_raw(**overrides)
    raw["env"]["actions"] = {"type": "headings", "count": count}
    return raw


def heading_env(exp) -> dict:
    return naive_env(exp) | {"actions": exp.env.actions.model_dump()}


# --------------------------------------------------------------------------------------------
# Config and step


def test_four_headings_are_the_compass_up_to_a_permutation_and_rounding():
    """Heading k of 4 (0, 90, 180, 270 degrees) is compass action E, N, W, S. cos(pi / 2) is
    6.1e-17, not 0, so the moves agree only to rounding: compared with atol 1e-15 (absolute, on
    moves of 0.1), and the same holds for 1,000 random steps (seed 0) of the paper world, whose
    end kinds must be equal (no random point lies within 1e-15 of an edge)."""
    compass = build_continuous(validate(paper_raw(), "c").env)
    four = build_continuous(validate(heading_raw(4), "h").env)
    perm = [ACTIONS.index(a) for a in ("E", "N", "W", "S")]
    np.testing.assert_allclose(four.moves, compass.moves[perm], rtol=0, atol=1e-15)
    assert not np.array_equal(four.moves, compass.moves[perm])  # really only up to rounding
    # The compass table itself is exact: +-beta on one axis, 0.0 on the other.
    b1, b2 = compass.step
    assert compass.moves.tolist() == [[0.0, b2], [-b1, 0.0], [0.0, -b2], [b1, 0.0]]
    gen = np.random.default_rng(0)
    for _ in range(1000):
        x, y = gen.uniform(0.1, 0.7, 2)
        n1, n2 = gen.standard_normal(2)
        k = int(gen.integers(4))
        x2, y2, kind = continuous_step(four, x, y, k, n1, n2)
        cx2, cy2, ckind = continuous_step(compass, x, y, perm[k], n1, n2)
        assert abs(x2 - cx2) <= 1e-15 and abs(y2 - cy2) <= 1e-15 and kind == ckind


def test_heading_moves_are_evenly_spaced_counter_clockwise_from_east():
    """K = 8, step (0.1, 0.2): heading k moves (0.1 cos(k pi / 4), 0.2 sin(k pi / 4))."""
    raw = heading_raw(8)
    raw["env"]["step"] = [0.1, 0.2]
    model = build_continuous(validate(raw, "h").env)
    for k in range(8):
        t = 2 * math.pi * k / 8
        assert model.moves[k].tolist() == pytest.approx([0.1 * math.cos(t), 0.2 * math.sin(t)], abs=1e-15)
    assert world_of(validate(raw, "h")).action_names == tuple(f"{45 * k:g}deg" for k in range(8))


def test_compass_config_records_no_actions_key_and_headings_round_trip():
    compass = validate(paper_raw(), "c")
    assert "actions" not in compass.to_dict()["env"]  # config.yaml of existing runs unchanged
    heads = validate(heading_raw(16), "h")
    assert heads.to_dict()["env"]["actions"] == {"type": "headings", "count": 16}
    assert validate(heads.to_dict(), "again") == heads


@pytest.mark.parametrize(
    "actions, said",
    [
        ({"type": "headings", "count": 0}, "env.actions.headings.count"),
        ({"type": "headings", "count": 2.5}, "env.actions.headings.count"),
        ({"type": "headings"}, "env.actions.headings.count"),
        ({"type": "spiral"}, "env.actions"),
        ({"type": "compass", "count": 4}, "env.actions.compass.count"),
    ],
)
def test_bad_action_sets_name_the_file_and_key(tmp_path, write_yaml, actions, said):
    raw = paper_raw()
    raw["env"]["actions"] = actions
    path = write_yaml(raw)
    result = CliRunner().invoke(app, ["train", str(path), "--out", str(tmp_path / "never")])
    assert result.exit_code == 2
    message = result.output.strip()
    assert len(message.splitlines()) == 1 and "Traceback" not in message
    assert str(path) in message and said in message, message
    with pytest.raises(ConfigError):
        validate(raw, "x")


# --------------------------------------------------------------------------------------------
# Kernels over K headings against the plain-Python references (same draws)


@pytest.mark.parametrize(
    "count, features, collision",
    [
        (8, TILES | {"tilings": 1}, "endpoint"),
        (5, TILES | {"tilings": 2}, "segment"),
    ],
    ids=["8-headings", "5-headings-2-tilings-segment"],
)
def test_sarsa_td_and_mc_over_headings_match_reference(count, features, collision):
    """2 seeds x 2 etas x 300 episodes, max_steps 12 (some truncations): SARSA's weights and log
    exact; then TD(0) (200 episodes) and MC (300) of each greedy policy exact."""
    raw = heading_raw(count, train__max_steps=12)
    raw["features"] = features
    raw["env"]["collision"] = collision
    exp = validate(raw, "tiny")
    world = world_of(exp)
    res = train(world)
    assert res.params.shape[1] == count and not res.diverged.any()
    env, feat = heading_env(exp), naive_feat(exp)
    values = schedule_values(exp.train.schedule, exp.train.episodes)
    tr = exp.train
    for r in range(res.runs.n):
        gen = naive.generator(tr.seed, int(res.runs.seed[r]), rng.PHASE_TRAIN)
        w, episodes = naive.semi_gradient_sarsa_headings(
            env, feat, 1.0, 5.0, 1.0, res.runs.eta[r], values, values, tr.max_steps, gen
        )
        np.testing.assert_array_equal(res.params[r], np.array(w))
        outcomes = np.array([e[0] for e in episodes])
        for block in range(res.log.counts.shape[1]):
            sl = slice(block * tr.log_every, (block + 1) * tr.log_every)
            assert res.log.counts[r, block].tolist() == np.bincount(outcomes[sl], minlength=3).tolist()
            assert res.log.steps[r, block] == sum(e[1] for e in episodes[sl])
            np.testing.assert_array_equal(res.log.q_start[r, block], episodes[sl][-1][3])
    assert res.log.counts[:, :, 2].sum() > 0, "the test should exercise truncation"
    risk = estimate_risk(world, res.runs, res.policy)
    alpha = schedule_values(exp.risk.schedule, exp.risk.episodes)
    for r in range(res.runs.n):
        seed = int(res.runs.seed[r])
        w = res.params[r]
        gen = naive.generator(tr.seed, seed, rng.PHASE_TD)
        _, trace = naive.semi_gradient_td0_headings(env, feat, w, alpha, exp.risk.max_steps, True, gen)
        rk = exp.risk
        ends = [min((b + 1) * rk.log_every, rk.episodes) - 1 for b in range(risk.td_trace.shape[1])]
        np.testing.assert_array_equal(risk.td_trace[r], [trace[e] for e in ends])
        gen = naive.generator(tr.seed, seed, rng.PHASE_MC)
        counts, steps = naive.monte_carlo_headings(env, feat, w, rk.mc_episodes, rk.max_steps, gen)
        assert risk.mc.counts[r].tolist() == counts and risk.mc.steps[r] == steps


# --------------------------------------------------------------------------------------------
# The DP reference over K headings


def test_dp_value_does_not_decrease_as_headings_double():
    """4 -> 8 -> 16 headings nest (each set contains the one before), so the DP optimum
    V(I) = max travel - eta P_fail cannot decrease (the cost J = -V cannot increase); paper world
    at 24 cells per axis, eta 15 and 70. Tolerance 1e-6: value iteration stops at 1e-9 per
    sweep, and 4 headings are the compass only up to rounding."""
    exp = validate(paper_raw(), "c")
    values = {}
    for count in (4, 8, 16):
        model = build_continuous(validate(heading_raw(count), "h").env)
        ref = ContinuousReference.build(model, 24)
        values[count] = [ref.solve(1.0, 5.0, eta).q_start.max() for eta in exp.rewards.eta]
    for lo, hi in ((4, 8), (8, 16)):
        for v_lo, v_hi in zip(values[lo], values[hi], strict=True):
            assert v_hi >= v_lo - 1e-6, values
    assert values[16][1] > values[4][1] + 1.0, values  # and finer headings do help here


# --------------------------------------------------------------------------------------------
# Commands


def test_cli_run_and_solve_on_a_heading_experiment(tmp_path, write_yaml):
    """train + estimate-risk write (R, K, F) weights and name start actions by angle; solve's
    tables name the DP's headings the same way."""
    path = write_yaml(heading_raw(8))
    out = tmp_path / "run"
    cli = CliRunner()
    result = cli.invoke(app, ["run", str(path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    with np.load(out / "weights.npz") as z:
        assert z["weights"].shape == (4, 8, 64)
    names = {f"{45 * k:g}deg" for k in range(8)}
    summary = pd.read_csv(out / "risk_summary.csv")
    assert set(summary["start_action"]) <= names and summary["p_fail_mc"].notna().all()
    solved = tmp_path / "solved"
    args = ["solve", str(path), "--out", str(solved), "--resolution", "24", "--eta-max", "20"]
    result = cli.invoke(app, args)
    assert result.exit_code == 0, result.output
    optimal = pd.read_csv(solved / "optimal.csv")
    assert [f"q_start_{a}" for a in sorted(names, key=lambda s: float(s[:-3]))] == [
        c for c in optimal.columns if c.startswith("q_start_")
    ]
    assert set(optimal["start_action"]) <= names
    assert set(pd.read_csv(solved / "optimal_policy.csv")["action"]) <= names
    assert set(pd.read_csv(solved / "breakpoints.csv")["start_action"]) <= names
    # riskrl evaluate reads the DP's lattice of headings back (by name)
    lattice = str(solved / "optimal_policy.csv")
    args = ["evaluate", str(path), lattice, "--eta", "15", "--method", "mc", "--out", str(tmp_path / "ev")]
    result = cli.invoke(app, args)
    assert result.exit_code == 0, result.output
    row = pd.read_csv(tmp_path / "ev" / "evaluation.csv").iloc[0]
    best = optimal[optimal["eta"] == 15].iloc[0]
    assert row["start_action"] == best["start_action"]
    # the same cell policy, rolled out by a different kernel and stream: 300 episodes each, so
    # the two MC estimates differ by ~0.04 (sd); 0.2 is 5 sd
    assert row["p_fail_mc"] == pytest.approx(best["p_fail"], abs=0.2)


# --------------------------------------------------------------------------------------------
# Gymnasium


def test_gym_env_and_vector_env_expose_k_headings():
    """PaperContinuous-v0 with ``actions=`` (16 headings): Discrete(16), check_env without
    warnings, a step of heading k is the model's move (same draws: the env's np_random), the
    native vector env takes 0..15 and refuses 16."""
    gymnasium = pytest.importorskip("gymnasium")
    import warnings

    from gymnasium.utils.env_checker import check_env

    import riskrl.gym  # noqa: F401  (registers the ids)
    from riskrl.envs.continuous import move

    actions = {"type": "headings", "count": 16}
    env = gymnasium.make("riskrl/PaperContinuous-v0", actions=actions).unwrapped
    assert env.action_space == gymnasium.spaces.Discrete(16)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=False)
    assert not caught, [str(w.message) for w in caught]
    obs, _ = env.reset(seed=3)
    want = env.np_random.bit_generator.state  # the draws the step will use
    gen = np.random.Generator(type(env.np_random.bit_generator)())
    gen.bit_generator.state = want
    n1, n2 = gen.standard_normal(2)
    m = env.model
    obs2 = env.step(5)[0]
    assert obs2.tolist() == list(move(m.moves, m.noise_std, obs[0], obs[1], 5, n1, n2))
    venv = gymnasium.make_vec(
        "riskrl/PaperContinuous-v0", num_envs=3, vectorization_mode="vector_entry_point", actions=actions
    )
    assert venv.single_action_space == gymnasium.spaces.Discrete(16)
    venv.reset(seed=0)
    venv.step(np.array([0, 8, 15]))
    with pytest.raises(ValueError, match="0..15"):
        venv.step(np.array([0, 16, 1]))
    with pytest.raises(ValueError, match="0..15"):
        env.step(16)
