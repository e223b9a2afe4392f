from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from riskrl.base.config import Experiment, load_experiment, validate

ROOT = Path(__file__).resolve().parents[1]
PAPER_GRID = ROOT / "experiments" / "paper-grid.yaml"

# A three-row corridor: from S, E reaches '.', then G; every slip hits an unsafe cell.
CORRIDOR = "#####\n#S.G#\n#####"


def grid_raw(layout: str = CORRIDOR, **train) -> dict:
    return {
        "name": "tiny",
        "env": {"type": "grid", "layout": layout, "success_prob": 0.9},
        "rewards": {"step_cost": 1.0, "goal_reward": 5.0, "eta": [10.0]},
        "train": {
            "algorithm": "q_learning",
            "episodes": 200,
            "seeds": 2,
            "seed": 3,
            "schedule": {"type": "harmonic", "every": 20},
            "max_steps": 50,
            "log_every": 20,
            **train,
        },
        "risk": {"episodes": 200, "max_steps": 20, "timeout": "fail", "mc_episodes": 500, "log_every": 20},
    }


@pytest.fixture
def paper_grid() -> Experiment:
    return load_experiment(PAPER_GRID)


@pytest.fixture
def corridor() -> Experiment:
    return validate(grid_raw(), "corridor")


@pytest.fixture
def write_yaml(tmp_path):
    def write(raw: dict, name: str = "exp.yaml") -> Path:
        path = tmp_path / name
        path.write_text(yaml.safe_dump(raw, sort_keys=False))
        return path

    return write
