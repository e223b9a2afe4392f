"""Grid world of Section II: the model as arrays, shared by the kernels and the exact solver.

States are cells indexed ``row * n_cols + col``. Actions are N, W, S, E (indices 0..3). The
intended move succeeds with probability ``success_prob``; otherwise the agent slips to one of the
two diagonal neighbours beside the intended direction, each with ``(1 - success_prob) / 2``
(eq. 3: N -> NW or NE). A move off the map edge is clamped to the map. Unsafe (``#``) and goal
(``G``) cells are terminal.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from riskrl.base.config import GridEnv
from riskrl.base.jit import jit_inline, overload_inline

ACTIONS = ("N", "W", "S", "E")
N_ACTIONS = 4
# Successors of each (s, a): the intended cell and the two slips of eq. 3. The kernels are
# compiled for these two counts (``kernel_model``).
N_SUCCESSORS = 3
# Cell kinds (the continuous world classifies its points with the same codes). Not the episode
# outcomes (algorithms.common.OUTCOME_*), which number GOAL differently.
CELL_SAFE = 0
CELL_UNSAFE = 1
CELL_GOAL = 2

_MOVES = {"N": (-1, 0), "W": (0, -1), "S": (1, 0), "E": (0, 1)}
# The two diagonal neighbours beside each intended direction.
_SLIPS = {
    "N": ((-1, -1), (-1, 1)),
    "W": ((-1, -1), (1, -1)),
    "S": ((1, -1), (1, 1)),
    "E": ((-1, 1), (1, 1)),
}


class GridModel(NamedTuple):
    """Model data of a grid world.

    next_state: (S, A, K) int64, the K possible successors of (s, a).
    cdf:        (S, A, K) float64, cumulative probabilities of those successors (last = 1);
                in a ``kernel_model`` possibly the one row (K,) that every (s, a) shares.
    prob:       (S, A, K) float64, their probabilities.
    kind:       (S,) int64, CELL_SAFE / CELL_UNSAFE / CELL_GOAL.
    start:      int, the start state I.
    """

    next_state: np.ndarray
    cdf: np.ndarray
    prob: np.ndarray
    kind: np.ndarray
    start: int


class GridShape(NamedTuple):
    n_rows: int
    n_cols: int


def build_grid(env: GridEnv) -> tuple[GridModel, GridShape]:
    """Model arrays of a validated grid config.

    Vectorised over cells (a 2000 x 2000 map: ~2 s, measured; the per-cell loop it replaced,
    kept as ``tests/naive.py::build_grid``, took 75-95 s) and bit-identical to that loop.
    """
    rows = env.rows
    n_rows, n_cols = len(rows), len(rows[0])
    cells = np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8)
    kind = np.full(cells.shape, CELL_SAFE, dtype=np.int64)
    kind[cells == ord("#")] = CELL_UNSAFE
    kind[cells == ord("G")] = CELL_GOAL
    starts = np.flatnonzero(cells == ord("S"))
    start = int(starts[-1]) if len(starts) else -1
    if env.start is not None:
        start = env.start[0] * n_cols + env.start[1]

    p = env.success_prob
    probs = np.array([p, (1.0 - p) / 2.0, (1.0 - p) / 2.0])
    next_state = np.empty((n_rows, n_cols, N_ACTIONS, 3), dtype=np.int64)
    r = np.arange(n_rows, dtype=np.int64)[:, None]
    c = np.arange(n_cols, dtype=np.int64)[None, :]
    for a, name in enumerate(ACTIONS):
        for k, (dr, dc) in enumerate((_MOVES[name], *_SLIPS[name])):
            r2 = np.clip(r + dr, 0, n_rows - 1)
            c2 = np.clip(c + dc, 0, n_cols - 1)
            next_state[:, :, a, k] = r2 * n_cols + c2
    next_state = next_state.reshape(n_rows * n_cols, N_ACTIONS, 3)
    prob = np.broadcast_to(probs, next_state.shape).copy()
    # Every (s, a) has the same row: its cumulative sum once (the same sequential additions
    # as summing each (s, a)'s row).
    cdf_row = np.cumsum(probs)
    cdf_row[-1] = 1.0  # guard against rounding: the last outcome catches every u < 1
    cdf = np.broadcast_to(cdf_row, next_state.shape).copy()
    return GridModel(next_state, cdf, prob, kind, int(start)), GridShape(n_rows, n_cols)


def transition_matrix(model: GridModel) -> np.ndarray:
    """Dense P[s, a, s'] (terminal rows included as given by the layout's moves)."""
    n_states, n_actions, n_out = model.next_state.shape
    P = np.zeros((n_states, n_actions, n_states))
    for k in range(n_out):
        np.add.at(
            P,
            (np.arange(n_states)[:, None], np.arange(n_actions)[None, :], model.next_state[:, :, k]),
            model.prob[:, :, k],
        )
    return P


def kernel_model(model: GridModel) -> GridModel:
    """The model in the form the grid kernels are compiled for.

    * N_ACTIONS actions and N_SUCCESSORS successors per (s, a): fewer successors are padded
      with copies of the last one behind cdf 1, which no draw in [0, 1) reaches, so sampling
      is unchanged; other action counts or more successors are refused. Fixed counts let the
      kernels write the argmax and the successor walk out (a length known only at run time
      cost ~10% and ~25% of a Q-learning step, measured).
    * If every (s, a) has the same slip probabilities (every grid built from a config: one
      ``success_prob``), ``cdf`` becomes that one row (N_SUCCESSORS,), and the kernels compile
      a variant whose successor draw does not wait for loading (s, a)'s row (~30% of a TD(0)
      step, measured). Any other model keeps its (S, A, N_SUCCESSORS) table.
    """
    n_states, n_actions, n_succ = model.next_state.shape
    if n_actions != N_ACTIONS or n_succ > N_SUCCESSORS:
        raise ValueError(
            f"grid kernels take {N_ACTIONS} actions and at most {N_SUCCESSORS} successors per "
            f"(s, a); the model has {n_actions} and {n_succ}"
        )
    if model.cdf.ndim == 1:  # already a kernel model
        return model
    if n_succ < N_SUCCESSORS:
        pad = [(0, 0), (0, 0), (0, N_SUCCESSORS - n_succ)]
        model = model._replace(
            next_state=np.pad(model.next_state, pad, mode="edge"),
            cdf=np.pad(model.cdf, pad, constant_values=1.0),
            prob=np.pad(model.prob, pad),
        )
    row = model.cdf[0, 0]
    if np.array_equal(model.cdf, np.broadcast_to(row, model.cdf.shape)):
        model = model._replace(cdf=np.ascontiguousarray(row))
    return model


def slip_cdf(cdf, s, a, k):
    """``cdf[s, a, k]`` of a (S, A, K) table, ``cdf[k]`` of one row shared by every (s, a)."""
    return cdf[k] if cdf.ndim == 1 else cdf[s, a, k]


@overload_inline(slip_cdf)
def _slip_cdf(cdf, s, a, k):
    if cdf.ndim == 1:  # decided at compile time: one kernel variant per cdf shape
        return lambda cdf, s, a, k: cdf[k]
    return lambda cdf, s, a, k: cdf[s, a, k]


@jit_inline
def grid_step(next_state, cdf, s, a, u):
    """Successor of (s, a) for a uniform draw ``u`` in [0, 1): the first k with u < cdf[k].

    For a ``kernel_model``: N_SUCCESSORS = 3, written out (the last successor is taken for
    any u >= the second cdf value, whatever the stored last one); cdf (S, A, 3) or (3,).
    """
    if u < slip_cdf(cdf, s, a, 0):
        return next_state[s, a, 0]
    if u < slip_cdf(cdf, s, a, 1):
        return next_state[s, a, 1]
    return next_state[s, a, 2]
