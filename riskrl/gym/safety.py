"""Safety-Gymnasium's step signature, both ways, without depending on Safety-Gymnasium.

Safety-Gymnasium's envs return ``(obs, reward, cost, terminated, truncated, info)``; Gymnasium's
(and ``riskrl.gym``'s) return ``(obs, reward, terminated, truncated, info)`` with the cost in
``info["cost"]``. ``Gymnasium2SafetyGymnasium`` wraps a Gymnasium env for code written against
Safety-Gymnasium; ``SafetyGymnasium2Gymnasium`` wraps an env with the 6-tuple (anything with
``reset``, ``step``, ``action_space``, ``observation_space``) for plain Gymnasium code.
"""

from __future__ import annotations

from typing import Any

import gymnasium


class Gymnasium2SafetyGymnasium(gymnasium.Wrapper):
    """``step`` returns ``(obs, reward, cost, terminated, truncated, info)``; the cost is taken
    out of ``info["cost"]`` (0.0 where an env gives none)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        cost = float(info.pop("cost", 0.0))
        return obs, reward, cost, terminated, truncated, info


class SafetyGymnasium2Gymnasium(gymnasium.Env):
    """A 6-tuple env as a Gymnasium env: ``step`` returns the 5-tuple, the cost in
    ``info["cost"]``. ``reset`` seeds the wrapped env (its randomness is its own)."""

    def __init__(self, env: Any):
        self.env = env
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self.metadata = getattr(env, "metadata", {})
        self.render_mode = getattr(env, "render_mode", None)

    @property
    def unwrapped(self):
        return getattr(self.env, "unwrapped", self.env)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, cost, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "cost": float(cost)}

    def render(self):
        return self.env.render()

    def close(self):
        close = getattr(self.env, "close", None)
        if close is not None:
            close()
