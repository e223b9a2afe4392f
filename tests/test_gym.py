"""riskrl.gym: the Gymnasium envs, their registration, vector envs and wrappers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import yaml

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import riskrl.gym  # noqa: E402
from riskrl.base.config import ConfigError  # noqa: E402
from riskrl.envs.grid import transition_matrix  # noqa: E402
from riskrl.gym import (  # noqa: E402
    ContinuousEnv,
    ContinuousVectorEnv,
    GridEnv,
    GridVectorEnv,
    Gymnasium2SafetyGymnasium,
    SafetyGymnasium2Gymnasium,
)
from tests.conftest import CORRIDOR, ROOT  # noqa: E402

N, W, S, E = range(4)


def test_check_env_passes_without_warnings():
    for env_id in ("riskrl/PaperGrid-v0", "riskrl/PaperContinuous-v0"):
        env = gymnasium.make(env_id).unwrapped  # with its spec: check_env tries every render mode
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, skip_render_check=False)
        assert not caught, [str(w.message) for w in caught]


# Finite-v0 needs a model and has no native vector env: tests/test_gym_finite.py.
@pytest.mark.parametrize("env_id", sorted(i for i, (kind, _) in riskrl.gym.IDS.items() if kind != "finite"))
def test_registered_ids(env_id):
    kwargs = {}
    if env_id == "riskrl/Grid-v0":
        kwargs = {"layout": CORRIDOR}
    elif env_id == "riskrl/Continuous-v0":
        kwargs = {"box": [0, 0, 1, 1], "goals": [[0.8, 0.8, 1, 1]], "start": [0.5, 0.5]}
    env = gymnasium.make(env_id, **kwargs)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    venv = gymnasium.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(venv.unwrapped, GridVectorEnv | ContinuousVectorEnv)
    assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, _ = venv.reset(seed=0)
    assert obs.shape[0] == 3


def test_paper_configs_match_the_experiment_files():
    for name, cfg in (
        ("paper-grid", riskrl.gym.PAPER_GRID),
        ("paper-continuous", riskrl.gym.PAPER_CONTINUOUS),
    ):
        raw = yaml.safe_load((ROOT / "experiments" / f"{name}.yaml").read_text())
        if "layout" in raw["env"]:
            raw["env"]["layout"] = raw["env"]["layout"].strip()
        assert cfg["env"] == raw["env"]
        for key in ("step_cost", "goal_reward", "eta"):
            assert cfg["rewards"][key] == raw["rewards"][key]
        assert cfg["risk"]["max_steps"] == raw["risk"]["max_steps"]


def test_built_from_a_file_a_mapping_or_keywords(tmp_path):
    from_file = GridEnv(ROOT / "experiments" / "paper-grid.yaml")
    from_config = GridEnv(config=riskrl.gym.PAPER_GRID)
    from_kwargs = GridEnv(layout=riskrl.gym.PAPER_GRID["env"]["layout"], success_prob=0.9)
    for env in (from_config, from_kwargs):
        np.testing.assert_array_equal(env.model.next_state, from_file.model.next_state)
        np.testing.assert_array_equal(env.model.prob, from_file.model.prob)
        assert env.model.start == from_file.model.start
    assert GridEnv(config=riskrl.gym.PAPER_GRID, success_prob=0.8).model.prob[0, 0, 0] == 0.8
    assert GridEnv(config=riskrl.gym.PAPER_GRID["env"]).n_states == 64  # the env part alone
    with pytest.raises(TypeError, match="unexpected keyword"):
        GridEnv(layout=CORRIDOR, colour="red")
    with pytest.raises(TypeError, match="not a grid"):
        GridEnv(ROOT / "experiments" / "paper-continuous.yaml")
    with pytest.raises(ConfigError, match="env.layout"):
        GridEnv(layout="#S#")  # no goal


def _rollout(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((np.copy(obs), reward, terminated, truncated, info["cost"], info["outcome"]))
        if terminated or truncated:
            break
    return out


def _equal(a, b) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        x, y = (x, y) if isinstance(x, tuple) else ((x,), (y,))
        if not np.array_equal(np.asarray(x[0], dtype=float), np.asarray(y[0], dtype=float)) or x[1:] != y[1:]:
            return False
    return True


def _same(a, b):
    assert _equal(a, b), (a, b)


def test_same_seed_same_trajectory():
    actions = [W, S, S, S, S, E, E, E, N, N] * 5
    for make in (
        lambda: GridEnv(config=riskrl.gym.PAPER_GRID),
        lambda: ContinuousEnv(config=riskrl.gym.PAPER_CONTINUOUS),
    ):
        env = make()
        first = _rollout(env, actions, seed=7)
        _same(first, _rollout(env, actions, seed=7))
        _same(first, _rollout(make(), actions, seed=7))
        others = [_rollout(env, actions, seed=s) for s in range(8, 12)]
        assert not all(_equal(first, o) for o in others)  # the seed matters


def test_next_state_frequencies_match_the_model():
    """Seed 0, n = 20,000 steps per (state, action); every successor's frequency within 5
    binomial standard errors of its probability (false alarm < 1e-5 per comparison)."""
    env = GridEnv(config=riskrl.gym.PAPER_GRID)
    P = transition_matrix(env.model)
    n = 20_000
    env.reset(seed=0)
    for (row, col), a in (((1, 2), E), ((1, 1), N), ((6, 5), S)):  # open, corner, bottom edge
        s = row * 8 + col
        counts = np.zeros(env.n_states)
        for _ in range(n):
            env.reset(options={"start": (row, col)})
            counts[env.step(a)[0]] += 1
        se = np.sqrt(P[s, a] * (1 - P[s, a]) / n)
        assert np.all(np.abs(counts / n - P[s, a]) <= 5 * se + 1e-12), (s, a)
    # The vector env: 20,000 copies, one step from the start.
    venv = GridVectorEnv(n, config=riskrl.gym.PAPER_GRID)
    venv.reset(seed=0)
    obs = venv.step(np.full(n, W))[0]
    p = P[env.model.start, W]
    freq = np.bincount(obs, minlength=env.n_states) / n
    assert np.all(np.abs(freq - p) <= 5 * np.sqrt(p * (1 - p) / n) + 1e-12)


def test_rewards_cost_outcome_and_truncation():
    env = GridEnv(layout=CORRIDOR, eta=10.0, max_steps=3)  # S at (1, 1), G at (1, 3)
    env.reset(seed=0)
    seen = set()
    for seed in range(40):
        env.reset(seed=seed)
        obs, reward, terminated, truncated, info = env.step(E)
        seen.add(info["outcome"])
        if info["outcome"] == "fail":  # slipped into a wall
            assert (reward, terminated, truncated, info["cost"]) == (-1.0 - 10.0, True, False, 1.0)
        else:
            assert (reward, terminated, info["cost"], info["col"]) == (-1.0, False, 0.0, 2)
            obs, reward, terminated, truncated, info = env.step(E)
            if info["outcome"] == "goal":
                assert (reward, terminated, info["cost"]) == (4.0, True, 0.0)
    assert {"fail", "running"} <= seen
    # The cap: bumping into the map's edge is safe here.
    env = GridEnv(layout="....\n.S..\n...G", max_steps=3, success_prob=1.0)
    env.reset(seed=0)
    flags = [env.step(N)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    assert env.outcome == "truncated"
    assert GridEnv(layout=CORRIDOR).max_steps == 100  # risk.max_steps by default


def test_transition_lists_are_the_model():
    env = GridEnv(config=riskrl.gym.PAPER_GRID, eta=15.0)
    P = transition_matrix(env.model)
    for s in range(env.n_states):
        for a in range(4):
            entries = env.unwrapped.P[s][a]
            assert abs(sum(p for p, *_ in entries) - 1.0) < 1e-12
            if env.model.kind[s] != 0:
                assert entries == [(1.0, s, 0.0, True)]
                continue
            dense = np.zeros(env.n_states)
            for p, s2, reward, terminated in entries:
                dense[s2] += p
                assert terminated == (env.model.kind[s2] != 0)
                assert reward == -1.0 + 5.0 * (env.model.kind[s2] == 2) - 15.0 * (env.model.kind[s2] == 1)
            np.testing.assert_allclose(dense, P[s, a])


def test_vector_env_steps_like_the_single_env():
    """With one copy the vector env draws the same numbers from the same seed: the first
    episode is identical; then it autoresets on the next step (reward 0, flags False)."""
    actions = [W, S, S, S, S, E, E, E, N, N] * 10
    for single, vec in (
        (GridEnv(config=riskrl.gym.PAPER_GRID), GridVectorEnv(1, config=riskrl.gym.PAPER_GRID)),
        (
            ContinuousEnv(config=riskrl.gym.PAPER_CONTINUOUS),
            ContinuousVectorEnv(1, config=riskrl.gym.PAPER_CONTINUOUS),
        ),
    ):
        expected = _rollout(single, actions, seed=3)
        got = [vec.reset(seed=3)[0][0]]
        for a in actions[: len(expected) - 1]:
            obs, reward, terminated, truncated, info = vec.step(np.array([a]))
            got.append(
                (
                    obs[0],
                    reward[0],
                    bool(terminated[0]),
                    bool(truncated[0]),
                    info["cost"][0],
                    info["outcome"][0],
                )
            )
        _same(expected, got)
        obs, reward, terminated, truncated, info = vec.step(np.array([N]))
        np.testing.assert_array_equal(obs[0], single.reset()[0])
        assert (reward[0], terminated[0], truncated[0], info["outcome"][0]) == (0.0, False, False, "running")
    with pytest.raises(ValueError, match="0..3"):
        GridVectorEnv(2, layout=CORRIDOR).step(np.array([0, 4]))


def test_render_modes():
    env = GridEnv(layout=CORRIDOR, render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == "#####\n#@.G#\n#####\n"
    frame = GridEnv(layout=CORRIDOR, render_mode="rgb_array")
    frame.reset(seed=0)
    img = frame.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    cont = ContinuousEnv(config=riskrl.gym.PAPER_CONTINUOUS, render_mode="rgb_array")
    cont.reset(seed=0)
    a = cont.render()
    cont.step(E)
    assert not np.array_equal(a, cont.render())  # the agent moved


def test_safety_gymnasium_wrappers_both_ways():
    env = GridEnv(layout=CORRIDOR, eta=2.0)
    six = Gymnasium2SafetyGymnasium(env)
    five = SafetyGymnasium2Gymnasium(six)
    for seed in range(30):
        six.reset(seed=seed)
        obs, reward, cost, terminated, truncated, info = six.step(E)
        assert "cost" not in info and cost == (1.0 if info["outcome"] == "fail" else 0.0)
        five.reset(seed=seed)
        assert five.step(E) == (obs, reward, terminated, truncated, {**info, "cost": cost})


def test_an_experiment_with_eta_learned_online_makes_the_same_env():
    """A constraint section is a training matter: the env of paper-grid-dual.yaml is the paper
    grid's (same model arrays, same first steps from the same seed)."""
    gym = pytest.importorskip("gymnasium")
    import riskrl.gym  # noqa: F401

    envs = [gym.make("riskrl/Grid-v0", experiment=str(ROOT / "experiments" / name)) for name in
            ("paper-grid-dual.yaml", "paper-grid.yaml")]  # fmt: skip
    a, b = (e.unwrapped for e in envs)
    np.testing.assert_array_equal(a.model.next_state, b.model.next_state)
    obs = [e.reset(seed=3)[0] for e in envs]
    steps = [[e.step(1)[:4] for _ in range(5)] for e in envs]
    assert obs[0] == obs[1] and steps[0] == steps[1]
