"""Free heading angles in the continuous world (issue 19, second part): the config and the angle
step (``envs.continuous.move_angle``), the Lagrangian actor-critic kernel
(``algorithms.actor_critic``) against the plain-Python reference of ``tests/naive.py`` (same
draws), its determinism across threads and seed subsets, and a learning check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from riskrl.base.config import ConfigError, validate
from riskrl.base.config_envs import ContinuousEnv
from riskrl.envs.continuous import angle_step, build_continuous, continuous_step, heading_table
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
    assert env.model_dump(mode="json")["actions"] == CONTINUOUS  # recorded: loads back the same world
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
