"""A cell policy with an arbitrary move per cell in the DP model of ``exact.continuous_dp``.

The DP model's policies (``continuous_dp.evaluate_dp``) take one of the world's A actions in each
cell, so each cell's step kernel is one of A. A heading-angle policy (``env.actions: {type:
continuous}``), and later one with a speed factor, moves each cell's centre by its own vector
(dx, dy): ``step * (cos theta, sin theta)`` at the angle the policy takes at the centre (times a
speed). This module evaluates such a policy in the same discretised model: the same cells
(``continuous_dp.build_dp_grid``), the same Gaussian step kernel (``continuous_dp.interval_masses``
of the centre plus the move, independent per axis, no truncation of the tails), the mass outside
the box a failure, a cell's kind its centre's (an obstacle cell a failure, a goal cell a goal),
and the start I stepping by its own move from the exact point I. Given the moves of a K-action
cell policy it computes the numbers ``evaluate_dp`` does (up to the rounding of a different
summation order, ~1e-15; ``tests/test_move_policy.py``).

Cost: the safe cells' masses are two (S, N) tables (S safe cells, N cells per axis; 28 MB at
N = 120), and one step of the forward propagation is one matrix product (N, S) @ (S, N), ~N^4
multiply-adds (~10 ms at N = 120), against the few (N, N) products of a K-action policy's step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from riskrl.envs.continuous import CELL_SAFE
from riskrl.exact.continuous_dp import DPGrid, interval_masses, propagate


@dataclass
class MoveKernel:
    """The step kernel of one cell policy with arbitrary moves.

    cells: (S,) flat indices ``i * N + j`` of the safe cells; mx, my: (S, N) masses of the next
    cell's x / y index from each safe cell's centre plus its move; out: (S,) P(end point outside
    the box) from each safe cell; sx, sy: (N,) the same from I plus I's move; s_out: from I.
    """

    cells: np.ndarray
    mx: np.ndarray
    my: np.ndarray
    out: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    s_out: float


def move_kernel(grid: DPGrid, moves: np.ndarray, start_move: np.ndarray) -> MoveKernel:
    """The kernel of the policy moving cell (i, j)'s centre by ``moves[i, j]`` ((N, N, 2) dx, dy
    before the noise) and I by ``start_move`` ((2,)); the masses as ``gaussian_kernel``'s."""
    n = grid.n
    moves = np.asarray(moves, dtype=np.float64)
    if moves.shape != (n, n, 2):
        raise ValueError(f"moves must be ({n}, {n}, 2), got {moves.shape}")
    sigma, start = grid.model.noise_std, grid.model.start
    cx, cy = grid.centres()
    cells = np.flatnonzero(grid.kind.ravel() == CELL_SAFE)
    i, j = np.divmod(cells, n)
    flat = moves.reshape(n * n, 2)[cells]
    mx = interval_masses(cx[i] + flat[:, 0], grid.edges_x, sigma)
    my = interval_masses(cy[j] + flat[:, 1], grid.edges_y, sigma)
    out = 1.0 - mx.sum(axis=1) * my.sum(axis=1)
    dx, dy = float(start_move[0]), float(start_move[1])
    sx = interval_masses(np.array([start[0] + dx]), grid.edges_x, sigma)[0]
    sy = interval_masses(np.array([start[1] + dy]), grid.edges_y, sigma)[0]
    return MoveKernel(cells, mx, my, out, sx, sy, float(1.0 - sx.sum() * sy.sum()))


def evaluate_moves(
    grid: DPGrid,
    moves: np.ndarray,
    start_move: np.ndarray,
    tol: float = 1e-12,
    max_steps: int = 1_000_000,
    horizon: int | None = None,
) -> dict[str, float]:
    """P_fail, P_goal and expected steps from I of the cell policy with ``moves`` ((N, N, 2))
    and I's ``start_move`` in the DP model: ``evaluate_dp``'s pass and keys (``p_fail_dp``,
    ``p_goal_dp``, ``steps_dp``, ``p_running_dp``; with ``horizon`` H also the ``*_dp_capped``
    values within H steps), the distribution over cells pushed forward until the probability
    still running is below ``tol`` (or ``max_steps`` steps)."""
    k = move_kernel(grid, moves, start_move)

    def push(d: np.ndarray, p_fail: float) -> tuple[np.ndarray, float]:
        ds = d.ravel()[k.cells]
        live = np.flatnonzero(ds)  # cells the mass has not reached add nothing (early steps)
        if live.size < ds.size:
            ds, mx, my, out = ds[live], k.mx[live], k.my[live], k.out[live]
        else:
            mx, my, out = k.mx, k.my, k.out
        p_fail += float(ds @ out)
        return (mx * ds[:, None]).T @ my, p_fail  # sum over cells c of d_c * outer(mx_c, my_c)

    return propagate(grid, np.outer(k.sx, k.sy), k.s_out, push, tol, max_steps, horizon)


__all__ = ["MoveKernel", "evaluate_moves", "move_kernel"]
