"""Any finite MDP as arrays: the model every tabular kernel and exact solver reads.

A ``FiniteModel`` is the grid's ``GridModel`` with a start *distribution*: ``start_states``
(n,) with probabilities ``start_prob`` (n,) and their cumulative sum ``start_cdf`` (last 1).
``start`` is the first start state (the one a single-start model starts from; where one state
must stand for the start, e.g. a figure's label, it is this one). A model with one start state
draws no random number for it, so a grid converted by ``as_finite`` gives the grid kernels'
results draw for draw.

Arrays: ``next_state`` (S, A, K) int64, ``prob`` (S, A, K) float64 (each (s, a) row sums to 1),
``cdf`` its cumulative sum (last entry of each row exactly 1), ``kind`` (S,) int64 with the cell
codes of ``envs.grid`` (0 safe, 1 unsafe, 2 goal). Unsafe and goal states are terminal: what
their rows say is never used. Rewards are the experiment's: -lambda per step, +R^G on entering
a goal, -eta on entering an unsafe state.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.core import types

from riskrl.base.jit import overload_inline
from riskrl.envs.grid import (
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    N_ACTIONS,
    GridModel,
    grid_step,
    kernel_model,
    slip_cdf,
)

KINDS = (CELL_SAFE, CELL_UNSAFE, CELL_GOAL)
# Tolerance of a row of probabilities summing to 1 (and of a start distribution).
PROB_TOL = 1e-9


class FiniteModel(NamedTuple):
    """Model arrays of a finite MDP (see the module docstring)."""

    next_state: np.ndarray
    cdf: np.ndarray
    prob: np.ndarray
    kind: np.ndarray
    start: int
    start_states: np.ndarray
    start_prob: np.ndarray
    start_cdf: np.ndarray


def cumulative(prob: np.ndarray) -> np.ndarray:
    """The cdf of probability rows along the last axis, its last entry exactly 1 (a draw
    u in [0, 1) always finds a successor)."""
    cdf = np.cumsum(prob, axis=-1)
    cdf[..., -1] = 1.0
    return cdf


def finite_model(
    next_state: np.ndarray, prob: np.ndarray, kind: np.ndarray, start: int | np.ndarray
) -> FiniteModel:
    """A ``FiniteModel`` from arrays; ``start``: a state index or an (S,) start distribution.

    ValueError (one line, naming the array) for shapes, indices or probabilities that do not fit.
    """
    next_state = np.ascontiguousarray(next_state)
    prob = np.ascontiguousarray(prob, dtype=np.float64)
    kind = np.ascontiguousarray(kind)
    if next_state.ndim != 3:
        raise ValueError(f"next_state: must have shape (S, A, K), got {next_state.shape}")
    if not np.issubdtype(next_state.dtype, np.integer):
        raise ValueError(f"next_state: must hold integers, got {next_state.dtype}")
    next_state = next_state.astype(np.int64)
    n_states = next_state.shape[0]
    if n_states == 0 or next_state.shape[1] == 0 or next_state.shape[2] == 0:
        raise ValueError(f"next_state: every dimension must be >= 1, got {next_state.shape}")
    if prob.shape != next_state.shape:
        raise ValueError(f"prob: shape {prob.shape} differs from next_state's {next_state.shape}")
    if kind.shape != (n_states,) or not np.issubdtype(kind.dtype, np.integer):
        raise ValueError(f"kind: must be ({n_states},) integers, got {kind.shape} {kind.dtype}")
    kind = kind.astype(np.int64)
    bad = ~np.isin(kind, KINDS)
    if bad.any():
        s = int(np.flatnonzero(bad)[0])
        raise ValueError(f"kind[{s}]: {int(kind[s])} is not 0 (safe), 1 (unsafe) or 2 (goal)")
    if next_state.min() < 0 or next_state.max() >= n_states:
        s, a, k = np.argwhere((next_state < 0) | (next_state >= n_states))[0]
        bad_state = int(next_state[s, a, k])
        raise ValueError(f"next_state[{s}, {a}, {k}]: {bad_state} is not a state (0..{n_states - 1})")
    if not np.all(np.isfinite(prob)) or prob.min() < 0:
        s, a, k = np.argwhere(~(prob >= 0) | ~np.isfinite(prob))[0]
        raise ValueError(f"prob[{s}, {a}, {k}]: {float(prob[s, a, k])!r} is not a probability")
    sums = prob.sum(axis=2)
    safe = kind == CELL_SAFE
    off = safe[:, None] & (np.abs(sums - 1.0) > PROB_TOL)
    if off.any():
        s, a = np.argwhere(off)[0]
        raise ValueError(f"prob[{s}, {a}]: sums to {float(sums[s, a])!r}, not 1")
    if not safe.any():
        raise ValueError("kind: no safe state")
    if not (kind == CELL_GOAL).any():
        raise ValueError("kind: no goal state (2)")
    states, probs = _start_distribution(start, n_states)
    if (kind[states] != CELL_SAFE).any():
        s = int(states[kind[states] != CELL_SAFE][0])
        raise ValueError(f"start: state {s} is terminal (kind {int(kind[s])}); starts must be safe")
    # Terminal rows are never read; give them well-formed cdf rows all the same.
    return FiniteModel(
        next_state, cumulative(prob), prob, kind, int(states[0]), states, probs, cumulative(probs)
    )


def _start_distribution(start: int | np.ndarray, n_states: int) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(start)
    if arr.ndim == 0:
        if not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"start: a state index or an ({n_states},) distribution, got {start!r}")
        s = int(arr)
        if not 0 <= s < n_states:
            raise ValueError(f"start: {s} is not a state (0..{n_states - 1})")
        return np.array([s], dtype=np.int64), np.array([1.0])
    if arr.shape != (n_states,):
        raise ValueError(f"start: a state index or an ({n_states},) distribution, got shape {arr.shape}")
    dist = arr.astype(np.float64)
    if not np.all(np.isfinite(dist)) or dist.min() < 0 or abs(dist.sum() - 1.0) > PROB_TOL:
        raise ValueError("start: a distribution must be >= 0 and sum to 1")
    states = np.flatnonzero(dist > 0).astype(np.int64)
    return states, dist[states]


def as_finite(model: GridModel | FiniteModel) -> FiniteModel:
    """A grid's model as a ``FiniteModel`` (one start state); a ``FiniteModel`` unchanged."""
    if isinstance(model, FiniteModel):
        return model
    return FiniteModel(
        model.next_state, model.cdf, model.prob, model.kind, int(model.start),
        np.array([model.start], dtype=np.int64), np.array([1.0]), np.array([1.0]),
    )  # fmt: skip


def start_probs(model: GridModel | FiniteModel) -> tuple[np.ndarray, np.ndarray]:
    """(states, probabilities) of the start distribution (one state with probability 1 for a
    grid)."""
    m = as_finite(model)
    return m.start_states, m.start_prob


def start_value(model: GridModel | FiniteModel, values: np.ndarray) -> float:
    """The expectation of per-state ``values`` (S,) over the start distribution; for one start
    state exactly ``values[start]``."""
    states, probs = start_probs(model)
    if states.size == 1:
        return float(values[states[0]])
    return float(probs @ values[states])


def start_vector(model: GridModel | FiniteModel) -> np.ndarray:
    """(S,) the start distribution as a dense vector."""
    states, probs = start_probs(model)
    out = np.zeros(model.kind.shape[0])
    out[states] = probs
    return out


# --------------------------------------------------------------------------------------------
# What the tabular kernels call: one kernel body, compiled per model type. The kernels bind the
# arrays (``next_state``, ``cdf``, ``kind``; ``start_arrays``) before their parallel loop and
# pass the model itself only as a type tag: for a grid's ``GridModel`` the helpers below
# become the constants its kernels were written for (4 actions, one start, three successors
# written out) and never touch the tuple; for a ``FiniteModel`` they read the counts from the
# arrays. (Reading arrays out of the model inside a prange loop costs a reference count per
# access: 2x on a grid's TD(0), measured.)


def _is_finite(t) -> bool:
    return isinstance(t, types.BaseNamedTuple) and getattr(t, "instance_class", None) is FiniteModel


def kernel_form(model: GridModel | FiniteModel) -> GridModel | FiniteModel:
    """The model as the kernels take it: a grid's ``kernel_model``; a ``FiniteModel`` with its
    cdf made the one row (K,) that every (s, a) shares, where they all share one (a racetrack's
    single slip probability), so the successor draw does not load a row per step."""
    if not isinstance(model, FiniteModel):
        return kernel_model(model)
    if model.cdf.ndim == 3:
        live = model.cdf[model.kind == CELL_SAFE]  # terminal rows are never read
        row = live[0, 0]
        if np.array_equal(live, np.broadcast_to(row, live.shape)):
            return model._replace(cdf=np.ascontiguousarray(row))
    return model


def start_arrays(model):
    """(states, cdf, probabilities) of the start distribution (a grid: its one start, 1)."""
    m = as_finite(model)
    return m.start_states, m.start_cdf, m.start_prob


@overload_inline(start_arrays)
def _start_arrays(model):
    if _is_finite(model):
        return lambda model: (model.start_states, model.start_cdf, model.start_prob)
    return lambda model: (np.full(1, model.start, dtype=np.int64), np.ones(1), np.ones(1))


def n_actions(model, next_state) -> int:
    """The number of actions (the constant 4 for a grid)."""
    return int(next_state.shape[1])


@overload_inline(n_actions)
def _n_actions(model, next_state):
    if _is_finite(model):
        return lambda model, next_state: next_state.shape[1]
    return lambda model, next_state: N_ACTIONS


def n_starts(model, starts) -> int:
    """The number of start states (the constant 1 for a grid)."""
    return int(starts.size)


@overload_inline(n_starts)
def _n_starts(model, starts):
    if _is_finite(model):
        return lambda model, starts: starts.size
    return lambda model, starts: 1


def start_from(model, starts, start_cdf, u: float) -> int:
    """The start state for a uniform draw ``u`` in [0, 1): the first with u < start_cdf."""
    i = int(np.searchsorted(start_cdf, u, side="right"))
    return int(starts[min(i, starts.size - 1)])


@overload_inline(start_from)
def _start_from(model, starts, start_cdf, u):
    def impl(model, starts, start_cdf, u):
        last = start_cdf.size - 1
        i = 0
        while i < last and u >= start_cdf[i]:
            i += 1
        return starts[i]

    return impl


def model_step(model, next_state, cdf, s: int, a: int, u: float) -> int:
    """Successor of (s, a) for a uniform draw ``u`` in [0, 1): the first k with u < cdf[k]
    (the grid's ``grid_step``, written out for its three successors)."""
    if not isinstance(model, FiniteModel):
        return int(grid_step(next_state, cdf, s, a, u))
    row = cdf if cdf.ndim == 1 else cdf[s, a]
    k = min(int(np.searchsorted(row[:-1], u, side="right")), row.size - 1)
    return int(next_state[s, a, k])


@overload_inline(model_step)
def _model_step(model, next_state, cdf, s, a, u):
    if _is_finite(model):

        def impl(model, next_state, cdf, s, a, u):
            last = next_state.shape[2] - 1
            k = 0
            while k < last and u >= slip_cdf(cdf, s, a, k):
                k += 1
            return next_state[s, a, k]

        return impl
    return lambda model, next_state, cdf, s, a, u: grid_step(next_state, cdf, s, a, u)


def start_mean(model, starts, start_prob, v: np.ndarray, start: int) -> float:
    """``v`` (S,) at the start: its mean over the start distribution (``v[start]`` for one)."""
    if starts.size == 1:
        return float(v[start])
    return float(start_prob @ v[starts])


@overload_inline(start_mean)
def _start_mean(model, starts, start_prob, v, start):
    if _is_finite(model):

        def impl(model, starts, start_prob, v, start):
            if starts.size == 1:
                return v[start]
            acc = 0.0
            for i in range(starts.size):
                acc += start_prob[i] * v[starts[i]]
            return acc

        return impl
    return lambda model, starts, start_prob, v, start: v[start]


__all__ = [
    "CELL_GOAL",
    "CELL_SAFE",
    "CELL_UNSAFE",
    "FiniteModel",
    "as_finite",
    "cumulative",
    "finite_model",
    "kernel_form",
    "model_step",
    "n_actions",
    "n_starts",
    "start_arrays",
    "start_from",
    "start_mean",
    "start_probs",
    "start_value",
    "start_vector",
]
