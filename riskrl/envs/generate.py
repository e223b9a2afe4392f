"""Procedurally generated grid maps for benchmark suites: seeded, reproducible, solvable.

``random_layout(rows, cols, density, seed)`` draws a map of ``rows x cols`` cells inside a wall of
hazards (``#``): each inner cell is a hazard with probability ``density``, independently, except
the start ``S`` (top-left inner cell) and the goal ``G`` (bottom-right inner cell) and their
neighbours. A map without a hazard-free 4-connected path from S to G is redrawn from the next
draws of the same stream, up to ``MAX_TRIES`` times, so every map returned has a policy that
reaches the goal with positive probability under any slip (and a finite exact value at every
eta). The map is a function of (rows, cols, density, seed) alone: ``numpy.random.Generator``
over ``PCG64(seed)`` draws one uniform per cell in row-major order. Suites store the layouts they
use beside their optima, so a suite does not depend on this function staying the same.
"""

from __future__ import annotations

from collections import deque

import numpy as np

MAX_TRIES = 1000


def _connected(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> bool:
    """A 4-connected path of free cells from start to goal (breadth-first search)."""
    seen = np.zeros_like(free, dtype=bool)
    seen[start] = True
    todo = deque([start])
    while todo:
        r, c = todo.popleft()
        if (r, c) == goal:
            return True
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            rr, cc = r + dr, c + dc
            if free[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                todo.append((rr, cc))
    return False


def random_layout(rows: int, cols: int, density: float, seed: int) -> str:
    """A solvable ``rows x cols`` map (the wall included) as an ASCII layout (module docstring).

    rows, cols >= 4 (at least 2 x 2 inner cells); density in [0, 1).
    """
    if rows < 4 or cols < 4:
        raise ValueError(f"a generated map needs rows, cols >= 4 (the wall included), got {rows} x {cols}")
    if not 0.0 <= density < 1.0:
        raise ValueError(f"density must be in [0, 1), got {density}")
    rng = np.random.Generator(np.random.PCG64(seed))
    start, goal = (1, 1), (rows - 2, cols - 2)
    keep = np.zeros((rows, cols), dtype=bool)  # cells never made hazards: S, G, their neighbours
    for r, c in (start, goal):
        keep[max(r - 1, 1) : r + 2, max(c - 1, 1) : c + 2] = True
    inner = np.zeros((rows, cols), dtype=bool)
    inner[1:-1, 1:-1] = True
    for _ in range(MAX_TRIES):
        hazard = (rng.random((rows, cols)) < density) & inner & ~keep
        free = inner & ~hazard
        if _connected(free, start, goal):
            grid = np.where(free, ".", "#").astype("<U1")
            grid[start], grid[goal] = "S", "G"
            return "\n".join("".join(row) for row in grid)
    raise ValueError(
        f"no solvable {rows} x {cols} map at density {density} in {MAX_TRIES} draws (seed {seed}); lower it"
    )


__all__ = ["MAX_TRIES", "random_layout"]
