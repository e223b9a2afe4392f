"""A finite world whose failure is a rare event with a closed form, for tests/test_importance.py
and benchmarks/importance.py.

Gambler's ruin: states 0 (the cliff, unsafe), 1 .. n - 1 (safe), n (the goal). Action a moves up
with probability ``up[a]``, else down. From i with up probability u (r = (1 - u) / u) the
uncapped P_fail is (r^i - r^n) / (1 - r^n): r = 1/9, i = 5, n = 10 gives 1.69e-5.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from riskrl.envs.finite import FiniteModel, finite_model

UP = (0.9, 0.7)  # action 0 "careful", action 1 "reckless"


def ruin_arrays(n: int = 10, start: int = 5, up=UP) -> dict:
    states = n + 1
    next_state = np.zeros((states, len(up), 2), dtype=np.int64)
    prob = np.zeros((states, len(up), 2))
    for s in range(states):
        for a, u in enumerate(up):
            next_state[s, a] = [min(s + 1, n), max(s - 1, 0)]
            prob[s, a] = [u, 1.0 - u]
    kind = np.zeros(states, dtype=np.int64)
    kind[0], kind[n] = 1, 2
    return {"next_state": next_state, "prob": prob, "kind": kind, "start": start}


def ruin_model(n: int = 10, start: int = 5, up=UP) -> FiniteModel:
    a = ruin_arrays(n, start, up)
    return finite_model(a["next_state"], a["prob"], a["kind"], a["start"])


def ruin_p_fail(n: int = 10, start: int = 5, u: float = UP[0]) -> float:
    """The uncapped P_fail of the policy that always takes up probability u (closed form)."""
    r = (1.0 - u) / u
    return (r**start - r**n) / (1.0 - r**n)


def write_experiment(path: Path, n: int = 10, start: int = 5, max_steps: int = 100, up=UP) -> Path:
    """An experiment file (env.type finite, inline arrays) of the ruin world."""
    a = ruin_arrays(n, start, up)
    exp = {
        "name": "rare-ruin",
        "env": {
            "type": "finite",
            "arrays": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in a.items()},
        },
        "rewards": {"step_cost": 1.0, "goal_reward": 10.0, "eta": [10.0]},
        "train": {
            "algorithm": "q_learning",
            "episodes": 1000,
            "seeds": 1,
            "schedule": {"type": "harmonic", "every": 100},
        },
        "risk": {"episodes": 1000, "mc_episodes": 1000, "max_steps": max_steps},
    }
    path.write_text(yaml.safe_dump(exp))
    return path


def write_corridor(path: Path, noise_std: float, goal_x: float = 0.85) -> Path:
    """A continuous corridor: box [0, 1] x [0, 0.3], start (0.05, 0.15), goal x >= ``goal_x``, no
    obstacle, one tile, steps of 0.1; the policy "always East" (``corridor_weights``) fails by
    leaving the box sideways, rarely for small ``noise_std`` (0.02: 1.35e-2; 0.012: ~2e-5)."""
    exp = {
        "name": "rare-corridor",
        "env": {
            "type": "continuous", "box": [0.0, 0.0, 1.0, 0.3], "obstacles": [],
            "goals": [[goal_x, 0.0, 1.0, 0.3]], "start": [0.05, 0.15], "step": [0.1, 0.1],
            "noise_std": noise_std, "collision": "endpoint",
        },
        "features": {
            "type": "tile", "low": [0.0, 0.0], "high": [1.0, 0.3], "width": [1.0, 0.3], "tilings": 1,
        },
        "rewards": {"step_cost": 1.0, "goal_reward": 5.0, "eta": [10]},
        "train": {
            "algorithm": "sarsa", "episodes": 100, "seeds": 1, "schedule": {"type": "harmonic", "every": 100},
        },
        "risk": {"episodes": 100, "max_steps": 100, "mc_episodes": 100},
    }  # fmt: skip
    path.write_text(yaml.safe_dump(exp))
    return path


def corridor_weights(n_features: int) -> np.ndarray:
    """(4, F) weights whose greedy action is East (index 3) everywhere."""
    w = np.zeros((4, n_features))
    w[3] = 1.0
    return w
