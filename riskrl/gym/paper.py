"""The paper's two worlds as config mappings, so the registered ids work from an installed
package (``experiments/`` is not installed). ``tests/test_gym.py`` checks that they equal the
env, rewards and risk sections of ``experiments/paper-grid.yaml`` and
``experiments/paper-continuous.yaml``."""

from __future__ import annotations

PAPER_GRID = {
    "name": "paper-grid",
    "env": {
        "type": "grid",
        "layout": "########\n#.S....#\n#.##...#\n#.##...#\n#.##...#\n#.##...#\n#.G....#\n########",
        "success_prob": 0.9,
    },
    "rewards": {"step_cost": 1.0, "goal_reward": 5.0, "eta": [15, 50]},
    "risk": {"max_steps": 100},
}

PAPER_CONTINUOUS = {
    "name": "paper-continuous",
    "env": {
        "type": "continuous",
        "box": [0.1, 0.1, 0.7, 0.7],
        "obstacles": [[0.2, 0.2, 0.4, 0.6]],
        "goals": [[0.2, 0.1, 0.3, 0.2]],
        "start": [0.25, 0.65],
        "step": [0.1, 0.1],
        "noise_std": 0.0223606797749979,
        "collision": "endpoint",
    },
    "rewards": {"step_cost": 1.0, "goal_reward": 5.0, "eta": [15, 70]},
    "risk": {"max_steps": 100},
}
