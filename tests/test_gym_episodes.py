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
