"""riskrl/Finite-v0: a finite model and the racetrack through Gymnasium, against the model they wrap.

The racetrack's transitions through the env are checked against the rule written out literally in
tests/test_racetrack_env.py (not against the model arrays), state by state and action by action,
with the env's uniform draw pinned on each side of the slip probability.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import riskrl.gym  # noqa: E402, F401 (registers the ids)
from riskrl.gym import FiniteEnv  # noqa: E402
from tests.conftest import ROOT  # noqa: E402
from tests.test_finite import hand_model  # noqa: E402
from tests.test_racetrack_env import naive_states, naive_successors  # noqa: E402

TINY = ROOT / "experiments" / "racetrack-tiny.yaml"


class PinnedUniform:
    """Stands in for ``env.np_random``: ``random()`` returns ``u``."""

    def __init__(self, u: float):
        self.u = u

    def random(self) -> float:
        return self.u


def test_check_env_racetrack_and_finite(tmp_path):
    np.savez(tmp_path / "m.npz", **hand_model())
    envs = [
        gymnasium.make("riskrl/Finite-v0", experiment=TINY).unwrapped,
        gymnasium.make(
            "riskrl/Finite-v0", model=str(tmp_path / "m.npz"), step_cost=1.0, goal_reward=10.0
        ).unwrapped,
    ]
    for env in envs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check_env(env, skip_render_check=True)
    assert envs[0].action_space.n == 9 and envs[1].action_space.n == 3


def test_racetrack_transitions_follow_the_rule():
    env = FiniteEnv(TINY)
    exp = env.experiment.env
    rows = exp.track.splitlines()
    order, index, crash, finish = naive_states(rows, exp.max_speed)
    where = {"crash": crash, "finish": finish}
    accel = [(ar, ac) for ar in (-1, 0, 1) for ac in (-1, 0, 1)]
    reward = {"crash": -1.0, "finish": -1.0 + env.goal_reward}
    for s, state in enumerate(order):
        for a, (ar, ac) in enumerate(accel):
            (moved, p_move), (slipped, _) = naive_successors(rows, exp.max_speed, exp.slip, state, ar, ac)
            for u, want in ((0.0, moved), (p_move - 1e-12, moved), (p_move, slipped), (1 - 1e-12, slipped)):
                env.reset(options={"start": s})
                env.np_random = PinnedUniform(u)
                obs, r, term, trunc, info = env.step(a)
                assert obs == (where[want] if isinstance(want, str) else index[want]), (state, a, u)
                assert term == isinstance(want, str)
                assert info["cost"] == (1.0 if want == "crash" else 0.0)
                assert r == (reward[want] if isinstance(want, str) else -1.0)
                if not term:
                    assert (info["row"], info["col"], info["v_row"], info["v_col"]) == want


def test_reset_draws_uniform_over_start_cells():
    # seed 0, 4000 resets, 2 start cells: each within 5 sd of 1/2 (sd = sqrt(1/4 / 4000)).
    env = FiniteEnv(TINY)
    starts = [env.reset(seed=0 if i == 0 else None)[0] for i in range(4000)]
    values, counts = np.unique(starts, return_counts=True)
    np.testing.assert_array_equal(values, env.model.start_states)
    assert np.all(np.abs(counts / 4000 - 0.5) < 5 * np.sqrt(0.25 / 4000))
    with pytest.raises(ValueError, match="not a safe state"):
        env.reset(options={"start": env.world.states.crash})


def test_finite_env_rewards_and_p_against_model(tmp_path):
    np.savez(tmp_path / "m.npz", **hand_model())
    env = FiniteEnv(model=str(tmp_path / "m.npz"), step_cost=1.0, goal_reward=10.0, eta=5.0)
    m = hand_model()
    goal, unsafe = len(m["kind"]) - 1, len(m["kind"]) - 2
    assert env.P[0][0] == [(0.7, goal, 9.0, True), (0.3, unsafe, -6.0, True)]
    env.reset()
    env.np_random = PinnedUniform(0.75)  # above 0.7: the dash fails
    obs, r, term, _, info = env.step(0)
    assert (obs, r, term, info["outcome"], info["cost"]) == (unsafe, -6.0, True, "fail", 1.0)
