"""Linear features for the continuous world: tile coding and polynomials (Section III-B).

Both kinds go through one sparse interface, so one SARSA / TD(0) kernel serves both: for a state
``s = (x, y)``, :func:`active_features` writes the ``n_active`` indices of the non-zero features
and their values into one row of preallocated buffers. The action-value is
``q(s, a) = sum_k w[a, idx[k]] * val[k]`` for weights
``w`` of shape (A, F) (one block of F features per action: the paper's 4 x 100 tile vector or
4 x 4 polynomial vector), the state value ``v(s) = sum_k v[idx[k]] * val[k]``.

Tile coding (Sutton & Barto, Section 9.5.4): ``tilings`` grids of tiles ``width`` wide over
``[low, high]``, each with ``ceil((high - low) / width) + 1`` tiles per dimension so that every
offset tiling covers the range (the paper's code: one tiling of width 0.1 over [0, 0.7]^2 ->
8 x 8 tiles). Tiling ``t`` is displaced by ``(t * (1, 3) mod T) / T`` tile widths (the book's
asymmetric offsets; tiling 0 is not displaced). A point outside ``[low, high]`` falls in the
edge tile. Tile boundaries are decided by ``floor((x - low + offset) / width)`` in float64, so
a point exactly on a boundary goes where that division rounds. Step sizes are divided by the
number of tilings (``alpha_scale``).

Polynomial: ``[1, x1, x2, x1 * x2]`` per action (eq. 19); ``alpha_scale`` 1.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from riskrl.algorithms.common import argmax_first
from riskrl.base.config import Features
from riskrl.base.jit import jit, jit_inline

TILE = 0
POLY = 1
# Displacement vector of offset tilings, in units of width / tilings (S&B 9.5.4).
TILE_DISPLACEMENT = (1, 3)


class FeatureSpec(NamedTuple):
    """Feature map data: scalars only, so kernels read it without reference counting.

    kind:        TILE or POLY.
    low_x, low_y:       lower corner of the tiled range.
    width_x, width_y:   tile width per dimension.
    n_x, n_y:           tiles per dimension per tiling.
    tilings:     number of offset tilings T.
    n_active:    non-zero features per state (T for tiles, 4 for polynomials).
    n_features:  F, features per action (T * n_x * n_y for tiles, 4 for polynomials).
    alpha_scale: multiplies every step size (1 / T for tiles, 1 for polynomials).
    """

    kind: int
    low_x: float
    low_y: float
    width_x: float
    width_y: float
    n_x: int
    n_y: int
    tilings: int
    n_active: int
    n_features: int
    alpha_scale: float


def tiles_per_dim(low: float, high: float, width: float) -> int:
    return int(math.ceil((high - low) / width)) + 1


def build_features(cfg: Features) -> FeatureSpec:
    """Feature map of a validated ``features:`` config."""
    if cfg.type == "poly":
        return FeatureSpec(POLY, 0.0, 0.0, 1.0, 1.0, 1, 1, 1, 4, 4, 1.0)
    n_x = tiles_per_dim(cfg.low[0], cfg.high[0], cfg.width[0])
    n_y = tiles_per_dim(cfg.low[1], cfg.high[1], cfg.width[1])
    t = cfg.tilings
    return FeatureSpec(
        TILE,
        float(cfg.low[0]),
        float(cfg.low[1]),
        float(cfg.width[0]),
        float(cfg.width[1]),
        n_x,
        n_y,
        t,
        t,
        t * n_x * n_y,
        1.0 / t,
    )


def tile_offsets(spec: FeatureSpec) -> np.ndarray:
    """(T, 2) displacement of each tiling (added to the point before binning), absolute units."""
    m = np.arange(spec.tilings)[:, None] * np.asarray(TILE_DISPLACEMENT)[None, :]
    return (m % spec.tilings) / spec.tilings * np.array([spec.width_x, spec.width_y])[None, :]


@jit
def tile_fraction(m, n_tilings):
    """``(m mod T) / T`` for m >= 0, the modulo by subtraction (here m < 3T): a 64-bit integer
    ``%`` costs ~40 cycles, more than the rest of a feature lookup."""
    while m >= n_tilings:
        m -= n_tilings
    return m / n_tilings


@jit
def active_index(spec, k, x, y):
    """Index of the k-th active feature of (x, y), 0 <= k < spec.n_active.

    Scalars in, scalar out: kernels call it in their innermost loop, and Numba calls that pass
    arrays cost reference counting (tens of ns per step on this machine).
    """
    if spec.kind == POLY:
        return k
    # Tiling k is displaced by ((k * (1, 3)) mod T) / T tile widths (S&B 9.5.4).
    off_x = tile_fraction(k * TILE_DISPLACEMENT[0], spec.tilings) * spec.width_x
    off_y = tile_fraction(k * TILE_DISPLACEMENT[1], spec.tilings) * spec.width_y
    i = int(math.floor((x - spec.low_x + off_x) / spec.width_x))
    j = int(math.floor((y - spec.low_y + off_y) / spec.width_y))
    i = min(max(i, 0), spec.n_x - 1)
    j = min(max(j, 0), spec.n_y - 1)
    return (k * spec.n_x + i) * spec.n_y + j


@jit
def active_value(spec, k, x, y):
    """Value of the k-th active feature of (x, y): 1 for tiles, [1, x, y, x*y][k] for poly."""
    if spec.kind == TILE or k == 0:
        return 1.0
    if k == 1:
        return x
    if k == 2:
        return y
    return x * y


@jit_inline
def active_features(spec, x, y, idx, val, row):
    """Write the indices and values of the active features of (x, y) into idx[row], val[row].

    idx: (B, n_active) int64, val: (B, n_active) float64 buffers (B >= 1 rows; kernels keep
    two, for S_t and S_{t+1}, and index them by row instead of making views). Inlined into
    the kernels (``jit_inline``), as are ``action_value`` and ``action_values``:
    they take arrays, and a call would cost reference counting in every step.
    """
    for k in range(spec.n_active):
        idx[row, k] = active_index(spec, k, x, y)
        val[row, k] = active_value(spec, k, x, y)


@jit_inline
def action_value(w, a, idx, val, row, n_active):
    """q(s, a) = sum_k w[a, idx[row, k]] * val[row, k] for weights w (A, F)."""
    total = 0.0
    for k in range(n_active):
        total += w[a, idx[row, k]] * val[row, k]
    return total


@jit_inline
def action_values(w, idx, val, row, n_active, out):
    """q(s, a) for every action into out (A,), for weights w (A, F)."""
    for a in range(w.shape[0]):
        out[a] = action_value(w, a, idx, val, row, n_active)


@jit
def tile_policy_table(spec, w):
    """Greedy action of weights w (A, F) per tile, (F,) int64, when there is one tiling; else (0,).

    With one tiling q(s, b) = w[b, tile(s)] exactly, so a fixed greedy policy is this table (the
    same argmax, ties to the lowest index): TD(0) and MC compute it once per run, not every step.
    """
    n = w.shape[1] if spec.kind == TILE and spec.n_active == 1 else 0
    table = np.zeros(n, dtype=np.int64)
    for f in range(n):
        best = 0
        for b in range(1, w.shape[0]):
            if w[b, f] > w[best, f]:
                best = b
        table[f] = best
    return table


@jit
def _greedy_lattice(spec, w, xs, ys, actions, q):
    idx = np.empty((1, spec.n_active), dtype=np.int64)
    val = np.empty((1, spec.n_active))
    values = np.empty(w.shape[0])
    for j in range(ys.shape[0]):
        for i in range(xs.shape[0]):
            active_features(spec, xs[i], ys[j], idx, val, 0)
            action_values(w, idx, val, 0, spec.n_active, values)
            for a in range(w.shape[0]):
                q[j, i, a] = values[a]
            actions[j, i] = argmax_first(values)


def features_dense(spec: FeatureSpec, x: float, y: float) -> np.ndarray:
    """The state feature vector x(s), shape (F,) (for tests and inspection)."""
    idx = np.empty((1, spec.n_active), dtype=np.int64)
    val = np.empty((1, spec.n_active))
    active_features(spec, float(x), float(y), idx, val, 0)
    out = np.zeros(spec.n_features)
    np.add.at(out, idx[0], val[0])
    return out


def greedy_action(spec: FeatureSpec, weights: np.ndarray, x: float, y: float) -> int:
    """argmax_a q(s, a) at one point (ties to the lowest index, N W S E order)."""
    return int(greedy_lattice(spec, weights, np.array([x]), np.array([y]))[0][0, 0])


def greedy_lattice(
    spec: FeatureSpec, weights: np.ndarray, xs: np.ndarray, ys: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy actions (ny, nx) int64 and q values (ny, nx, A) on the lattice xs x ys.

    Entry [j, i] is the point (xs[i], ys[j]) (image convention: rows follow y). weights: (A, F).
    """
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    if weights.ndim != 2 or weights.shape[1] != spec.n_features:
        raise ValueError(f"weights must be (A, {spec.n_features}), got {weights.shape}")
    xs = np.ascontiguousarray(xs, dtype=np.float64).ravel()
    ys = np.ascontiguousarray(ys, dtype=np.float64).ravel()
    actions = np.empty((ys.size, xs.size), dtype=np.int64)
    q = np.empty((ys.size, xs.size, weights.shape[0]))
    _greedy_lattice(spec, weights, xs, ys, actions, q)
    return actions, q
