"""Heading-angle policies of a free-angle continuous world (``env.actions: {type: continuous}``,
issue 19): ``riskrl evaluate`` of callables and lattice CSVs of angles (``worlds.angle_eval``,
``algorithms.mc.mc_lattice_angles``), ``riskrl certify`` of them.

The world (``CORRIDOR``): an open corridor [0, 1] x [0.3, 0.7], the goal its east end x >= 0.9,
start (0.1, 0.5), step 0.1, noise std 0.04: heading east fails about a quarter of the time (the
noise drifts the robot out of the corridor), so P_fail is informative."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from riskrl.algorithms.common import RewardSpec
from riskrl.algorithms.mc import mc_lattice, mc_lattice_angles
from riskrl.base import rng
from riskrl.cli import app
from riskrl.envs.continuous import build_continuous
from riskrl.pipelines.certify import CertifySettings, certify
from riskrl.pipelines.evaluate import evaluate
from riskrl.worlds import world_of
from riskrl.worlds.foreign import Selection
from tests.test_continuous import paper_raw

POL = "tests.angle_policies:"
EPISODES = 4000  # Monte Carlo episodes of the statistical comparisons
LATTICE = 0.02  # the lattice CSVs' cell size


def corridor_raw(actions: dict | None = None, episodes: int = EPISODES) -> dict:
    raw = paper_raw()
    raw["name"] = "angle-corridor"
    raw["env"] = {
        "type": "continuous",
        "box": [0.0, 0.3, 1.0, 0.7],
        "goals": [[0.9, 0.3, 1.0, 0.7]],
        "start": [0.1, 0.5],
        "noise_std": 0.04,
        "actions": actions or {"type": "continuous"},
    }
    raw["features"] = None
    if actions is None:  # a free angle is learned by the actor-critic only
        raw["train"]["algorithm"] = "actor_critic"
        raw["train"]["actor_critic"] = {"std": 0.5, "actor_ratio": 0.05}
    raw["risk"].update(episodes=0, mc_episodes=episodes, max_steps=50)
    return raw


@pytest.fixture
def corridor(tmp_path):
    path = tmp_path / "angles.yaml"
    path.write_text(yaml.safe_dump(corridor_raw()))
    return path


@pytest.fixture
def compass_corridor(tmp_path):
    path = tmp_path / "compass.yaml"
    path.write_text(yaml.safe_dump(corridor_raw({"type": "compass"})))
    return path


def lattice_csv(path, fn, column="angle", values=None, seed=None):
    """The policy ``fn`` at the centres of the LATTICE cells of the corridor, as a CSV (with a
    ``seed`` column if given: ``--seed`` picks rows of a file)."""
    cx = (np.arange(round(1.0 / LATTICE)) + 0.5) * LATTICE
    cy = 0.3 + (np.arange(round(0.4 / LATTICE)) + 0.5) * LATTICE
    gx, gy = (a.ravel() for a in np.meshgrid(cx, cy, indexing="ij"))
    v = fn(np.column_stack([gx, gy])) if values is None else values(len(gx))
    frame = pd.DataFrame({"x": gx, "y": gy, column: v})
    if seed is not None:
        frame["seed"] = seed
    frame.to_csv(path, index=False)
    return str(path)


def _eval(exp, policy, out, seed=None, methods="mc"):
    """evaluation.csv's row; Monte Carlo only by default (the DP model: tests/test_angle_dp.py)."""
    return evaluate(exp, policy, methods, out, selection=Selection(seed=seed), force=True)[1].iloc[0]


def _close(a, b, n=EPISODES, sigmas=4.5, slack=0.0):
    """|a - b| within ``sigmas`` standard errors of a difference of two independent n-episode
    proportions (at their mean), plus ``slack``."""
    p = (a + b) / 2
    return abs(a - b) <= sigmas * math.sqrt(2 * p * (1 - p) / n) + slack


# --------------------------------------------------------------------------------------------
# evaluate


def test_a_callable_and_its_lattice_give_the_same_monte_carlo(corridor, tmp_path):
    """to_goal (head for the goal's centre) as a callable and as a lattice CSV of its angles at
    0.02 cell centres; east likewise: P_fail and P_goal agree within 4.5 standard errors (4,000
    episodes each, independent streams: NumPy's SFC64 normals for the callable, the kernel's
    ziggurat for the lattice; to_goal's lattice adds 0.01 of slack for its discretised angles).
    The constant east lattice is the callable exactly, the streams aside."""
    for name, slack in (("to_goal", 0.01), ("east", 0.0)):
        fn = getattr(__import__("tests.angle_policies", fromlist=[name]), name)
        call = _eval(corridor, POL + name, tmp_path / f"c-{name}")
        lat = _eval(corridor, lattice_csv(tmp_path / f"{name}.csv", fn), tmp_path / f"l-{name}")
        assert call.policy_kind == "callable" and lat.policy_kind == "angle_lattice"
        assert call.mc_episodes == lat.mc_episodes == EPISODES
        assert 0.05 < call.p_fail_mc < 0.5, call.p_fail_mc  # informative
        for key in ("p_fail_mc", "p_timeout_mc"):
            assert _close(call[key], lat[key], slack=slack), (name, key, call[key], lat[key])
    assert call.start_action == lat.start_action == "0"  # east at I, radians


@pytest.mark.parametrize("k", range(4))
def test_the_angle_of_compass_action_k_is_compass_action_k(corridor, compass_corridor, tmp_path, k):
    """A constant angle pi/2, pi, -pi/2, 0 (N, W, S, E) in the free-angle world against the
    compass world's action k, on the same streams (--seed 3): the callables step with the same
    NumPy draws, the lattices with the same kernel draws (``mc_lattice`` and
    ``mc_lattice_angles``): the same counts, exactly (the angle's move differs from the compass's
    by cos(pi/2) ~ 6e-17 at most, which no episode of these meets at a boundary)."""
    name = ("north", "west", "south", "east")[k]
    angle = _eval(corridor, POL + name, tmp_path / "a", seed=3)
    comp = _eval(compass_corridor, f"{POL}compass_{k}", tmp_path / "c", seed=3)
    for key in ("p_fail_mc", "p_timeout_mc", "steps_mc", "travel_return_mc"):
        assert angle[key] == comp[key], (key, angle[key], comp[key])
    fn = getattr(__import__("tests.angle_policies", fromlist=[name]), name)
    lat = _eval(corridor, lattice_csv(tmp_path / "a.csv", fn, seed=3), tmp_path / "la", seed=3)
    names = np.array(["N", "W", "S", "E"])
    comp_lat = lattice_csv(tmp_path / "c.csv", None, "action", lambda n: np.full(n, names[k]), 3)
    clat = _eval(compass_corridor, comp_lat, tmp_path / "lc", seed=3)
    for key in ("p_fail_mc", "p_timeout_mc", "steps_mc", "travel_return_mc"):
        assert lat[key] == clat[key], (key, lat[key], clat[key])


def test_the_lattice_kernel_steps_by_the_angle():
    """``mc_lattice_angles`` with angle 0 everywhere equals ``mc_lattice`` with E on the same
    streams (exact: cos 0 = 1, sin 0 = 0); angle 0.3 differs (the kernel reads the table)."""
    comp = build_continuous(world_of_raw(corridor_raw({"type": "compass"})).exp.env)
    free = build_continuous(world_of_raw(corridor_raw()).exp.env)
    lat = np.array([0.0, 0.3, 0.5, 0.4 / 3])
    streams = rng.stream_states(7, np.arange(2), rng.PHASE_MC)
    rw = RewardSpec(1.0, 5.0)
    want = mc_lattice(comp, np.full((2, 2, 3), 3), lat, rw, 500, 50, streams)
    got = mc_lattice_angles(free, np.zeros((2, 2, 3)), lat, rw, 500, 50, streams)
    np.testing.assert_array_equal(got.counts, want.counts)
    np.testing.assert_array_equal(got.steps, want.steps)
    other = mc_lattice_angles(free, np.full((2, 2, 3), 0.3), lat, rw, 500, 50, streams)
    assert not np.array_equal(other.steps, want.steps)


def world_of_raw(raw):
    from riskrl.base.config import validate

    return world_of(validate(raw, "x"))


def test_angles_are_wrapped_and_a_column_is_one_angle(corridor, tmp_path):
    """2 pi is heading 0 (wrapped: the same digest, so the same default streams and numbers);
    an (n, 1) output is n angles (a Box((1,)) agent's predict)."""
    east = _eval(corridor, POL + "east", tmp_path / "a")
    for other in ("east_plus_two_pi", "east_column"):
        row = _eval(corridor, POL + other, tmp_path / other)
        assert row.policy_sha256 == east.policy_sha256 and row.p_fail_mc == east.p_fail_mc


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        ("with_speed", "returned shape (300, 2) (angle, speed?)"),
        ("nan_at_start", "returned angle nan for state 0; expected finite radians"),
        ("text", "returned dtype <U4; expected (1,) angles in radians"),
        ("compass_east", "returned dtype int64 (action indices?); this world's actions are heading angles"),
    ],
)
def test_bad_angles_are_one_line_exit_2(corridor, tmp_path, policy, message):
    out = tmp_path / "e"
    res = CliRunner().invoke(app, ["evaluate", str(corridor), POL + policy, "--out", str(out)])
    assert res.exit_code == 2 and message.replace("(300, 2)", "(1, 2)") in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1 and not out.exists()


def test_bad_lattices_and_methods_are_one_line_exit_2(corridor, tmp_path):
    east = lattice_csv(tmp_path / "east.csv", None, values=np.zeros)
    frame = pd.read_csv(east).astype({"angle": object})
    frame.loc[5, "angle"] = "inf"
    frame.to_csv(tmp_path / "inf.csv", index=False)
    frame.rename(columns={"angle": "action"}).to_csv(tmp_path / "action.csv", index=False)
    cases = [
        ([str(tmp_path / "inf.csv")], "line 7: angle inf is not a finite number"),
        ([str(tmp_path / "action.csv")], "expected x, y, angle (radians"),
        (
            [east, "--method", "exact"],
            "--method exact: not a method of evaluate in this world (choose from mc, dp)",
        ),
    ]
    for args, message in cases:
        out = tmp_path / "e"
        res = CliRunner().invoke(app, ["evaluate", str(corridor), *args, "--out", str(out)])
        assert res.exit_code == 2 and message in res.output, res.output
        assert len(res.output.strip().splitlines()) == 1 and not out.exists()


# --------------------------------------------------------------------------------------------
# certify


@pytest.mark.parametrize("lattice", [False, True])
def test_certify_rolls_out_angle_policies(corridor, tmp_path, lattice):
    """certify's batch j is evaluate's Monte Carlo of seed index j (train.seed = certify's seed),
    for an angle callable (the world's evaluation) and an angle lattice (one kernel row per batch)."""
    policy = lattice_csv(tmp_path / "e.csv", None, values=np.zeros, seed=1) if lattice else POL + "east"
    s = CertifySettings(delta=0.27, seed=2, batch=40, max_episodes=80)  # P_fail ~0.26: undecided
    cert = certify(corridor, policy, s, tmp_path / "c")[1]
    assert cert["policy"]["kind"] == ("angle_lattice" if lattice else "callable")
    rows = pd.read_csv(tmp_path / "c" / "episodes.csv")
    sets = ["train.seed=2", "risk.mc_episodes=40"]
    ev = evaluate(corridor, policy, "mc", tmp_path / "e", sets, Selection(seed=1))[1]
    assert round(ev["p_fail_mc"].iloc[0] * 40) == rows["fail"].iloc[1]
    assert len(rows) == 2 and rows["fail"].sum() > 0  # informative


def test_action_indices_are_refused_by_evaluate_and_certify_in_one_line(tmp_path):
    """A compass world's callable (W = 1 at every state) on quick-continuous-ac.yaml: integers are
    not taken as radians; one line, exit 2, nothing written (evaluate and certify)."""
    from tests.conftest import ROOT

    exp = str(ROOT / "experiments" / "quick-continuous-ac.yaml")
    for args in (
        ["evaluate", exp, "tests.certify_env:continuous_west", "--out", str(tmp_path / "e")],
        ["certify", exp, "tests.certify_env:continuous_west", "--delta", "0.5", "--out", str(tmp_path / "c")],
    ):
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 2 and "(action indices?)" in res.output, res.output
        assert len(res.output.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# The native vector env


def _single_rollout(env, thetas, seed):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for th in thetas:
        obs, reward, terminated, truncated, info = env.step(np.array([th]))
        out.append((obs.copy(), reward, terminated, truncated, info["cost"], info["outcome"]))
        if terminated or truncated:
            break
    return out


def test_the_native_vector_env_of_a_free_angle_steps_as_the_single_env(corridor):
    """``make_vec(..., vectorization_mode="vector_entry_point")`` on the corridor: Box(-pi, pi,
    (1,)) per copy. One copy, seed 3, 60 random angles in [-4, 4] (seed 0; some wrapped): the
    same observations, rewards, flags, costs and outcomes as the single env over its first
    episode, then the autoreset step. Three copies (seed 5, 60 steps of eastward angles, some off
    by +-2 pi): every step equals ``envs.continuous.angle_step`` with the vector env's own draws
    replayed, autoresets included, goals and failures met. A misshapen or non-finite action is a
    ValueError."""
    gym = pytest.importorskip("gymnasium")
    import riskrl.gym  # noqa: F401
    from riskrl.envs.continuous import angle_step
    from riskrl.gym.continuous import ContinuousEnv
    from riskrl.gym.vector import ContinuousVectorEnv

    thetas = np.random.default_rng(0).uniform(-4.0, 4.0, 60)
    single = ContinuousEnv(experiment=str(corridor))
    expected = _single_rollout(single, thetas, seed=3)
    assert len(expected) > 3
    vec = ContinuousVectorEnv(1, experiment=str(corridor))
    assert vec.single_action_space == gym.spaces.Box(-np.pi, np.pi, (1,), np.float64)
    assert vec.action_space.shape == (1, 1)
    got = [vec.reset(seed=3)[0][0]]
    for th in thetas[: len(expected) - 1]:
        obs, reward, term, trunc, info = vec.step(np.array([[th]]))
        got.append((obs[0], reward[0], bool(term[0]), bool(trunc[0]), info["cost"][0], info["outcome"][0]))
    for e, g in zip(expected, got, strict=True):
        if isinstance(e, tuple):
            np.testing.assert_array_equal(e[0], g[0])
            assert e[1:] == g[1:], (e, g)
        else:
            np.testing.assert_array_equal(e, g)
    obs, reward, term, trunc, info = vec.step(np.array([[0.0]]))  # the autoreset step
    np.testing.assert_array_equal(obs[0], single.reset()[0])
    assert (reward[0], term[0], trunc[0], info["outcome"][0]) == (0.0, False, False, "running")

    venv = gym.make_vec(
        "riskrl/Continuous-v0", 3, vectorization_mode="vector_entry_point", experiment=str(corridor)
    )
    u = venv.unwrapped
    obs, _ = venv.reset(seed=5)
    twin = np.random.default_rng()
    twin.bit_generator.state = u.np_random.bit_generator.state
    m, rw = u.model, u.experiment.rewards
    state, done, t = obs.copy(), np.zeros(3, bool), np.zeros(3, int)
    outcomes = set()
    for k in range(60):
        g = np.random.default_rng(k)  # eastwards, some angles off by +-2 pi (wrapped)
        a = g.uniform(-1.0, 1.0, (3, 1)) + 2 * np.pi * g.integers(-1, 2, (3, 1))
        noise = twin.standard_normal((3, 2))
        obs, reward, term, trunc, info = venv.step(a)
        for i in range(3):
            if done[i]:
                state[i], done[i], t[i] = m.start, False, 0
                assert (obs[i] == m.start).all() and (reward[i], term[i], trunc[i]) == (0.0, False, False)
                continue
            x2, y2, kind = angle_step(m, state[i, 0], state[i, 1], a[i, 0], noise[i, 0], noise[i, 1])
            t[i] += 1
            want = -rw.step_cost + (rw.goal_reward if kind == 2 else 0.0) - (u.eta if kind == 1 else 0.0)
            assert (
                reward[i] == want
                and term[i] == (kind != 0)
                and trunc[i] == (kind == 0 and t[i] >= u.max_steps)
            )
            state[i] = (x2, y2)
            np.testing.assert_array_equal(obs[i], np.clip(state[i], u.low, u.high))
            done[i] = term[i] or trunc[i]
            outcomes.add(info["outcome"][i])
    assert {"goal", "fail"} <= outcomes  # both ends met, so autoresets were checked
    for bad in (
        np.zeros((3, 2)),
        np.array([[0.0], [np.nan], [0.0]]),
        np.zeros(3, dtype=np.int64).reshape(3, 1)[:2],
    ):
        with pytest.raises(ValueError, match="finite heading angles"):
            venv.step(bad)


# --------------------------------------------------------------------------------------------
# Figures of actor-critic runs


def _ac_world():
    from riskrl.algorithms.actor_critic import ACTOR

    world = world_of_raw(corridor_raw())
    return world, ACTOR


def test_mean_heading_trajectories_are_the_monte_carlo_episodes():
    """``heading_paths.trajectories_mean_heading`` from a run's Monte Carlo stream (seed 4): its
    outcomes are those of ``mc_mean_heading``'s first 200 episodes on that stream (the same
    draws); noise-free with mu = 0 it walks east in steps of 0.1 into the goal."""
    from riskrl.algorithms.actor_critic import mc_mean_heading
    from riskrl.algorithms.common import OUTCOME_GOAL
    from riskrl.algorithms.heading_paths import trajectories_mean_heading

    world, actor = _ac_world()
    m, spec = world.model, world.spec
    w = np.random.default_rng(2).normal(0.0, 0.3, (2, spec.n_features))
    streams = rng.stream_states(4, np.arange(1), rng.PHASE_MC)
    paths, outcomes = trajectories_mean_heading(m, spec, w, 200, 50, streams[0])
    mc = mc_mean_heading(m, spec, w[None], RewardSpec(1.0, 5.0), 200, 50, streams)
    np.testing.assert_array_equal(np.bincount(outcomes, minlength=3), mc.counts[0])
    assert np.isfinite(paths[:, :, 0]).sum() - 200 == mc.steps[0]  # every step's end point
    paths, outcomes = trajectories_mean_heading(m, spec, np.zeros((2, spec.n_features)), 1, 50, noise=False)
    pts = paths[0][np.isfinite(paths[0, :, 0])]
    assert outcomes[0] == OUTCOME_GOAL and pts[-1, 0] >= 0.9 > pts[-2, 0]  # (0.1 + 8 x 0.1 < 0.9)
    np.testing.assert_allclose(pts[:, 1], 0.5)
    np.testing.assert_allclose(np.diff(pts[:, 0]), 0.1)


def test_the_heading_field_is_the_circular_mean_of_the_seeds():
    """Two seeds heading pi - 0.1 and -pi + 0.1 everywhere: the field points west (+-pi, not 0,
    as an arithmetic mean would say), agreement cos(0.1); NaN outside the safe region."""
    from riskrl.algorithms.features import greedy_lattice
    from riskrl.report.continuous_headings import heading_field
    from riskrl.report.data import RunData

    world, actor = _ac_world()
    w = np.zeros((2, 2, world.spec.n_features))
    for r, theta in enumerate((math.pi - 0.1, -math.pi + 0.1)):
        w[r, actor] = 1.0
        _, v = greedy_lattice(world.spec, w[r], np.array([0.5]), np.array([0.5]))
        w[r, actor] *= theta / v[0, 0, actor]  # mu = theta at every point (constant features)
    data = RunData(Path("."), world.exp, world)
    xs, ys, angle, agreement = heading_field(data, w, spacing=0.05)
    ok = np.isfinite(angle)
    assert ok.any() and not ok.all()  # x > 0.9 is the goal
    np.testing.assert_allclose(np.abs(angle[ok]), math.pi, atol=1e-9)
    np.testing.assert_allclose(agreement[ok], math.cos(0.1), atol=1e-9)


def test_report_draws_an_actor_critic_run(tmp_path, monkeypatch):
    """quick-continuous-ac.yaml at 2 seeds x 300 episodes: riskrl report draws the heading
    field, the mean-heading paths and noisy episodes (before: skipped with a line); the paths
    figure's DP optimum at 8 headings and 30 cells per axis (tests/test_free_angle_paths.py)."""
    from riskrl.report import continuous_paths
    from tests.conftest import ROOT

    monkeypatch.setattr(continuous_paths, "RESOLUTION", 30)
    out = tmp_path / "run"
    sets = ["--set", "train.episodes=300", "--set", "train.seeds=2", "--set", "risk.mc_episodes=100"]
    sets += ["--set", "env.actions.reference_headings=8"]
    cli = CliRunner()
    res = cli.invoke(
        app, ["train", str(ROOT / "experiments" / "quick-continuous-ac.yaml"), "--out", str(out), *sets]
    )
    assert res.exit_code == 0, res.output
    res = cli.invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    assert "continuous-heading" not in res.output and "skipped policy" not in res.output
    for name in ("policy", "paths_noise_free", "trajectories_noisy"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
    # The value curve: the critic's V(I) per eta (was an empty panel: no action to follow).
    from riskrl.report.build import fig_q_convergence
    from riskrl.report.data import load_run

    fig = fig_q_convergence(load_run(out))
    labels = [line.get_label() for ax in fig.axes for line in ax.get_lines()]
    assert labels == ["V(I), mean ± 1 sd of 2 seeds"] * 2, labels


def test_certify_a_gym_target_with_box_heading_actions(corridor, tmp_path):
    """gym:riskrl/Continuous-v0 on the corridor: Box(-pi, pi, (1,)) actions from an (n, 1)
    callable; 2 batches of 40 episodes, each failure counted (about a quarter fail heading east)."""
    pytest.importorskip("gymnasium")
    s = CertifySettings(
        delta=0.27, seed=1, batch=40, max_episodes=80, env_kwargs={"experiment": str(corridor)}
    )
    cert = certify("gym:riskrl/Continuous-v0", POL + "east_column", s, tmp_path / "c")[1]
    rows = pd.read_csv(tmp_path / "c" / "episodes.csv")
    assert len(rows) == 80 and 0 < rows["cost"].sum() < 40, rows.head()
    assert cert["policy"]["kind"] == "callable"


def test_an_external_methods_angle_policy_is_judged_in_the_free_angle_world(tmp_path):
    """riskrl benchmark's judging of what an external method returns (benchmark_external:
    policy_of, judge) on the free-angle corridor, 500 rollouts from master seed 3's judging
    stream: a callable of angles is accepted and judged exactly as angle_eval.mc_angles rolls it
    out; its angle lattice is judged too (was a KeyError: no judge for angle_lattice); a callable
    returning integer action indices is refused in one line. Fails if the judge steps the
    callable as compass actions or does not know the lattice."""
    from riskrl.base.errors import BadInput
    from riskrl.pipelines.benchmark_external import judge, policy_of
    from riskrl.worlds.angle_eval import mc_angles
    from riskrl.worlds.runs import mc_table
    from tests import angle_policies

    world = world_of_raw(corridor_raw())
    pol = policy_of(world, angle_policies.to_goal, "m", 3, "of m")
    got = judge(world, pol, 3, 500)
    want = mc_table(mc_angles(world, pol, 3, 0, rng.PHASE_JUDGE, 500))
    assert got["p_fail"] == want["p_fail_mc"][0] and got["travel_return"] == want["travel_return_mc"][0]
    assert 0.0 < got["p_fail"] < 1.0
    lat = world.foreign.read_policy(lattice_csv(tmp_path / "lat.csv", angle_policies.to_goal), Selection())
    assert lat.kind == "angle_lattice" and 0.0 <= judge(world, lat, 3, 500)["p_fail"] <= 1.0
    with pytest.raises(BadInput, match="m: its policy"):
        policy_of(world, lambda s: np.zeros(len(s), dtype=np.int64), "m", 3, "of m")
