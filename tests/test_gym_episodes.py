"""riskrl.gym.episodes' fast paths against Gymnasium's own definitions: the whole-array action
check against ``space.contains`` action by action, the Box observation batch against
``gymnasium.vector.utils.concatenate``, and a wrong action still named in one line."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
from gymnasium import spaces  # noqa: E402
from gymnasium.vector.utils import concatenate, create_empty_array  # noqa: E402

from riskrl.base.errors import BadInput  # noqa: E402
from riskrl.gym.episodes import GymEpisodes, _all_contained  # noqa: E402

SPACES = [
    spaces.Discrete(3),
    spaces.Discrete(4, start=-2),
    spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32),
    spaces.Box(np.array([0.0, -5.0]), np.array([1.0, 5.0]), dtype=np.float64),
    spaces.Box(0, 10, shape=(3,), dtype=np.int64),
]


@pytest.mark.parametrize("space", SPACES, ids=str)
def test_the_whole_array_check_says_what_contains_says(space):
    """400 random arrays of 8 actions a space (seed 0), of int and float dtypes, some in range,
    some one step outside: True exactly when every action is contained."""
    gen = np.random.default_rng(0)
    agree = {True: 0, False: 0}
    for _ in range(400):
        out = gen.random() < 0.5  # one action pushed just outside the space
        if isinstance(space, spaces.Discrete):
            arr = gen.integers(space.start, space.start + space.n, size=8)
            if out:
                arr[gen.integers(8)] = gen.choice([space.start - 1, space.start + space.n])
            if gen.random() < 0.2:
                arr = arr.astype(float)
        else:
            low, high = np.broadcast_to(space.low, space.shape), np.broadcast_to(space.high, space.shape)
            arr = gen.uniform(low, high, size=(8, *space.shape))
            if out:
                i, j = gen.integers(8), gen.integers(space.shape[0])
                arr[i, j] = low[j] - 1.5 if gen.random() < 0.5 else high[j] + 1.5
            arr = arr.astype(gen.choice([np.float32, np.float64, np.int64]))
        want = all(space.contains(a) for a in arr)
        assert _all_contained(space, arr) == want
        agree[want] += 1
    assert agree[True] > 20 and agree[False] > 20


def test_a_box_observation_batch_is_concatenates():
    """The Box batch given to the policy equals ``concatenate``'s (values, dtype, shape)."""
    space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
    obs = [np.random.default_rng(i).uniform(-1, 1, 3) for i in range(5)]  # float64 in, float32 space
    seen = {}

    class Env(gym.Env):
        observation_space, action_space = space, spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return obs[0], {}

        def step(self, action):
            return obs[0], 0.0, True, False, {"cost": 0.0}

    gym.register("episodestest/Box-v0", entry_point=Env, disable_env_checker=True)

    def policy(batch):
        seen["batch"] = batch
        return np.zeros(len(batch), dtype=np.int64)

    eps = GymEpisodes("episodestest/Box-v0", {}, policy, "policy")
    got = eps._act(obs)
    want = concatenate(space, obs, create_empty_array(space, len(obs)))
    assert seen["batch"].dtype == want.dtype and np.array_equal(seen["batch"], want) and len(got) == 5
    with pytest.raises(BadInput, match=r"returned action 2 for observation 0, not in Discrete\(2\)"):
        eps.policy = lambda batch: np.full(len(batch), 2)
        eps._act(obs)
    eps.close()


class _Walk(gym.Env):
    """Episodes of 1 to ~40 steps (each step ends the episode with probability 0.1, from
    ``np_random``), a random reward, a cost of 1 with probability 0.02 a step, truncated by the
    env at 25 steps when ``truncate_at`` is 25."""

    observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
    action_space = spaces.Discrete(2)

    def __init__(self, truncate_at: int = 25):
        self.truncate_at, self.t = truncate_at, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0, self.np_random.random()]), {}

    def step(self, action):
        self.t += 1
        u = self.np_random.random(3)
        info = {"cost": float(u[1] < 0.02)}
        obs = np.array([float(self.t), u[2]])
        return obs, float(u[0]) + int(action), bool(u[0] < 0.1), self.t >= self.truncate_at, info


def _one_by_one(seeds, policy, max_steps):
    """The same episodes, each alone in one env, in the plainest loop: the reference."""
    env, rows = _Walk(), []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        ret = cost = 0.0
        n, failed = 0, False
        while True:
            action = policy(obs[None])[0]
            obs, reward, terminated, truncated, info = env.step(action)
            ret, cost, n = ret + reward, cost + info["cost"], n + 1
            failed = failed or info["cost"] > 0
            if terminated or truncated or n >= max_steps:
                break
        outcome = 1 if failed else (0 if terminated else 2)
        rows.append((ret, cost, n, outcome))
    return [np.array(col) for col in zip(*rows, strict=True)]


@pytest.mark.parametrize("max_steps", [20, 10_000])
@pytest.mark.parametrize("copies", [1, 3, 8, 64])
def test_copies_in_lockstep_give_each_episode_as_run_alone(copies, max_steps):
    """60 episodes (seeds 100..159) of 1 to 25 steps (truncated by certify's step cap at 20, or
    by the env at 25) on 1, 3, 8 or 64 copies stepped together: return, cost, length and outcome
    of each equal the episode run alone in one env (exactly: the same floats in the same order).
    Fails if a copy still running drops out of the lockstep when another one ends."""
    if "episodestest/Walk-v0" not in gym.registry:
        gym.register("episodestest/Walk-v0", entry_point=_Walk, disable_env_checker=True)
    policy = lambda obs: (obs[:, 1] > 0.5).astype(np.int64)  # noqa: E731
    seeds = np.arange(100, 160)
    eps = GymEpisodes("episodestest/Walk-v0", {}, policy, "policy", max_steps=max_steps, copies=copies)
    got = eps.run(seeds)
    eps.close()
    want = _one_by_one(seeds, policy, max_steps=max_steps)
    for name, col, ref in zip(got._fields, got, want, strict=True):
        assert np.array_equal(col, ref), name
    assert set(got.outcome.tolist()) == {0, 1, 2} and got.length.min() == 1
    assert got.length.max() == min(max_steps, 25)
