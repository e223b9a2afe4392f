"""riskrl.gym through ``gymnasium.make``: step caps and TimeLimit, reset starts, bad keywords."""

from __future__ import annotations

import re

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import riskrl.gym  # noqa: E402
from riskrl.gym import ContinuousEnv, FiniteEnv, GridEnv, GridVectorEnv  # noqa: E402
from tests.conftest import CORRIDOR  # noqa: E402

BOX = {"box": [0, 0, 1, 1], "goals": [[0.8, 0.8, 1, 1]], "start": [0.5, 0.5]}


@pytest.mark.parametrize(
    ("make", "names"),
    [
        (
            lambda: GridEnv(layout=CORRIDOR, etaa=15),
            ("eta", "max_steps", "render_mode", "experiment", "config"),
        ),
        (lambda: ContinuousEnv(**BOX, etaa=15), ("eta", "max_steps", "render_mode", "box", "step_cost")),
        (
            lambda: gymnasium.make("riskrl/Grid-v0", layout=CORRIDOR, etaa=15),
            ("eta", "layout", "goal_reward"),
        ),
        (lambda: GridVectorEnv(2, layout=CORRIDOR, etaa=15), ("num_envs", "eta", "max_steps", "layout")),
    ],
)
def test_a_mistyped_keyword_lists_every_valid_one(make, names):
    with pytest.raises(TypeError, match="etaa") as err:
        make()
    message = str(err.value).split(" was raised from")[0]  # gymnasium.make appends the kwargs
    assert set(names) <= set(re.findall(r"\w+", message)), message


OPEN = "....\n.S..\n...G"  # bumping N into the edge is safe: an episode only ends by truncation


def _uniform_over(draws, support):
    """Every draw in support, each of its k values within 5 binomial sd of 1/k."""
    values, counts = np.unique(np.asarray(draws), return_counts=True)
    np.testing.assert_array_equal(values, support)
    p, n = 1 / len(support), len(draws)
    assert np.all(np.abs(counts / n - p) <= 5 * np.sqrt(p * (1 - p) / n)), counts


def _state(env):
    return (env.s, env.t, env.outcome, env.np_random.bit_generator.state)


def test_a_bad_start_is_refused_before_any_state_change():
    env = GridEnv(layout=OPEN + "\n.##.")  # 4 x 4, two unsafe cells
    env.reset(seed=5)
    env.step(2)
    before = _state(env)
    for bad in (12 + 1, (3, 1), (0, 4), (9, 0), -1, 99, "randm", (1,), "S"):
        with pytest.raises(ValueError, match=r"not a safe cell.*env\.safe_states.*'random'"):
            env.reset(seed=123, options={"start": bad})
        assert _state(env) == before, bad  # not even the seed was applied
    env.step(2)  # still usable, from where it was
    assert env.t == 2
    assert env.reset(options={"start": (1, 2)})[0] == 6 and env.reset(options={"start": 6})[0] == 6


def test_grid_safe_states_and_a_random_start():
    """seed 0, 6000 resets of the paper grid: uniform over env.safe_states (5 sd per cell), and
    the same seed draws the same starts."""
    env = GridEnv(config=riskrl.gym.PAPER_GRID)
    safe = env.safe_states
    assert np.all(env.model.kind[safe] == 0) and np.sum(env.model.kind == 0) == safe.size
    starts = [env.reset(seed=0 if i == 0 else None, options={"start": "random"})[0] for i in range(6000)]
    _uniform_over(starts, safe)
    again = [env.reset(seed=0 if i == 0 else None, options={"start": "random"})[0] for i in range(50)]
    assert again == starts[:50]
    assert env.reset(seed=0)[0] == env.model.start  # no option: the map's S, as before


def test_finite_random_start(tmp_path):
    from tests.test_finite import hand_model

    np.savez(tmp_path / "m.npz", **hand_model())
    env = FiniteEnv(model=str(tmp_path / "m.npz"), step_cost=1.0, goal_reward=10.0)
    safe = env.safe_states
    starts = [env.reset(seed=0 if i == 0 else None, options={"start": "random"})[0] for i in range(4000)]
    _uniform_over(starts, safe)
    env.reset(seed=1)
    before = (env.s, env.np_random.bit_generator.state)
    unsafe = int(np.flatnonzero(env.model.kind != 0)[0])
    for bad in (unsafe, "randm", (0, 1)):
        with pytest.raises(ValueError, match=r"not a safe state.*env\.safe_states"):
            env.reset(seed=9, options={"start": bad})
        assert (env.s, env.np_random.bit_generator.state) == before


def test_continuous_random_start_and_a_bad_start():
    """The paper world's random starts: all safe, and uniform over the safe region (each quarter
    of the box gets its share of the safe area, estimated from a 400 x 400 grid of points)."""
    from riskrl.envs.continuous import classify

    env = ContinuousEnv(config=riskrl.gym.PAPER_CONTINUOUS)
    m = env.model
    starts = np.array(
        [env.reset(seed=0 if i == 0 else None, options={"start": "random"})[0] for i in range(4000)]
    )
    assert all(classify(m.box, m.obstacles, m.goals, False, x, y, x, y) == 0 for x, y in starts)
    mid = (m.box[:2] + m.box[2:]) / 2
    g = np.linspace(0, 1, 400, endpoint=False) + 1 / 800
    pts = m.box[:2] + np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) * (m.box[2:] - m.box[:2])
    pts = pts[[classify(m.box, m.obstacles, m.goals, False, x, y, x, y) == 0 for x, y in pts]]
    for sx in (False, True):
        for sy in (False, True):
            p = np.mean(((pts[:, 0] > mid[0]) == sx) & ((pts[:, 1] > mid[1]) == sy))
            got = np.mean(((starts[:, 0] > mid[0]) == sx) & ((starts[:, 1] > mid[1]) == sy))
            assert abs(got - p) <= 5 * np.sqrt(p * (1 - p) / len(starts)) + 0.01, (sx, sy, got, p)
    env.reset(seed=2)
    before = (env.x.copy(), env.np_random.bit_generator.state)
    for bad in ((-1.0, 0.5), "randm", (np.nan, 0.5), (1, 2, 3)):
        with pytest.raises(ValueError, match="not a safe point"):
            env.reset(seed=3, options={"start": bad})
        assert np.array_equal(env.x, before[0]) and env.np_random.bit_generator.state == before[1]


def test_a_bad_start_through_make_is_a_clear_error():
    """A clear ValueError; the env stays usable. (gymnasium 1.4's PassiveEnvChecker alone breaks
    if the very first reset raises: its next step fails unpacking the reset it never saw.)"""
    env = gymnasium.make("riskrl/Grid-v0", layout=CORRIDOR)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"options\['start'\] = 0: not a safe cell"):
        env.reset(options={"start": 0})
    assert env.step(3)[0] in (2, 5, 7, 12)  # from S at (1, 1): a neighbour
    env = gymnasium.make("riskrl/Grid-v0", layout=CORRIDOR, disable_env_checker=True)
    with pytest.raises(ValueError, match="not a safe cell"):
        env.reset(options={"start": 0})
    env.reset(seed=0, options={"start": "random"})
    assert env.step(3)[4]["outcome"] in ("running", "goal", "fail")


# Step caps. Gymnasium 1.x's make gives an env a spec with max_episode_steps=None and wraps a
# TimeLimit only when asked, without telling the env; riskrl's envs cap episodes themselves
# (max_steps, labelled "truncated"), and their spec says that cap.


def _episode(env, seed, action=0, actions=None):
    """One episode's (obs, reward, terminated, truncated, info) steps: ``action`` every step, or
    actions drawn from ``actions`` (a Generator)."""
    steps = [env.reset(seed=seed)]
    while True:
        a = action if actions is None else int(actions.integers(4))
        steps.append(env.step(a))
        if steps[-1][2] or steps[-1][3]:
            return steps


def test_make_alone_is_unchanged_and_its_spec_says_the_cap():
    """gymnasium.make(id) steps exactly as the env built directly (the code of before), and
    env.spec.max_episode_steps is the cap that ends its episodes (risk.max_steps = 100)."""
    made = gymnasium.make("riskrl/PaperGrid-v0")
    direct = GridEnv(config=riskrl.gym.PAPER_GRID)
    assert made.spec.max_episode_steps == made.unwrapped.spec.max_episode_steps == 100
    assert gymnasium.spec("riskrl/PaperGrid-v0").max_episode_steps is None  # no TimeLimit added
    ra, rb = np.random.default_rng(1), np.random.default_rng(1)
    for seed in range(30):  # 30 episodes of uniformly random actions, seeds 0..29
        assert _episode(made, seed, actions=ra) == _episode(direct, seed, actions=rb)
    # An episode that only the cap ends: N on the open map's top row is always safe.
    made = gymnasium.make("riskrl/Grid-v0", layout=OPEN)
    steps = _episode(made, seed=4)
    assert steps == _episode(GridEnv(layout=OPEN), seed=4)
    assert len(steps) - 1 == made.spec.max_episode_steps == 100
    assert steps[-1][3] and steps[-1][4]["outcome"] == "truncated"
    assert all(s[4]["outcome"] == "running" and not s[3] for s in steps[1:-1])
    again = gymnasium.make(made.spec)  # the spec remakes the same env (now with a TimeLimit at 100)
    assert _episode(again, seed=4) == steps
    timed = gymnasium.wrappers.TimeAwareObservation(gymnasium.make("riskrl/Grid-v0", layout=OPEN))
    assert timed.max_timesteps == 100  # without a limit in the spec it refuses the env


def test_max_steps_through_make_sets_the_cap_and_the_spec(tmp_path):
    for cap in (250, 3):
        env = gymnasium.make("riskrl/Grid-v0", layout=OPEN, max_steps=cap)
        steps = _episode(env, seed=0)
        assert len(steps) - 1 == env.spec.max_episode_steps == cap
        assert steps[-1][4]["outcome"] == "truncated"
    env = gymnasium.make("riskrl/Grid-v0", layout=OPEN, max_steps=0)  # no cap at all
    assert env.spec.max_episode_steps is None
    env.reset(seed=0)
    assert not any(env.step(0)[3] for _ in range(300))
    assert gymnasium.make("riskrl/PaperContinuous-v0").spec.max_episode_steps == 100
    assert gymnasium.make("riskrl/PaperContinuous-v0", max_steps=7).spec.max_episode_steps == 7
    from tests.test_finite import hand_model

    np.savez(tmp_path / "m.npz", **hand_model())
    finite = {"model": str(tmp_path / "m.npz"), "step_cost": 1.0, "goal_reward": 10.0}
    assert gymnasium.make("riskrl/Finite-v0", **finite).spec.max_episode_steps == 100
    assert gymnasium.make("riskrl/Finite-v0", **finite, max_steps=0).spec.max_episode_steps is None


def test_make_vec_max_episode_steps_is_the_vector_envs_cap():
    """make_vec passes max_episode_steps to the native vector env: copies are truncated at that
    step with outcome "truncated" and reset on the next; with max_steps it must agree."""

    def make(**kw):
        return gymnasium.make_vec(
            "riskrl/Grid-v0", 3, vectorization_mode="vector_entry_point", layout=OPEN, **kw
        )

    venv = make(max_episode_steps=7)
    assert venv.unwrapped.max_steps == venv.spec.max_episode_steps == 7
    venv.reset(seed=0)
    out = [venv.step(np.zeros(3, dtype=np.int64)) for _ in range(8)]
    assert [bool(o[3].all()) for o in out] == [False] * 6 + [True, False]
    assert [set(o[4]["outcome"]) for o in out] == [{"running"}] * 6 + [{"truncated"}, {"running"}]
    np.testing.assert_array_equal(out[7][0], [5, 5, 5])  # reset to S at (1, 1)
    assert make().spec.max_episode_steps == 100  # risk.max_steps
    assert make(max_episode_steps=-1).spec.max_episode_steps == 100  # -1: no TimeLimit, as make
    assert make(max_episode_steps=9, max_steps=9).unwrapped.max_steps == 9
    with pytest.raises(ValueError, match=r"max_steps=5 and max_episode_steps=7 contradict"):
        make(max_episode_steps=7, max_steps=5)
    for bad in (0, -2, 2.5):
        with pytest.raises(ValueError, match="max_episode_steps must be an integer >= 1"):
            make(max_episode_steps=bad)
