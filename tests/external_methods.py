"""Benchmark methods given as entry points (``tests.external_methods:NAME``), for
tests/test_benchmark_external.py: each knows what it did, so a test can check what riskrl counted."""

from __future__ import annotations

import numpy as np

TAKEN: dict[tuple[float, int], dict[str, int]] = {}  # (delta, seed) -> the steps and episodes taken


def counted(env_factory, budget, delta, seed, episodes=3, extra_steps=5, action=3):
    """Takes a known number of steps in two envs of the factory: ``episodes`` whole episodes of
    ``action`` in the first (seeded by ``seed``), ``extra_steps`` steps of an episode left
    unfinished in the second, and a reset with no step (not an episode); returns a table that
    always plays ``action``."""
    steps = 0
    env = env_factory()
    env.reset(seed=seed)
    for _ in range(episodes):
        env.reset()
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(action)
            steps += 1
            done = terminated or truncated
    other = env_factory()
    other.reset(seed=seed + 1)
    for _ in range(extra_steps):
        other.step(0)
        steps += 1
    other.reset()  # a reset with no step after it: not an episode
    TAKEN[(delta, seed)] = {"steps": steps, "episodes": episodes + (extra_steps > 0)}
    return np.full(env.observation_space.n, action, dtype=np.int64)


def heading(env_factory, budget, delta, seed, action=0, steps=10):
    """A continuous world's method: ``steps`` steps, then the callable that always plays ``action``."""
    env = env_factory()
    env.reset(seed=seed)
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    TAKEN[(delta, seed)] = {"steps": steps}
    return lambda points: np.full(len(points), action, dtype=np.int64)


def raises(env_factory, budget, delta, seed):
    env_factory().reset(seed=seed)
    raise RuntimeError("my learner diverged")


def exits(env_factory, budget, delta, seed):
    raise SystemExit(0)  # would end riskrl with "success" and nothing written


def not_a_policy(env_factory, budget, delta, seed):
    return 42


def too_few_actions(env_factory, budget, delta, seed):
    return lambda obs: np.zeros(1, dtype=np.int64)


def uniform(env_factory, budget, delta, seed):
    """One step, no learning: the uniformly random policy as (S, A) action probabilities."""
    env = env_factory()
    env.reset(seed=seed)
    env.step(0)
    return np.full((env.observation_space.n, 4), 0.25)


def as_file(env_factory, budget, delta, seed, path=""):
    """No training: the name of a policy file, as riskrl evaluate takes it."""
    return path
