"""Off-the-shelf deep RL as a ``riskrl benchmark`` method: Stable-Baselines3 DQN or PPO on
``reward - eta * cost``, eta from a simple rule. An example, not a tuned method.

Needs the sb3 extra (``pip install 'riskrl[sb3]'``: stable-baselines3 and torch). Enter it in a
suite (docs/benchmark-suites.md, "Entering your own method")::

    external:
      - {name: sb3-dqn, entry: examples/sb3_benchmark_method.py:dqn}
      - {name: sb3-ppo, entry: examples/sb3_benchmark_method.py:ppo, options: {reward_scale: 1.0}}

Each is called as ``dqn(env_factory, budget, delta, seed, **options)``: it wraps one env of the
factory so that its reward is ``reward_scale * (reward - eta * info["cost"])`` (the Lagrangian
reward of eq. 10; the cost is 1 on the step that enters a hazard), trains the SB3 model on it
for ``budget`` episodes (``StopTrainingOnMaxEpisodes``; riskrl's wrapper counts every step SB3
takes, exploration included) and returns its greedy policy, ``model.predict(obs,
deterministic=True)``, which riskrl calls with every state index of a tabular world (SB3
one-hot encodes a ``Discrete`` observation) or with the points of a continuous one.

The rule for eta (``eta=`` overrides it): ``goal_reward / delta``, the price at which a failure
with probability ``delta`` costs as much as the goal is worth -- a guess that knows nothing of
the map, which is the point: the benchmark shows how far such a guess lands from the
constrained optimum. ``reward_scale`` defaults to 0.05: by hand on the paper's grid, DQN on the
unscaled reward took the risky route at eta 50 (regret 2.81) and at rewards scaled by 0.05 came
within 0.07 of J*; PPO learned to fail on the first step on both worlds tried (issue 21).
"""

from __future__ import annotations

import gymnasium
import numpy as np


class LagrangianReward(gymnasium.Wrapper):
    """reward -> ``scale * (reward - eta * info["cost"])``."""

    def __init__(self, env: gymnasium.Env, eta: float, scale: float):
        super().__init__(env)
        self.eta, self.scale = float(eta), float(scale)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        shaped = self.scale * (float(reward) - self.eta * float(info.get("cost", 0.0)))
        return obs, shaped, terminated, truncated, info


def eta_rule(env: gymnasium.Env, delta: float) -> float:
    """``goal_reward / delta`` (the module docstring)."""
    return float(env.unwrapped.goal_reward) / float(delta)


def _train(algorithm, env_factory, budget, delta, seed, eta=None, reward_scale=0.05, **kwargs):
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

    env = env_factory()
    eta = eta_rule(env, delta) if eta is None else float(eta)
    model = algorithm(
        "MlpPolicy", LagrangianReward(env, eta, reward_scale), seed=int(seed), verbose=0, **kwargs
    )
    cap = max(1, int(getattr(env.unwrapped, "max_steps", 0) or 1000))
    model.learn(total_timesteps=int(budget) * cap, callback=StopTrainingOnMaxEpisodes(int(budget)))

    def policy(obs):
        return np.asarray(model.predict(np.asarray(obs), deterministic=True)[0]).reshape(-1)

    return policy


def dqn(env_factory, budget, delta, seed, **options):
    """SB3 DQN (its defaults, ``options`` to its constructor beside eta / reward_scale)."""
    from stable_baselines3 import DQN

    return _train(DQN, env_factory, budget, delta, seed, **options)


def ppo(env_factory, budget, delta, seed, **options):
    """SB3 PPO (its defaults, ``options`` to its constructor beside eta / reward_scale)."""
    from stable_baselines3 import PPO

    return _train(PPO, env_factory, budget, delta, seed, **options)
