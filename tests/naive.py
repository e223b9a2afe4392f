"""Slow, obviously-correct reference implementations, line by line with the paper's algorithms.

They draw from ``numpy.random.Generator(SFC64)`` -- NumPy's own generator, not riskrl's -- in the
same order as the kernels: per step of a learner, one uniform for epsilon-greedy (a second one
only when exploring) and one for the transition. Because ``riskrl.rng.uniform`` is bit-identical
to ``Generator(SFC64).random()``, kernel and reference must agree exactly.
"""

from __future__ import annotations

import numpy as np

SAFE, UNSAFE, GOAL = 0, 1, 2


def generator(master: int, seed: int, phase: int) -> np.random.Generator:
    return np.random.Generator(np.random.SFC64(np.random.SeedSequence(master, spawn_key=(seed, phase))))


def sample_next(model, s, a, u):
    """Successor for uniform u: the first outcome whose cumulative probability exceeds u."""
    acc = 0.0
    K = model.next_state.shape[2]
    for k in range(K):
        acc = model.cdf[s, a, k]
        if u < acc or k == K - 1:
            return int(model.next_state[s, a, k])
    raise AssertionError("unreachable")


def argmax_first(values):
    best = 0
    for a in range(1, len(values)):
        if values[a] > values[best]:
            best = a
    return best


def epsilon_greedy(values, epsilon, gen):
    if gen.random() < epsilon:
        return int(gen.random() * len(values))
    return argmax_first(values)


def q_learning(model, step_cost, goal_reward, gamma, eta, epsilon, alpha, max_steps, gen):
    """Algorithm 1. Returns Q (S, A) and per-episode (outcome, steps, return)."""
    S, A = model.next_state.shape[:2]
    Q = np.zeros((S, A))  # line 1: zero everywhere, in particular at terminal states
    episodes = []
    for ep in range(len(epsilon)):  # line 2
        s = model.start  # line 3
        t, ret, outcome = 0, 0.0, 2
        while t < max_steps:  # line 4
            a = epsilon_greedy(Q[s], epsilon[ep], gen)  # line 5
            s2 = sample_next(model, s, a, gen.random())  # line 6
            t += 1
            if model.kind[s2] == GOAL:  # lines 7-9
                Q[s, a] = Q[s, a] + alpha[ep] * (-step_cost + goal_reward - Q[s, a])
                ret += -step_cost + goal_reward
                outcome = 0
                break
            elif model.kind[s2] == UNSAFE:  # lines 11-13
                Q[s, a] = Q[s, a] + alpha[ep] * (-step_cost - eta - Q[s, a])
                ret += -step_cost - eta
                outcome = 1
                break
            else:  # lines 15-17
                Q[s, a] = Q[s, a] + alpha[ep] * (-step_cost + gamma * max(Q[s2]) - Q[s, a])
                ret += -step_cost
                s = s2
        episodes.append((outcome, t, ret))
    return Q, episodes


def td0(model, policy, alpha, max_steps, timeout_fail, gen):
    """Algorithm 2 with the step cap. Returns V (S,) and V(I) after every episode."""
    V = np.zeros(model.kind.shape[0])  # line 1
    trace = []
    for ep in range(len(alpha)):  # line 2
        s = model.start  # line 3
        t = 0
        while True:
            s2 = sample_next(model, s, policy[s], gen.random())  # lines 5-6
            t += 1
            if model.kind[s2] == GOAL:  # line 8
                V[s] = V[s] - alpha[ep] * V[s]
                break
            elif model.kind[s2] == UNSAFE:  # line 12
                V[s] = V[s] + alpha[ep] * (1.0 - V[s])
                break
            elif t >= max_steps:  # the cap: failure (paper's code) or bootstrap and stop
                target = 1.0 if timeout_fail else V[s2]
                V[s] = V[s] + alpha[ep] * (target - V[s])
                break
            else:  # line 16
                V[s] = V[s] + alpha[ep] * (V[s2] - V[s])
                s = s2
        trace.append(V[model.start])
    return V, trace


def monte_carlo(model, policy, episodes, max_steps, gen):
    """Outcome counts (goal, fail, timeout) and total steps of rollouts from I."""
    counts = [0, 0, 0]
    steps = 0
    for _ in range(episodes):
        s, t, outcome = model.start, 0, 2
        while t < max_steps:
            s = sample_next(model, s, policy[s], gen.random())
            t += 1
            if model.kind[s] != SAFE:
                outcome = 0 if model.kind[s] == GOAL else 1
                break
        counts[outcome] += 1
        steps += t
    return counts, steps
