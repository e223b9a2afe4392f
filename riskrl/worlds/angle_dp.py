"""``riskrl evaluate --method dp`` of heading-angle policies (``env.actions: {type: continuous}``):
the policy in the DP model, and the free angle's DP optimum beside it.

The policy's values: its move at every cell centre of the DP reference's grid (the world's
``dp_reference`` resolution, ``continuous_dp.DEFAULT_RESOLUTION`` cells per axis: the grid the
free angle's reference over ``reference_headings`` K headings solves on), asked of the policy in
one batched call, and its move at I, evaluated by ``exact.move_policy.evaluate_moves`` (the same
Gaussian discretisation as a compass or K-heading policy's ``evaluate_dp``): the same
``*_dp`` / ``*_dp_uncapped`` columns as ``worlds.continuous_eval.dp_values``. A lattice CSV is
sampled at the cell centres (each centre takes the angle of the lattice cell it lies in).

The reference, at the policy's eta (a file's ``eta`` column, or ``--eta`` for a callable; none
without one): value iteration over the K headings at the policy's eta on the same grid, its
greedy policy's values in the DP model within the cap and uncapped (``p_fail_dp_optimal``,
``travel_return_dp_optimal``, ``lagrangian_dp_optimal`` and the same ``_uncapped``; its start
heading ``optimal_start_action``, K ``optimal_headings``), and the policy's own Lagrangian
``lagrangian_dp`` / ``lagrangian_dp_uncapped`` (J = travel return - eta * P_fail). The optimum
is uncapped (value iteration's objective, gamma = 1): ``lagrangian_dp_optimal_uncapped`` is the
largest J any cell policy over the K headings reaches in the DP model (a free angle may do
slightly better: the K-heading optimum's discretisation of the angle), and the capped values of
that same policy are beside it for a like-for-like comparison with the Monte Carlo columns.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from riskrl.envs.continuous import action_labels, reference_env
from riskrl.exact.continuous_dp import DEFAULT_RESOLUTION, evaluate_dp
from riskrl.exact.move_policy import evaluate_moves
from riskrl.worlds.base import Progress
from riskrl.worlds.continuous_eval import DP_MAX_STEPS, dp_columns

OPTIMAL = "_optimal"  # the tag of the optimum's columns (before the horizon suffix)


def heading_moves(step: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(n, 2) moves (beta1 cos theta, beta2 sin theta) of (n,) angles in [-pi, pi) (as
    ``envs.continuous.move_angle``, before the noise)."""
    return np.column_stack([step[0] * np.cos(angles), step[1] * np.sin(angles)])


def move_dp_values(
    world,
    moves_at: Callable[[np.ndarray], np.ndarray],
    eta: float,
    progress: Progress,
    resolution: int = DEFAULT_RESOLUTION,
) -> dict[str, object]:
    """evaluation.csv's DP columns of the policy whose moves at (n, 2) states are
    ``moves_at(states)`` ((n, 2) dx, dy before the noise), and at a finite ``eta`` its
    Lagrangian and the DP optimum's columns (module docstring)."""
    ref = world.dp_reference(resolution)
    n, cap = ref.grid.n, world.exp.risk.max_steps
    progress(f"evaluate: the heading-angle policy in the DP model ({n} x {n} cells)")
    cx, cy = ref.grid.centres()
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    moves = np.asarray(moves_at(np.column_stack([gx.ravel(), gy.ravel()])), dtype=np.float64)
    start = np.asarray(moves_at(world.model.start[None, :].copy()), dtype=np.float64)[0]
    steps = max(DP_MAX_STEPS, cap)
    values = evaluate_moves(ref.grid, moves.reshape(n, n, 2), start, max_steps=steps, horizon=cap)
    row: dict[str, object] = dp_columns(world, values) | {"resolution": n}
    if not math.isfinite(eta):
        progress("evaluate: no eta (a file's eta column or --eta): no DP optimum to compare with")
        return row
    rw = world.exp.rewards
    k = ref.kernel.mx.shape[0]
    progress(f"evaluate: the DP optimum over {k} headings at eta {eta:g} ({n} x {n} cells)")
    sol = ref.solve(rw.step_cost, rw.goal_reward, float(eta))
    best = dp_columns(world, evaluate_dp(ref.grid, ref.kernel, sol, max_steps=steps, horizon=cap), OPTIMAL)
    for suffix in ("", "_uncapped"):
        row[f"lagrangian_dp{suffix}"] = row[f"travel_return_dp{suffix}"] - eta * row[f"p_fail_dp{suffix}"]
    for suffix in ("", "_uncapped"):
        for name in ("p_fail", "travel_return"):
            row[f"{name}_dp{OPTIMAL}{suffix}"] = best[f"{name}_dp{OPTIMAL}{suffix}"]
        tail = f"{OPTIMAL}{suffix}"
        row[f"lagrangian_dp{tail}"] = best[f"travel_return_dp{tail}"] - eta * best[f"p_fail_dp{tail}"]
    names = action_labels(reference_env(world.exp.env))
    return row | {"optimal_start_action": names[sol.start_action], "optimal_headings": k}


__all__ = ["heading_moves", "move_dp_values"]
