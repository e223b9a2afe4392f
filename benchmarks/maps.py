"""Large random grid maps for the exact-solver benchmarks (fixed seed, reproducible).

A map is ``n x n`` cells: start S in the top-left corner, goal G in the bottom-right one, and
``round(density * n * n)`` hazards ``#`` placed uniformly among the other cells with
``numpy.random.default_rng(seed)``. A draw whose free cells do not connect S to G (4-neighbour
moves) is rejected and the same generator draws again, so the map always has a free path.

    python -m benchmarks.maps 128 --out /tmp/grid128.yaml   # write an experiment file
"""

from __future__ import annotations

import argparse
from collections import deque
from pathlib import Path

import numpy as np
import yaml

DENSITY = 0.12
SEED = 0


def _connected(free: np.ndarray) -> bool:
    """Whether the free cells (n, n) connect the top-left to the bottom-right corner."""
    n_rows, n_cols = free.shape
    seen = np.zeros_like(free)
    seen[0, 0] = True
    todo = deque([(0, 0)])
    while todo:
        r, c = todo.popleft()
        if (r, c) == (n_rows - 1, n_cols - 1):
            return True
        for r2, c2 in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= r2 < n_rows and 0 <= c2 < n_cols and free[r2, c2] and not seen[r2, c2]:
                seen[r2, c2] = True
                todo.append((r2, c2))
    return False


def hazard_layout(n: int, density: float = DENSITY, seed: int = SEED) -> str:
    """ASCII layout of an ``n x n`` map (rows joined by newlines); see the module docstring."""
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    rng = np.random.default_rng(seed)
    cells = np.arange(1, n * n - 1)  # every cell but S (0) and G (n * n - 1)
    n_hazards = int(round(density * n * n))
    for _ in range(1000):
        free = np.ones(n * n, dtype=bool)
        free[rng.choice(cells, size=n_hazards, replace=False)] = False
        if _connected(free.reshape(n, n)):
            break
    else:
        raise RuntimeError(f"no connected {n}x{n} map with density {density} in 1000 draws")
    grid = np.where(free, ".", "#").reshape(n, n)
    grid[0, 0], grid[-1, -1] = "S", "G"
    return "\n".join("".join(row) for row in grid)


def experiment(n: int, density: float = DENSITY, seed: int = SEED) -> dict:
    """A grid experiment (the paper's rewards and slip model) on the ``n x n`` map."""
    return {
        "name": f"random-{n}x{n}",
        "env": {"type": "grid", "layout": hazard_layout(n, density, seed) + "\n", "success_prob": 0.9},
        "rewards": {"step_cost": 1.0, "goal_reward": 5.0, "eta": [15.0, 50.0]},
        "train": {
            "algorithm": "q_learning",
            "episodes": 1000,
            "seeds": 1,
            "seed": 0,
            "schedule": {"type": "harmonic", "every": 100},
            "max_steps": 10 * n * n,
            "log_every": 100,
        },
    }


class _Dumper(yaml.SafeDumper):
    """Writes multi-line strings (the layout) as literal blocks, one map row per line."""


_Dumper.add_representer(
    str,
    lambda d, s: d.represent_scalar("tag:yaml.org,2002:str", s, style="|" if "\n" in s else None),
)


def write_experiment(path: Path, n: int, density: float = DENSITY, seed: int = SEED) -> Path:
    """Write the experiment YAML of the ``n x n`` map to ``path``."""
    path.write_text(yaml.dump(experiment(n, density, seed), Dumper=_Dumper, sort_keys=False))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, help="cells per side")
    ap.add_argument("--density", type=float, default=DENSITY)
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    write_experiment(args.out, args.n, args.density, args.seed)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
