"""riskrl.gym through ``gymnasium.make``: step caps and TimeLimit, reset starts, bad keywords."""

from __future__ import annotations

import re

import pytest

gymnasium = pytest.importorskip("gymnasium")

import riskrl.gym  # noqa: E402, F401
from riskrl.gym import ContinuousEnv, GridEnv, GridVectorEnv  # noqa: E402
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
