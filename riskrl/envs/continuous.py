"""Continuous world of Section III: the model as arrays and the noisy step (eqs. 17, 18).

The safe region is an open box; leaving it is a failure. Obstacles are closed rectangles
(unsafe), goals closed rectangles. The action set (``env.actions``) is one of:

- ``compass`` (the default): N, W, S, E (indices 0..3, as in the grid): N adds ``beta2`` to x2,
  W subtracts ``beta1`` from x1, S subtracts ``beta2`` from x2, E adds ``beta1`` to x1;
- ``headings`` with ``count`` K: heading k (theta_k = 2 pi k / K, 0 = east, counter-clockwise)
  adds ``(beta1 cos theta_k, beta2 sin theta_k)``;
- ``continuous``: any angle theta, wrapped to [-pi, pi) (:func:`wrap_angle`), adds ``(beta1 cos
  theta, beta2 sin theta)`` (:func:`move_angle`). Its model has no action table: ``headings`` and
  ``moves`` are (0, 2). With ``speed: true`` (``ContinuousModel.speed``) the action is (theta,
  v), a speed factor v scaling the step: ``v (beta1 cos theta, beta2 sin theta)``
  (:func:`move_heading`), v clipped to [0, 1] in the dynamics (:func:`clip_speed`: a learner or
  policy may output any number; the Gymnasium space says [0, 1]). At v = 1 the move is
  ``move_angle``'s bit for bit (1.0 * beta1 is beta1 exactly).
- ``headings`` with ``speeds`` S > 1 (the DP reference of a speed world): action k * S + s - 1
  moves ``(s / S) (beta1 cos theta_k, beta2 sin theta_k)``; S = 1 is the plain K headings.

Every step adds independent Gaussian noise ``N(0, noise_std^2)`` to both coordinates. The model
holds each action's unit move in ``headings`` (A, 2) and its displacement ``moves`` (A, 2) =
``step * headings``, which :func:`move` adds. The compass table is written out exactly (0 and
+-1, so its moves are exactly 0 and +-beta: the same numbers as the old N/W/S/E branches, bit
for bit), never computed from cos / sin (cos(pi / 2) is 6e-17, not 0): ``headings`` with K = 4
is the compass only up to that rounding (and a permutation: heading 0 is E).

A step's end point is classified with the grid's cell kinds, in this order: outside the open box
-> CELL_UNSAFE, inside a closed obstacle -> CELL_UNSAFE, inside a closed goal -> CELL_GOAL, else
CELL_SAFE. With ``collision: segment`` the straight segment of the step is tested against the
obstacles as well (Liang-Barsky clipping), so a step cannot jump across an obstacle's corner. The
box needs no segment test: it is convex and the step starts inside it, so the segment stays
inside exactly when the end point does.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from riskrl.base.config import ContinuousEnv
from riskrl.base.config_envs import ContinuousActions, HeadingActions
from riskrl.base.jit import jit
from riskrl.envs.grid import ACTIONS, CELL_GOAL, CELL_SAFE, CELL_UNSAFE, N_ACTIONS

__all__ = [
    "ACTIONS",
    "N_ACTIONS",
    "CELL_SAFE",
    "CELL_UNSAFE",
    "CELL_GOAL",
    "COMPASS_HEADINGS",
    "ContinuousModel",
    "action_labels",
    "build_continuous",
    "reference_env",
    "heading_table",
    "free_angle",
    "has_speed",
    "speed_levels",
    "clip_speed",
    "move_heading",
    "move_heading_many",
    "classify",
    "classify_many",
    "continuous_step",
    "angle_step",
    "move",
    "move_angle",
    "wrap_angle",
    "move_many",
    "wrap_angles",
    "segment_hits_rect",
]


class ContinuousModel(NamedTuple):
    """Model data of a continuous world.

    box:       (4,) float64 x_min, y_min, x_max, y_max of the open safe box.
    obstacles: (K, 4) float64 closed unsafe rectangles (K may be 0).
    goals:     (G, 4) float64 closed goal rectangles.
    start:     (2,) float64 the start point I.
    step:      (2,) float64 beta1, beta2.
    noise_std: float, sigma of n1 and n2.
    segment:   bool, test the step's segment against the obstacles (``collision: segment``).
    headings:  (A, 2) float64 unit move of each action (compass: exact 0 / +-1 entries).
    moves:     (A, 2) float64 displacement of each action before the noise, ``step * headings``.
    speed:     bool, a free angle with a speed factor (``env.actions: {type: continuous, speed:
               true}``): an action is (theta, v), stepped by :func:`move_heading`.
    """

    box: np.ndarray
    obstacles: np.ndarray
    goals: np.ndarray
    start: np.ndarray
    step: np.ndarray
    noise_std: float
    segment: bool
    headings: np.ndarray
    moves: np.ndarray
    speed: bool = False


# N, W, S, E written out: exact, not cos / sin of multiples of 90 degrees (see the docstring).
COMPASS_HEADINGS = ((0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 0.0))


def free_angle(model: ContinuousModel) -> bool:
    """A free heading angle (``env.actions: {type: continuous}``): the model has no table of
    discrete moves, and a step takes an angle (``move_angle``)."""
    return model.moves.shape[0] == 0


def has_speed(model: ContinuousModel) -> bool:
    """A free angle with a speed factor: an action is (theta, v) (``move_heading``)."""
    return bool(model.speed)


def speed_levels(speeds: int) -> list[float]:
    """The S speed factors of a finite speed set: s / S for s = 1, ..., S (S = 1: [1.0])."""
    return [s / speeds for s in range(1, speeds + 1)]


def heading_table(count: int, speeds: int = 1) -> np.ndarray:
    """(count * speeds, 2) moves before the step: row k * speeds + s - 1 is v_s (cos theta_k,
    sin theta_k), theta_k = 2 pi k / count, v_s = s / speeds (speeds 1: the unit vectors)."""
    # math.cos / math.sin (the C library's), not NumPy's SIMD loops, which may differ by an ulp
    # between machines: a heading world's moves are the same numbers wherever it runs.
    thetas = [2.0 * math.pi * k / count for k in range(count)]
    levels = speed_levels(speeds)  # [1.0] for one speed: v * cos is cos exactly
    rows = [(v * math.cos(t), v * math.sin(t)) for t in thetas for v in levels]
    return np.array(rows, dtype=np.float64).reshape(count * speeds, 2)


def action_labels(env: ContinuousEnv) -> tuple[str, ...]:
    """How tables and figures name the actions: N, W, S, E, or each heading's angle in degrees
    (``0deg``, ``22.5deg``, ...)."""
    if isinstance(env.actions, HeadingActions):
        k, n_speeds = env.actions.count, env.actions.speeds
        if n_speeds == 1:
            return tuple(f"{360.0 * i / k:g}deg" for i in range(k))
        levels = speed_levels(n_speeds)
        return tuple(f"{360.0 * i / k:g}deg@{v:g}" for i in range(k) for v in levels)  # 90deg@0.5
    return ACTIONS


def reference_env(env: ContinuousEnv) -> ContinuousEnv:
    """The world the DP reference solves: a free angle's over its ``reference_headings`` K
    evenly spaced headings (the same dynamics at those angles), with a speed factor over K
    headings x ``reference_speeds`` S speeds 1/S, ..., 1; any finite action set's itself."""
    if isinstance(env.actions, ContinuousActions):
        acts = env.actions
        speeds = acts.reference_speeds if acts.speed else 1
        heads = HeadingActions(type="headings", count=acts.reference_headings, speeds=speeds)
        return env.model_copy(update={"actions": heads})
    return env


def build_continuous(env: ContinuousEnv) -> ContinuousModel:
    """Model arrays of a validated continuous-world config."""
    step = np.asarray(env.step, dtype=np.float64)
    if isinstance(env.actions, HeadingActions):
        headings = heading_table(env.actions.count, env.actions.speeds)
    elif isinstance(env.actions, ContinuousActions):
        headings = np.zeros((0, 2))  # a free angle: no table (move_angle)
    else:
        headings = np.array(COMPASS_HEADINGS, dtype=np.float64)
    return ContinuousModel(
        np.asarray(env.box, dtype=np.float64),
        np.asarray(env.obstacles, dtype=np.float64).reshape(-1, 4),
        np.asarray(env.goals, dtype=np.float64).reshape(-1, 4),
        np.asarray(env.start, dtype=np.float64),
        step,
        float(env.noise_std),
        env.collision == "segment",
        headings,
        np.ascontiguousarray(step[None, :] * headings),
        isinstance(env.actions, ContinuousActions) and env.actions.speed,
    )


@jit
def _in_rect(rects, k, x, y):
    """Whether (x, y) lies in the closed rectangle rects[k] (indexed, no row view: speed)."""
    # No chained comparisons (a <= x <= b) on array elements: Numba compiles them ~30x slower.
    return (rects[k, 0] <= x) & (x <= rects[k, 2]) & (rects[k, 1] <= y) & (y <= rects[k, 3])


@jit
def segment_hits_rect(x0, y0, x1, y1, rects, k):
    """Whether the segment (x0, y0)-(x1, y1) meets the closed rectangle rects[k] (Liang-Barsky)."""
    t_lo = 0.0
    t_hi = 1.0
    for d in range(2):
        p = x0 if d == 0 else y0
        dp = (x1 - x0) if d == 0 else (y1 - y0)
        lo = rects[k, d]
        hi = rects[k, d + 2]
        if dp == 0.0:
            if p < lo or p > hi:
                return False
        else:
            ta = (lo - p) / dp
            tb = (hi - p) / dp
            if ta > tb:
                ta, tb = tb, ta
            t_lo = max(t_lo, ta)
            t_hi = min(t_hi, tb)
            if t_lo > t_hi:
                return False
    return True


@jit
def classify(box, obstacles, goals, segment, x, y, x2, y2):
    """Kind of the step (x, y) -> (x2, y2): CELL_UNSAFE, CELL_GOAL or CELL_SAFE (see the module docstring).

    Takes the model's arrays, not the NamedTuple: reading an array attribute of a NamedTuple
    inside a called function costs a reference-count round trip (~20 ns) per call in Numba.
    """
    if not ((box[0] < x2) & (x2 < box[2]) & (box[1] < y2) & (y2 < box[3])):
        return CELL_UNSAFE
    for k in range(obstacles.shape[0]):
        # The end point test also guards the segment test against rounding at t = 1.
        if _in_rect(obstacles, k, x2, y2):
            return CELL_UNSAFE
        if segment and segment_hits_rect(x, y, x2, y2, obstacles, k):
            return CELL_UNSAFE
    for k in range(goals.shape[0]):
        if _in_rect(goals, k, x2, y2):
            return CELL_GOAL
    return CELL_SAFE


@jit
def move(moves, noise_std, x, y, action, n1, n2):
    """End point of action from (x, y) with standard-normal draws n1, n2 (eqs. 17, 18).

    moves: (A, 2) the model's displacement per action (``ContinuousModel.moves``). The noise
    added is ``noise_std * n1`` and ``noise_std * n2``. For the compass the displacement is
    exactly 0 or +-beta, so this is ``x + dx + noise_std * n1`` with the same dx as ever.
    """
    return x + moves[action, 0] + noise_std * n1, y + moves[action, 1] + noise_std * n2


@jit
def continuous_step(model, x, y, action, n1, n2):
    """One step with standard-normal draws n1, n2: returns (x2, y2, kind).

    Convenience form for tests and callers outside hot loops; kernels hoist the model's arrays
    and call :func:`move` and :func:`classify` directly.
    """
    x2, y2 = move(model.moves, model.noise_std, x, y, action, n1, n2)
    return x2, y2, classify(model.box, model.obstacles, model.goals, model.segment, x, y, x2, y2)


@jit
def wrap_angle(theta):
    """theta wrapped to [-pi, pi) (theta itself when it lies there already)."""
    if -math.pi <= theta < math.pi:
        return theta
    return theta - 2.0 * math.pi * math.floor((theta + math.pi) / (2.0 * math.pi))


@jit
def move_angle(step, noise_std, x, y, theta, n1, n2):
    """End point of heading angle theta (radians, 0 = east, counter-clockwise) from (x, y) with
    standard-normal draws n1, n2: ``x + beta1 cos theta + noise_std * n1``, likewise for y with
    ``beta2 sin theta`` (``{type: continuous}`` actions; step: (2,) beta1, beta2). The angle is
    wrapped to [-pi, pi) first (:func:`wrap_angle`)."""
    t = wrap_angle(theta)
    return x + step[0] * math.cos(t) + noise_std * n1, y + step[1] * math.sin(t) + noise_std * n2


@jit
def clip_speed(v):
    """A speed factor clipped to [0, 1] (the dynamics' rule; NaN stays NaN: callers refuse it)."""
    if v < 0.0:
        return 0.0
    if v > 1.0:
        return 1.0
    return v


@jit
def move_heading(step, noise_std, x, y, theta, v, n1, n2):
    """End point of heading theta at speed factor v (clipped to [0, 1], :func:`clip_speed`):
    ``x + v beta1 cos theta + noise_std * n1``, likewise for y (``{type: continuous, speed:
    true}``). At v = 1 bit for bit :func:`move_angle` (1.0 * beta1 is beta1)."""
    t = wrap_angle(theta)
    s = clip_speed(v)
    return x + s * step[0] * math.cos(t) + noise_std * n1, y + s * step[1] * math.sin(t) + noise_std * n2


@jit
def move_heading_many(step, noise_std, x, y, thetas, speeds, n1, n2):
    """``move_heading`` of every element: (n,) arrays in, the (n,) end points out."""
    x2 = np.empty(x.shape[0])
    y2 = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        x2[i], y2[i] = move_heading(step, noise_std, x[i], y[i], thetas[i], speeds[i], n1[i], n2[i])
    return x2, y2


@jit
def angle_step(model, x, y, theta, n1, n2):
    """``continuous_step`` for a heading angle theta: returns (x2, y2, kind) (tests, slow paths)."""
    x2, y2 = move_angle(model.step, model.noise_std, x, y, theta, n1, n2)
    return x2, y2, classify(model.box, model.obstacles, model.goals, model.segment, x, y, x2, y2)


@jit
def move_many(moves, noise_std, x, y, actions, n1, n2):
    """``move`` of every element: (n,) arrays in, the (n,) end points out (the same function,
    element by element, so the result is bit for bit ``move``'s)."""
    x2 = np.empty(x.shape[0])
    y2 = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        x2[i], y2[i] = move(moves, noise_std, x[i], y[i], actions[i], n1[i], n2[i])
    return x2, y2


@jit
def classify_many(box, obstacles, goals, segment, x, y, x2, y2):
    """``classify`` of every step (x[i], y[i]) -> (x2[i], y2[i]): (n,) int64 kinds."""
    kinds = np.empty(x.shape[0], dtype=np.int64)
    for i in range(x.shape[0]):
        kinds[i] = classify(box, obstacles, goals, segment, x[i], y[i], x2[i], y2[i])
    return kinds


@jit
def wrap_angles(thetas):
    """``wrap_angle`` of every element of a float64 array (any shape): the angles in [-pi, pi)."""
    flat = thetas.ravel()
    out = np.empty(flat.shape[0])
    for i in range(flat.shape[0]):
        out[i] = wrap_angle(flat[i])
    return out.reshape(thetas.shape)
