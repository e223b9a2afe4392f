"""Tabular Q-learning written only against the Gymnasium API, on riskrl/PaperGrid-v0.

The agent knows nothing of riskrl: it sees observations, rewards and ``info["cost"]`` (1.0 on
entering an unsafe cell), and learns on the Lagrangian reward ``reward - eta * cost``. It saves
its greedy policy as a .npy of one action per state, for ``riskrl evaluate`` to judge:

    python examples/q_learning_gym.py --episodes 20000 --eta 15 --out q_policy.npy
    riskrl evaluate experiments/paper-grid.yaml q_policy.npy --method exact,mc
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import riskrl.gym  # noqa: F401  (registers the riskrl/ environment ids)


def train(episodes: int, eta: float, seed: int, block: int = 1000) -> np.ndarray:
    """Q-learning, epsilon = alpha = 1 / k in the k-th block of ``block`` episodes, gamma = 1."""
    env = gym.make("riskrl/PaperGrid-v0")
    q = np.zeros((env.observation_space.n, env.action_space.n))
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    failures = 0
    for episode in range(episodes):
        eps = alpha = 1.0 / (episode // block + 1)
        obs, _ = env.reset()
        done = False
        while not done:
            if rng.random() < eps:
                action = int(rng.integers(env.action_space.n))
            else:
                action = int(np.argmax(q[obs]))
            nxt, reward, terminated, truncated, info = env.step(action)
            target = reward - eta * info["cost"] + (0.0 if terminated else q[nxt].max())
            q[obs, action] += alpha * (target - q[obs, action])
            failures += info["cost"] > 0
            obs, done = nxt, terminated or truncated
    env.close()
    print(f"trained {episodes:,} episodes at eta = {eta:g}: {failures / episodes:.3f} of them failed")
    return np.argmax(q, axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20_000)
    parser.add_argument("--eta", type=float, default=15.0, help="penalty per unit of cost")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="q_policy.npy", help="where to save the greedy policy")
    args = parser.parse_args()
    policy = train(args.episodes, args.eta, args.seed)
    np.save(args.out, policy)
    print(f"saved the greedy policy ({policy.size} states) to {args.out}")


if __name__ == "__main__":
    main()
