"""A Safety-Gymnasium-style agent with a PID Lagrangian multiplier, on riskrl/PaperGrid-v0.

The agent is written as constrained-RL code usually is: against Safety-Gymnasium's step signature
``(obs, reward, cost, terminated, truncated, info)`` (riskrl's wrapper provides it), with tabular
Q-learning on ``reward - eta * cost`` and eta from a PID controller on the episodes' mean cost
against the limit, as in Stooke, Achiam & Abbeel (2020) and OmniSafe's ``PIDLagrangian``
(``I <- max(0, I + ki e)``, P and the derivative on EMAs, ``eta = max(0, kp P + I + kd D)``).
It knows nothing else of riskrl. It saves its greedy policy for ``riskrl evaluate`` to judge, and
``riskrl solve --delta`` gives the exact optimum to compare with:

    python examples/pid_lagrangian_gym.py --episodes 50000 --limit 0.40 --out pid_policy.npy
    riskrl evaluate experiments/paper-grid.yaml pid_policy.npy --method exact,mc
    riskrl solve experiments/paper-grid.yaml --delta 0.40

``train(env_factory, budget, delta, seed)`` is the same agent as a method of ``riskrl benchmark``
(a suite's ``external: [{name: pid-gym, entry: "examples/pid_lagrangian_gym.py:train"}]``, see
docs/benchmark-suites.md): it trains on the env the benchmark hands it and returns its greedy
policy as a callable, which the benchmark judges against the exact optimum.
"""

from __future__ import annotations

import argparse
from collections import deque

import gymnasium as gym
import numpy as np

import riskrl.gym  # noqa: F401  (registers the riskrl/ environment ids)
from riskrl.gym.safety import Gymnasium2SafetyGymnasium


class PIDLagrangian:
    """The multiplier: call ``update(mean_cost)`` once per batch of episodes."""

    def __init__(self, limit, kp=20.0, ki=2.0, kd=0.0, ema=0.95, d_delay=10, eta_max=1000.0):
        self.limit, self.kp, self.ki, self.kd, self.ema, self.eta_max = limit, kp, ki, kd, ema, eta_max
        self.integral = self.p_ema = self.cost_ema = 0.0
        self.delayed = deque(maxlen=d_delay + 1)
        self.eta = 0.0

    def update(self, mean_cost: float) -> float:
        error = mean_cost - self.limit
        self.integral = max(0.0, self.integral + self.ki * error)
        self.p_ema = self.ema * self.p_ema + (1 - self.ema) * error
        self.cost_ema = self.ema * self.cost_ema + (1 - self.ema) * mean_cost
        self.delayed.append(self.cost_ema)
        derivative = max(0.0, self.cost_ema - self.delayed[0])
        self.eta = min(self.eta_max, max(0.0, self.kp * self.p_ema + self.integral + self.kd * derivative))
        return self.eta


def learn(env, episodes: int, limit: float, seed: int, batch: int = 1000, block: int = 1000):
    """Q-learning (epsilon = alpha = 1 / k in the k-th block of ``block`` episodes, gamma = 1),
    eta updated after every ``batch`` episodes, on ``env`` (a Gymnasium env with ``info["cost"]``
    and ``Discrete`` observations). Returns the greedy policy and eta's history."""
    env = Gymnasium2SafetyGymnasium(env)
    q = np.zeros((env.observation_space.n, env.action_space.n))
    rng = np.random.default_rng(seed)
    pid = PIDLagrangian(limit)
    env.reset(seed=seed)
    costs, history = [], []
    for episode in range(episodes):
        eps = alpha = 1.0 / (episode // block + 1)
        obs, _ = env.reset()
        done, episode_cost = False, 0.0
        while not done:
            if rng.random() < eps:
                action = int(rng.integers(env.action_space.n))
            else:
                action = int(np.argmax(q[obs]))
            nxt, reward, cost, terminated, truncated, _ = env.step(action)
            target = reward - pid.eta * cost + (0.0 if terminated else q[nxt].max())
            q[obs, action] += alpha * (target - q[obs, action])
            episode_cost += cost
            obs, done = nxt, terminated or truncated
        costs.append(episode_cost)
        if len(costs) == batch:
            history.append(pid.update(float(np.mean(costs))))
            costs = []
    env.close()
    return np.argmax(q, axis=1), history


def train(
    env_factory, budget: int, delta: float, seed: int, batch: int | None = None, block: int | None = None
):
    """The agent as a ``riskrl benchmark`` method: ``budget`` episodes on ``env_factory()`` with
    limit ``delta``; eta updated every ``batch`` episodes and the schedule's block of ``block``
    episodes (both default: ``budget // 50``, at most 1,000, the script's value). Returns the
    greedy policy: observations (state indices) -> actions."""
    step = max(1, min(1000, budget // 50))
    greedy, _ = learn(env_factory(), budget, delta, seed, batch or step, block or step)

    def policy(obs):
        return greedy[np.asarray(obs, dtype=np.int64)]

    return policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50_000)
    parser.add_argument("--limit", type=float, default=0.40, help="the cost limit: Delta")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="pid_policy.npy", help="where to save the greedy policy")
    args = parser.parse_args()
    policy, history = learn(gym.make("riskrl/PaperGrid-v0"), args.episodes, args.limit, args.seed)
    np.save(args.out, policy)
    tail = ", ".join(f"{e:.1f}" for e in history[-5:])
    print(f"eta after {len(history)} updates: {tail} (last five)")
    print(f"saved the greedy policy ({policy.size} states) to {args.out}")


if __name__ == "__main__":
    main()
