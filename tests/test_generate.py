"""envs.generate: seeded maps that are solvable, as dense as asked, and valid experiments."""

from __future__ import annotations

import numpy as np
import pytest

from riskrl.base.config import GridEnv
from riskrl.envs.generate import random_layout
from riskrl.envs.grid import build_grid
from riskrl.exact.breakpoints import grid_vertex, optimal_policy


def _reachable(rows: list[str]) -> np.ndarray:
    """Cells 4-connected to S through non-hazard cells, by repeated dilation (not a BFS)."""
    free = np.array([[ch != "#" for ch in row] for row in rows])
    reach = np.array([[ch == "S" for ch in row] for row in rows])
    while True:
        grown = reach.copy()
        grown[1:] |= reach[:-1]
        grown[:-1] |= reach[1:]
        grown[:, 1:] |= reach[:, :-1]
        grown[:, :-1] |= reach[:, 1:]
        grown &= free
        if (grown == reach).all():
            return reach
        reach = grown


def test_same_arguments_same_map_and_every_map_is_walled_and_solvable():
    assert random_layout(12, 15, 0.3, seed=7) == random_layout(12, 15, 0.3, seed=7)
    assert random_layout(12, 15, 0.3, seed=7) != random_layout(12, 15, 0.3, seed=8)
    for seed in range(40):  # 40 maps at a density where many draws have no path
        rows = random_layout(10, 13, 0.4, seed=seed).splitlines()
        assert len(rows) == 10 and {len(r) for r in rows} == {13}
        assert set(rows[0] + rows[-1] + "".join(r[0] + r[-1] for r in rows)) == {"#"}
        assert rows[1][1] == "S" and rows[-2][-2] == "G"
        g = [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch == "G"]
        assert _reachable(rows)[g[0]], f"seed {seed}: G not reachable"


def test_density_is_the_hazard_fraction_of_the_cells_it_may_fill():
    """64 x 64 maps (3,828 fillable cells each), density 0.2, seeds 0..9: the hazard fraction of
    the fillable cells (inner cells but S, G and their neighbours) is 0.2 within 0.01 (binomial
    SE over the 10 maps 0.002; a redraw for connectivity removes little at 0.2)."""
    fractions = []
    for seed in range(10):
        rows = random_layout(64, 64, 0.2, seed=seed).splitlines()
        inner = np.array([list(r[1:-1]) for r in rows[1:-1]])
        fillable = np.ones(inner.shape, bool)
        fillable[:2, :2] = fillable[-2:, -2:] = False
        fractions.append((inner[fillable] == "#").mean())
    assert abs(np.mean(fractions) - 0.2) < 0.01


def test_a_generated_map_is_an_experiment_with_exact_values():
    env = GridEnv(type="grid", layout=random_layout(16, 16, 0.25, seed=3), success_prob=0.8)
    model, _ = build_grid(env)
    risky, _ = optimal_policy(model, 1.0, 20.0, 0.0)
    safe, _ = optimal_policy(model, 1.0, 20.0, 1000.0)
    lo, hi = grid_vertex(model, safe, 1.0, 20.0), grid_vertex(model, risky, 1.0, 20.0)
    # eta 0 may crash at once (the paper's effect); the safest policy reaches the goal.
    assert 0.0 <= lo.p_fail <= hi.p_fail and lo.p_fail < 1.0 and lo.p_goal > 0.0


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="rows, cols >= 4"):
        random_layout(3, 10, 0.1, seed=0)
    with pytest.raises(ValueError, match="density"):
        random_layout(10, 10, 1.0, seed=0)
    with pytest.raises(ValueError, match="no solvable"):
        random_layout(30, 30, 0.95, seed=0)
