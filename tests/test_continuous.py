"""Continuous world (issue 3): features, step, SARSA / TD(0) / MC kernels against the plain-Python
references in ``tests/naive.py`` (same random draws), determinism, divergence, CLI errors."""

from __future__ import annotations

import math
from pathlib import Path

import numba
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from riskrl.algorithms.common import RewardSpec, TrainSpec
from riskrl.algorithms.features import (
    POLY,
    build_features,
    features_dense,
    greedy_action,
    greedy_lattice,
    tile_offsets,
)
from riskrl.algorithms.mc import mc_continuous, trajectories_continuous
from riskrl.algorithms.sarsa import sarsa
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng
from riskrl.base.config import ConfigError, Features, Schedule, load_experiment, validate
from riskrl.cli import app
from riskrl.envs.continuous import (
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    build_continuous,
    classify,
    continuous_step,
)
from riskrl.worlds import Runs, world_of
from riskrl.worlds.base import quiet
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import runs_of, train
from tests import naive

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "experiments" / "paper-continuous.yaml"
POLY_EXP = ROOT / "experiments" / "continuous-poly-step1.yaml"


def paper_raw(**overrides) -> dict:
    raw = yaml.safe_load(PAPER.read_text())
    raw["name"] = "tiny-continuous"
    raw["train"].update(episodes=300, seeds=2, seed=5, max_steps=30, log_every=50)
    raw["train"]["schedule"] = {"type": "harmonic", "every": 50, "offset": 1}
    raw["risk"].update(episodes=200, max_steps=25, mc_episodes=300, log_every=50)
    for key, value in overrides.items():
        section, _, name = key.partition("__")
        raw[section][name] = value
    return raw


def naive_env(exp) -> dict:
    e = exp.env
    return {
        "box": e.box,
        "obstacles": e.obstacles,
        "goals": e.goals,
        "start": e.start,
        "step": e.step,
        "noise_std": e.noise_std,
        "collision": e.collision,
    }


def naive_feat(exp) -> dict:
    f = exp.features
    return {"type": f.type, "low": f.low, "high": f.high, "width": f.width, "tilings": f.tilings}


# --------------------------------------------------------------------------------------------
# Features


def test_paper_tiling_has_8x8_tiles_and_one_active_tile():
    spec = build_features(Features())
    assert (spec.n_x, spec.n_y, spec.tilings, spec.n_features, spec.alpha_scale) == (8, 8, 1, 64, 1.0)
    x = features_dense(spec, 0.25, 0.65)
    assert x.sum() == 1.0 and np.flatnonzero(x).tolist() == [2 * 8 + 6]
    assert features_dense(spec, 0.75, 0.75)[7 * 8 + 7] == 1.0  # the extra tile, [0.7, 0.8)
    assert features_dense(spec, 3.0, -1.0)[7 * 8 + 0] == 1.0  # outside: the edge tiles


FEATURE_CONFIGS = [
    {"type": "tile", "low": (0.0, 0.0), "high": (0.7, 0.7), "width": (0.1, 0.1), "tilings": 1},
    {"type": "tile", "low": (0.0, 0.0), "high": (0.7, 0.7), "width": (0.1, 0.1), "tilings": 8},
    {"type": "tile", "low": (0.1, -0.2), "high": (0.65, 0.9), "width": (0.07, 0.13), "tilings": 3},
    {"type": "tile", "low": (0.0, 0.0), "high": (1.0, 1.0), "width": (0.25, 0.5), "tilings": 4},
]


@pytest.mark.parametrize("cfg", FEATURE_CONFIGS, ids=lambda c: f"T{c['tilings']}-w{c['width'][0]}")
def test_tiles_match_plain_python_coder(cfg):
    """Random points, every tile edge of tiling 0, and points outside [low, high] (edge tiles)."""
    spec = build_features(Features(**cfg))
    gen = np.random.default_rng(0)
    pts = list(gen.uniform(-0.3, 1.2, size=(300, 2)))
    for k in range(12):  # tile edges of tiling 0 in both coordinates
        pts.append((cfg["low"][0] + k * cfg["width"][0], cfg["low"][1] + k * cfg["width"][1]))
    pts += [(cfg["low"][0], cfg["low"][1]), (cfg["high"][0], cfg["high"][1]), (-5.0, 9.0), (9.0, -5.0)]
    for x, y in pts:
        ref = naive.tile_features(cfg, float(x), float(y))
        got = features_dense(spec, x, y)
        np.testing.assert_array_equal(got, ref, err_msg=f"point {(x, y)}")
        assert got.sum() == cfg["tilings"]


def test_offsets_are_asymmetric_and_tiling_zero_is_unshifted():
    spec = build_features(Features(tilings=8))
    off = tile_offsets(spec) / 0.1
    np.testing.assert_allclose(off[0], [0, 0])
    np.testing.assert_allclose(off[1], [1 / 8, 3 / 8])
    assert len({tuple(o) for o in np.round(off, 9)}) == 8


def test_poly_features():
    spec = build_features(Features(type="poly"))
    assert spec.kind == POLY and spec.n_features == 4 and spec.alpha_scale == 1.0
    np.testing.assert_array_equal(features_dense(spec, 0.3, 0.5), [1.0, 0.3, 0.5, 0.15])


def test_greedy_lattice_matches_greedy_action():
    spec = build_features(Features(tilings=2))
    w = np.random.default_rng(1).normal(size=(4, spec.n_features))
    w[:, :5] = 0.0  # some exact ties: go to the lowest action index
    xs, ys = np.linspace(0.1, 0.7, 7), np.linspace(0.1, 0.7, 5)
    acts, q = greedy_lattice(spec, w, xs, ys)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            phi = naive.tile_features(
                {"low": (0, 0), "high": (0.7, 0.7), "width": (0.1, 0.1), "tilings": 2}, x, y
            )
            ref_q = [naive.dot(w[b], phi) for b in range(4)]
            np.testing.assert_allclose(q[j, i], ref_q, rtol=0, atol=1e-12)
            assert acts[j, i] == naive.argmax_first(ref_q) == greedy_action(spec, w, x, y)


# --------------------------------------------------------------------------------------------
# Environment


@pytest.fixture
def paper_model():
    return build_continuous(load_experiment(PAPER).env)


def test_step_follows_eqs_17_18(paper_model):
    env = naive_env(load_experiment(PAPER))
    for a in range(4):
        for n1, n2 in ((0.0, 0.0), (0.3, -1.2), (-2.0, 0.5)):
            got = continuous_step(paper_model, 0.55, 0.45, a, n1, n2)
            assert got == naive.continuous_step(env, 0.55, 0.45, a, n1, n2)
    x2, y2, kind = continuous_step(paper_model, 0.25, 0.65, 3, 1.0, -1.0)  # E
    assert math.isclose(x2, 0.25 + 0.1 + math.sqrt(0.0005)) and math.isclose(y2, 0.65 - math.sqrt(0.0005))
    assert kind == CELL_SAFE


def test_checks_in_order_box_obstacle_goal(paper_model):
    m = paper_model

    def kind(x, y):
        return classify(m.box, m.obstacles, m.goals, False, 0.5, 0.5, x, y)

    assert kind(0.1, 0.5) == CELL_UNSAFE  # the box is open
    assert kind(0.25, 0.1) == CELL_UNSAFE  # on the goal but on the box edge: the box comes first
    assert kind(0.25, 0.15) == CELL_GOAL
    assert kind(0.2, 0.2) == CELL_UNSAFE  # the obstacle is closed; also the goal's corner
    assert kind(0.3, 0.2) == CELL_UNSAFE  # goal edge y = 0.2 is also obstacle edge: obstacle first
    assert kind(0.3, 0.19) == CELL_GOAL
    assert kind(0.45, 0.5) == CELL_SAFE


@pytest.mark.parametrize(
    "p0, p1, endpoint_kind, segment_kind",
    [
        ((0.16, 0.55), (0.26, 0.65), CELL_SAFE, CELL_UNSAFE),  # clips the obstacle's corner (0.2, 0.6)
        ((0.14, 0.55), (0.24, 0.65), CELL_SAFE, CELL_SAFE),  # passes the corner outside
        ((0.44, 0.26), (0.36, 0.16), CELL_SAFE, CELL_UNSAFE),  # clips the bottom-right corner (0.4, 0.2)
        ((0.15, 0.4), (0.45, 0.4), CELL_SAFE, CELL_UNSAFE),  # jumps across the whole obstacle
        ((0.15, 0.65), (0.45, 0.65), CELL_SAFE, CELL_SAFE),  # runs above it
        ((0.2, 0.65), (0.2, 0.61), CELL_SAFE, CELL_SAFE),  # vertical, stops short of the top edge
        ((0.2, 0.65), (0.2, 0.55), CELL_UNSAFE, CELL_UNSAFE),  # vertical, ends on the closed edge
        ((0.15, 0.3), (0.15, 0.15), CELL_SAFE, CELL_SAFE),  # vertical, beside the obstacle
    ],
)
def test_segment_collision_hand_cases(paper_model, p0, p1, endpoint_kind, segment_kind):
    m = paper_model
    assert classify(m.box, m.obstacles, m.goals, False, *p0, *p1) == endpoint_kind
    assert classify(m.box, m.obstacles, m.goals, True, *p0, *p1) == segment_kind
    for ob in m.obstacles:
        hit = naive.inside(ob, *p1) or naive.segment_meets(ob, *p0, *p1)
        assert hit == (segment_kind == CELL_UNSAFE)


# --------------------------------------------------------------------------------------------
# Kernels against the plain-Python references (same draws: naive uses NumPy's own SFC64)


def _schedule(exp, episodes):
    return schedule_values(exp.train.schedule, episodes)


@pytest.mark.parametrize(
    "features, collision",
    [
        ({"type": "tile", "low": [0, 0], "high": [0.7, 0.7], "width": [0.1, 0.1], "tilings": 1}, "endpoint"),
        ({"type": "tile", "low": [0, 0], "high": [0.7, 0.7], "width": [0.1, 0.1], "tilings": 4}, "segment"),
        ({"type": "poly"}, "endpoint"),
    ],
    ids=["paper-tiles", "4-tilings-segment", "poly"],
)
def test_sarsa_matches_reference(features, collision):
    """2 seeds x 2 etas x 300 episodes, max_steps 12 (some truncations): weights and log exact."""
    raw = paper_raw(train__max_steps=12)
    raw["features"] = features
    raw["env"]["collision"] = collision
    exp = validate(raw, "tiny")
    res = train(world_of(exp))
    assert not res.diverged.any()
    env, feat = naive_env(exp), naive_feat(exp)
    values = _schedule(exp, exp.train.episodes)
    tr = exp.train
    for r in range(res.runs.n):
        gen = naive.generator(tr.seed, int(res.runs.seed[r]), rng.PHASE_TRAIN)
        w, episodes = naive.semi_gradient_sarsa(
            env, feat, 1.0, 5.0, 1.0, res.runs.eta[r], values, values, tr.max_steps, gen
        )
        np.testing.assert_array_equal(res.params[r], np.array(w))
        outcomes = np.array([e[0] for e in episodes])
        for block in range(res.log.counts.shape[1]):
            sl = slice(block * tr.log_every, (block + 1) * tr.log_every)
            assert res.log.counts[r, block].tolist() == np.bincount(outcomes[sl], minlength=3).tolist()
            assert res.log.steps[r, block] == sum(e[1] for e in episodes[sl])
            assert res.log.ret[r, block] == pytest.approx(sum(e[2] for e in episodes[sl]), abs=1e-9)
            np.testing.assert_array_equal(res.log.q_start[r, block], episodes[sl][-1][3])
    assert res.log.counts[:, :, 2].sum() > 0, "the test should exercise truncation"


@pytest.mark.parametrize(
    "features, timeout",
    [
        ({"type": "tile", "low": [0, 0], "high": [0.7, 0.7], "width": [0.1, 0.1], "tilings": 1}, "fail"),
        ({"type": "tile", "low": [0, 0], "high": [0.7, 0.7], "width": [0.1, 0.1], "tilings": 1}, "exclude"),
        ({"type": "tile", "low": [0, 0], "high": [0.7, 0.7], "width": [0.1, 0.1], "tilings": 4}, "fail"),
        ({"type": "poly"}, "exclude"),
    ],
    ids=["tiles1-fail", "tiles1-exclude", "tiles4-fail", "poly-exclude"],
)
def test_td_and_mc_match_reference(features, timeout):
    """One tiling takes the kernels' tabular-policy path, the others the general one."""
    raw = paper_raw(risk__timeout=timeout)
    raw["features"] = features
    exp = validate(raw, "tiny")
    trained = train(world_of(exp))
    res = estimate_risk(world_of(exp), trained.runs, trained.policy)
    env, feat = naive_env(exp), naive_feat(exp)
    alpha = schedule_values(exp.risk.schedule, exp.risk.episodes)
    for r in range(res.runs.n):
        seed = int(res.runs.seed[r])
        gen = naive.generator(exp.train.seed, seed, rng.PHASE_TD)
        w = trained.params[r]
        _, trace = naive.semi_gradient_td0(env, feat, w, alpha, exp.risk.max_steps, timeout == "fail", gen)
        blocks = res.td_trace.shape[1]
        ends = [min((b + 1) * exp.risk.log_every, exp.risk.episodes) - 1 for b in range(blocks)]
        np.testing.assert_array_equal(res.td_trace[r], [trace[e] for e in ends])
        gen = naive.generator(exp.train.seed, seed, rng.PHASE_MC)
        counts, steps = naive.monte_carlo_continuous(
            env, feat, w, exp.risk.mc_episodes, exp.risk.max_steps, gen
        )
        assert res.mc.counts[r].tolist() == counts and res.mc.steps[r] == steps


def _walk_experiment(timeout: str):
    """A world where the step cap binds: the policy N (greedy for weights 1 on N, one feature
    active everywhere) drifts along y in a box too tall to leave, while x is a driftless Gaussian
    walk (sd 0.06 per step) from 0.4 between the unsafe edge x = 0 and the goal x >= 0.8. The
    walk is symmetric about x = 0.4, so P(unsafe within H) = P(goal within H) for every H and
    the uncapped P_fail is exactly 1/2; P_timeout within the 50-step cap is ~0.39 (MC)."""
    raw = {
        "name": "walk",
        "env": {
            "type": "continuous",
            "box": [0.0, 0.0, 10.0, 100.0],
            "goals": [[0.8, 0.0, 10.0, 100.0]],
            "start": [0.4, 50.0],
            "step": [0.1, 0.1],
            "noise_std": 0.06,
        },
        # One tiling of 20 x 200 tiles: every point of the box is in tile (0, 0).
        "features": {"type": "tile", "low": [0, 0], "high": [10, 100], "width": [20, 200], "tilings": 1},
        "rewards": {"step_cost": 1.0, "goal_reward": 5.0, "eta": [10.0]},
        "train": {"algorithm": "sarsa", "episodes": 100, "seeds": 8, "seed": 4},
        "risk": {
            "episodes": 20_000,
            "max_steps": 50,
            "timeout": timeout,
            "mc_episodes": 20_000,
            "log_every": 100,
            "schedule": {"type": "harmonic", "every": 100},
        },
    }
    return validate(raw, "walk")


@pytest.mark.parametrize("timeout", ["fail", "exclude"])
def test_td_timeout_modes_estimate_the_right_probability(timeout):
    """Semi-gradient TD(0) where the cap binds. With one feature active everywhere v is a single
    weight whose expected update per episode is P_fail_H (1 - v) - P_goal_H v, plus
    P_timeout (1 - v) with ``timeout: fail`` (the capped step's target is 1) and nothing with
    ``exclude`` (it bootstraps from v itself). So ``fail`` estimates P_fail_H + P_timeout (~0.69,
    truth: Monte Carlo of the same policy) and ``exclude`` P_fail_H / (P_fail_H + P_goal_H),
    which the symmetry makes exactly the uncapped P_fail 1/2. A cap counted as success would
    give P_fail_H (~0.30).

    Master seed 4, 8 seeds x 20,000 TD episodes, alpha = 1/k in block k of 100 (final 1/200);
    MC 8 x 20,000 episodes (pooled sd ~0.0012). Measured over 20 other master seeds: sd of the
    8-seed TD mean 0.006 (fail) / 0.009 (exclude), per seed ~0.025. Tolerance: the mean within
    0.04 of the truth, every seed within 0.1; MC's P_fail_H and P_goal_H within 0.01 of each
    other (the symmetry) and P_timeout in [0.2, 0.5]. Also bit for bit against tests/naive.py
    on the same draws (200 episodes).
    """
    exp = _walk_experiment(timeout)
    world = world_of(exp)
    runs = Runs(np.array([10.0]), np.arange(8))
    policy = np.zeros((runs.n, *world.param_shape()))
    policy[:, 0, :] = 1.0  # N is greedy everywhere
    risk = estimate_risk(world, runs, policy, ["td", "mc"])
    counts = risk.mc.counts.sum(axis=0)  # goal, fail, timeout over all seeds
    p_goal, p_fail, p_timeout = counts / counts.sum()
    assert 0.2 <= p_timeout <= 0.5 and abs(p_fail - p_goal) <= 0.01, counts
    target = p_fail + p_timeout if timeout == "fail" else 0.5
    assert abs(risk.p_fail_td.mean() - target) <= 0.04, (risk.p_fail_td, target)
    assert np.all(np.abs(risk.p_fail_td - target) <= 0.1), (risk.p_fail_td, target)
    env, feat = naive_env(exp), naive_feat(exp)
    alpha = schedule_values(exp.risk.schedule, 200)
    gen = naive.generator(exp.train.seed, 0, rng.PHASE_TD)
    fail = timeout == "fail"
    _, trace = naive.semi_gradient_td0(env, feat, policy[0], alpha, exp.risk.max_steps, fail, gen)
    short = world.td(policy[:1], runs.first(), quiet, episodes=200)[0]
    np.testing.assert_array_equal(short[0], np.array(trace)[99::100])


def test_trajectories_are_the_first_mc_episodes_and_noise_free_is_deterministic(paper_model):
    exp = validate(paper_raw(), "tiny")
    trained = train(world_of(exp))
    spec = build_features(exp.features)
    w = trained.params[:1]
    state = rng.stream_states(exp.train.seed, [0], rng.PHASE_MC)
    mc = mc_continuous(paper_model, spec, w, RewardSpec(1.0, 5.0), 40, 25, state)
    paths, outcomes = trajectories_continuous(paper_model, spec, w[0], 40, 25, state[0])
    assert np.bincount(outcomes, minlength=3).tolist() == mc.counts[0].tolist()
    assert paths.shape == (40, 26, 2) and np.isfinite(paths[:, 0]).all()
    lengths = np.isfinite(paths[:, :, 0]).sum(axis=1) - 1
    assert lengths.sum() == mc.steps[0]
    quiet, quiet_out = trajectories_continuous(paper_model, spec, w[0], 3, 25, noise=False)
    np.testing.assert_array_equal(quiet[0], quiet[1])
    assert (quiet_out == quiet_out[0]).all()


# --------------------------------------------------------------------------------------------
# Determinism


def test_same_results_on_1_and_2_threads_and_for_a_seed_subset():
    exp = validate(paper_raw(train__seeds=3), "tiny")
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = train(world_of(exp))
        risk_one = estimate_risk(world_of(exp), one.runs, one.policy)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = train(world_of(exp))
        risk_two = estimate_risk(world_of(exp), two.runs, two.policy)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(one.params, two.policy)
    np.testing.assert_array_equal(one.log.q_start, two.log.q_start)
    np.testing.assert_array_equal(risk_one.td_trace, risk_two.td_trace)
    np.testing.assert_array_equal(risk_one.mc.counts, risk_two.mc.counts)
    sub = train(world_of(exp), runs_of(world_of(exp).exp, np.array([2])))
    full_rows = two.runs.seed == 2
    np.testing.assert_array_equal(sub.params, two.params[full_rows])
    np.testing.assert_array_equal(sub.log.counts, two.log.counts[full_rows])


# --------------------------------------------------------------------------------------------
# Divergence (polynomial features)


def test_poly_divergence_is_detected_flagged_and_warned(tmp_path):
    """Polynomial features, constant step size 1, 3 seeds x 3,000 episodes (master seed 0): at
    least one run diverges (measured: 4 of 6 at 2,000 episodes). Weights stay finite, the log is
    finite wherever a block has episodes, the runner warns in exactly one line, and the CSVs carry
    the flag."""
    overrides = ["train.seeds=3", "train.episodes=3000", "risk.episodes=500", "risk.mc_episodes=500"]
    exp = load_experiment(POLY_EXP, overrides)
    lines: list[str] = []
    res = train(world_of(exp), progress=lines.append)
    assert res.diverged.any()
    assert np.isfinite(res.params).all()
    warnings = [line for line in lines if "WARNING" in line]
    assert len(warnings) == 1 and "diverged" in warnings[0] and "\n" not in warnings[0]
    out = tmp_path / "poly"
    result = CliRunner().invoke(
        app, ["run", str(POLY_EXP), "--out", str(out), *sum((["--set", o] for o in overrides), [])]
    )
    assert result.exit_code == 0, result.output
    import pandas as pd

    train_csv = pd.read_csv(out / "train.csv")
    summary = pd.read_csv(out / "risk_summary.csv")
    assert train_csv["diverged"].any() and summary["diverged"].any()
    assert summary["diverged"].tolist() == res.diverged.tolist()
    live = train_csv[train_csv["goal_frac"].notna()]
    assert np.isfinite(live[["q_start_N", "q_start_W", "q_start_S", "q_start_E"]].to_numpy()).all()


def test_sarsa_stops_on_non_finite_weights(paper_model):
    """An eta of 1e308 makes the first failure's target -inf: stopped, flagged, no NaN written."""
    spec = build_features(Features())
    values = schedule_values(Schedule(every=10, offset=1), 50)
    state = rng.stream_states(0, [0], rng.PHASE_TRAIN)
    w, log, diverged = sarsa(
        paper_model,
        spec,
        RewardSpec(1.0, 5.0),
        np.array([1e308 * 10]),
        values,
        values,
        TrainSpec(gamma=1.0, max_steps=100, log_every=10, max_weight=1e300),
        state,
    )
    assert diverged[0]
    assert not np.isnan(w).any()


# --------------------------------------------------------------------------------------------
# CLI


def test_cli_train_and_estimate_risk_write_continuous_files(tmp_path, write_yaml):
    path = write_yaml(paper_raw())
    out = tmp_path / "run"
    cli = CliRunner()
    assert cli.invoke(app, ["train", str(path), "--out", str(out)]).exit_code == 0
    assert (out / "weights.npz").exists() and not (out / "policy.csv").exists()
    with np.load(out / "weights.npz") as z:
        assert z["weights"].shape == (4, 4, 64)
    result = cli.invoke(app, ["estimate-risk", str(out)])
    assert result.exit_code == 0, result.output
    import pandas as pd

    summary = pd.read_csv(out / "risk_summary.csv")
    grid_columns = [
        "eta",
        "seed",
        "start_action",
        "p_fail_td",
        "p_fail_mc",
        "p_fail_mc_low",
        "p_fail_mc_high",
        "p_timeout_mc",
        "mc_episodes",
        "travel_return_mc",
        "steps_mc",
        "p_fail_exact",
        "p_timeout_exact",
        "p_fail_exact_uncapped",
    ]
    assert list(summary.columns) == grid_columns + ["diverged"]
    assert summary["p_fail_exact"].isna().all() and summary["p_fail_td"].notna().all()
    assert "diverged" in pd.read_csv(out / "risk.csv").columns
    assert cli.invoke(app, ["estimate-risk", str(out), "--method", "exact"]).exit_code == 2


@pytest.mark.parametrize(
    "override, key",
    [
        ("env.obstacles=[[0.8, 0.8, 0.9, 0.9]]", "env.obstacles[0]"),
        ("env.start=[0.3, 0.3]", "env.start"),
        ("env.goals=[[0.8, 0.1, 0.9, 0.2]]", "env.goals[0]"),
        ("env.noise_std=-0.1", "env.noise_std"),
        ("features.width=[0.0, 0.1]", "features.width"),
    ],
)
def test_bad_continuous_input_exits_2_in_one_line(tmp_path, write_yaml, override, key):
    path = write_yaml(paper_raw())
    out = tmp_path / "never"
    result = CliRunner().invoke(app, ["train", str(path), "--out", str(out), "--set", override])
    assert result.exit_code == 2
    message = result.output.strip()
    assert len(message.splitlines()) == 1
    assert message.startswith("riskrl: error: ") and str(path) in message and key in message
    assert not out.exists() and not list(tmp_path.glob(".never*"))
    with pytest.raises(ConfigError):
        load_experiment(path, [override])


# --------------------------------------------------------------------------------------------
# The ziggurat normal sampler (riskrl.base.rng.normal; its tables are computed by riskrl)


def test_ziggurat_normal_is_standard_normal():
    """Seed 0, n = 2,000,000 draws: KS p > 1e-3, |mean| < 0.003, |var - 1| < 0.005, |skew| < 0.01,
    |excess kurtosis| < 0.02, tail P(|z| > R = 3.654) within 15% of 2 * Phi(-R) (~517 expected),
    and successive draws uncorrelated (|corr| < 0.003)."""
    from scipy import stats

    z = _normals(2_000_000)
    assert abs(z.mean()) < 0.003 and abs(z.var() - 1.0) < 0.005
    assert abs(stats.skew(z)) < 0.01 and abs(stats.kurtosis(z)) < 0.02
    assert stats.kstest(z, "norm").pvalue > 1e-3
    tail = (np.abs(z) > rng.ZIG_R).mean()
    assert tail == pytest.approx(2 * stats.norm.sf(rng.ZIG_R), rel=0.15)
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < 0.003
    # The layers have equal areas: the recursion closes at the top (x[255] > 0, decreasing).
    assert np.all(np.diff(rng.ZIG_X[1:]) < 0) and rng.ZIG_X[-2] > 0


def test_ziggurat_normal_matches_plain_python_reference():
    z = _normals(20_000)
    gen = naive.generator(0, 0, 0)
    np.testing.assert_array_equal(z, [naive.normal(gen) for _ in range(z.size)])


def _normals(n: int) -> np.ndarray:
    from riskrl.base.jit import jit

    @jit
    def fill(state, out):
        rs = rng.load(state, 0)
        zig = rng.ZIG
        for k in range(out.size):
            rs, out[k] = rng.normal(rs, zig)
        rng.store(state, 0, rs)

    out = np.empty(n)
    fill(rng.stream_states(0, [0], 0), out)
    return out


def test_td_divergence_stops_the_run_and_blanks_its_p_fail():
    """TD(0) with a bound of 0.5 on |v| (train.max_weight): policies whose v(I) passes it (the
    300-episode policies mostly fail, P_fail ~ 1) stop, their trace is NaN after the stop, their
    p_fail_td is blank and the runner warns once; the others are untouched."""
    exp = validate(paper_raw(), "tiny")
    trained = train(world_of(exp))
    full = estimate_risk(world_of(exp), trained.runs, trained.policy)
    low = exp.model_copy(update={"train": exp.train.model_copy(update={"max_weight": 0.5})})
    lines: list[str] = []
    res = estimate_risk(world_of(low), trained.runs, trained.policy, progress=lines.append)
    stopped = np.isnan(res.p_fail_td)
    assert stopped.any() and len([line for line in lines if "WARNING" in line]) == 1
    np.testing.assert_array_equal(res.p_fail_td[~stopped], full.p_fail_td[~stopped])
    assert np.isnan(res.td_trace[stopped, -1]).all()
    assert (full.p_fail_td[stopped] > 0.5).all()


# --------------------------------------------------------------------------------------------
# Acceptance (issue 3), full size: 10 seeds x 100,000 episodes, 100,000 MC episodes per policy


# The README's results table (master seed 0, deterministic): eta -> greedy start actions, Monte
# Carlo P_fail and travel return as median [min, max] over the 10 seeds, at its rounding.
README_CONTINUOUS = {
    "paper": {
        15.0: ({"W": 7, "S": 2, "N": 1}, (0.608, 0.605, 1.000), (-3.37, -3.38, -1.01)),
        70.0: ({"E": 7, "W": 3}, (0.490, 0.485, 0.609), (-7.42, -7.87, -3.37)),
    },
    "tiles8": {
        15.0: ({"W": 10}, (0.599, 0.595, 0.606), (-3.38, -3.41, -3.36)),
        70.0: ({"E": 10}, (0.292, 0.279, 0.297), (-9.60, -10.54, -9.28)),
    },
}


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, path",
    [("paper", PAPER), ("tiles8", ROOT / "experiments" / "continuous-tiles8.yaml")],
    ids=["paper", "tiles8"],
)
def test_continuous_acceptance_matches_the_readme_table(name, path):
    """The README's continuous results table, exactly at its rounding (the run is deterministic:
    10 seeds x 100,000 episodes, 100,000 MC episodes per policy, master seed 0; ~4 s / ~10 s).
    The West policies at eta = 15 fail with ~0.6 (the paper)."""
    from riskrl.envs.grid import ACTIONS

    exp = load_experiment(path)
    trained = train(world_of(exp))
    res = estimate_risk(world_of(exp), trained.runs, trained.policy, methods=["mc"])
    table = res.mc_table()
    for eta, (starts, p_fail, travel) in README_CONTINUOUS[name].items():
        mine = trained.runs.eta == eta
        names, counts = np.unique(np.asarray(ACTIONS)[trained.start_action[mine]], return_counts=True)
        assert dict(zip(names.tolist(), counts.tolist(), strict=True)) == starts, (eta, names, counts)
        p, j = table["p_fail_mc"][mine], table["travel_return_mc"][mine]
        assert [round(float(x), 3) for x in (np.median(p), p.min(), p.max())] == list(p_fail), eta
        assert [round(float(x), 2) for x in (np.median(j), j.min(), j.max())] == list(travel), eta
    west15 = (trained.runs.eta == 15.0) & (trained.start_action == 1)
    assert west15.any() and np.all(np.abs(table["p_fail_mc"][west15] - 0.6) < 0.02)
