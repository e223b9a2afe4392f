"""Problem 1 exactly, whatever the map's size: the occupancy-measure LP (``exact.lp``, HiGHS) or,
on large maps with lambda > 0, Lagrangian duality on the exact envelope (``exact.lagrange``).

``solve_constrained`` and ``min_p_fail`` take ``method="lp" | "duality" | "auto"`` (auto: the LP up
to ``lp.LP_MAX_STATES`` safe states). This module sits above both so that neither imports the
other (``exact.grid`` < ``exact.lp`` < ``exact.breakpoints`` < ``exact.lagrange`` < here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from riskrl.envs.grid import GridModel
from riskrl.exact import lagrange
from riskrl.exact.grid import value_iteration
from riskrl.exact.lp import (
    LP_MAX_STATES,
    ConstrainedSolution,
    OccupancyLP,
    _check,
    _constrained_lp,
    _linprog,
    _policy,
    occupancy_lp,
)

__all__ = [
    "LP_MAX_STATES",
    "ConstrainedSolution",
    "MixtureOptimum",
    "min_p_fail",
    "mixture_optimum",
    "occupancy_lp",
    "solve_constrained",
]


def _method(lp: OccupancyLP, step_cost: float, method: str) -> str:
    if method not in ("auto", "lp", "duality"):
        raise ValueError(f"method must be 'auto', 'lp' or 'duality', got {method!r}")
    if method == "auto":
        big = lp.model is not None and lp.safe.size > LP_MAX_STATES
        method = "duality" if big and step_cost > 0.0 else "lp"
    if method == "duality" and (lp.model is None or not step_cost > 0.0):
        raise ValueError("method='duality' needs lp.model and step_cost > 0")
    return method


def min_p_fail(
    lp: OccupancyLP, step_cost: float, goal_reward: float, method: str = "auto"
) -> tuple[float, np.ndarray]:
    """Smallest P_fail of a surely terminating policy, and among those the best-return measure x.

    method: "lp" (two HiGHS solves), "duality" (``exact.lagrange.safest``: lexicographic policy
    iteration) or "auto" (``LP_MAX_STATES``).
    """
    if _method(lp, step_cost, method) == "duality":
        return lagrange.safest(lp, step_cost, goal_reward)
    res = _linprog(lp.p_fail, lp)
    _check(res, "minimising P_fail")
    best = float(res.fun)
    c = step_cost - goal_reward * lp.p_goal
    tol = 1e-12 * max(1.0, abs(best))
    res2 = _linprog(c, lp, lp.p_fail[None, :], np.array([best + tol]))
    _check(res2, "best return at the smallest P_fail")
    return best, res2.x


def solve_constrained(
    model: GridModel,
    step_cost: float,
    goal_reward: float,
    delta: float,
    fallback: np.ndarray | None = None,
    lp: OccupancyLP | None = None,
    method: str = "auto",
) -> ConstrainedSolution:
    """Exact optimum of Problem 1 (max travel return s.t. P_fail <= delta) over randomised policies.

    step_cost: lambda >= 0; goal_reward: R^G. fallback: (S,) actions given to states the optimal
    policy never visits (they do not change any value from I); default: the greedy action of
    value iteration at ``eta = eta_dual`` (with method "duality", of the exact Q there).
    Terminal rows get their fallback action (never used). Values are those of the optimum;
    ``exact.grid.evaluate_policy(model, sol.policy)`` reproduces them (tests check it).
    method: "lp" (HiGHS), "duality" (``exact.lagrange``: the same optimum from Problem 2's
    solutions, for large maps with lambda > 0) or "auto" (``LP_MAX_STATES``); both give the
    optimal value, P_fail and eta_dual, and a policy that randomises in at most one state
    (where several optima exist, possibly a different one).
    """
    lp = lp or occupancy_lp(model)
    method = _method(lp, step_cost, method)
    found = None  # (x, eta_dual) when delta is feasible
    if method == "duality":
        dual = lagrange.constrained(lp, step_cost, goal_reward, float(delta))
        if dual is not None:
            x, eta_dual, actions = dual
            found = x, eta_dual
            fallback = actions if fallback is None else fallback
        elif delta >= lagrange.safest(lp, step_cost, goal_reward)[0]:
            method = "lp"  # feasible, but the walk left the dual line (a guard, never seen)
    if method == "lp":
        found = _constrained_lp(lp, step_cost, goal_reward, float(delta))
    feasible = found is not None
    if found is not None:
        x, eta_dual = found
        best_p = np.nan
    else:
        best_p, x = min_p_fail(lp, step_cost, goal_reward, method)
        eta_dual = np.nan
    if fallback is None:
        q, _ = value_iteration(model, step_cost, goal_reward, 0.0 if np.isnan(eta_dual) else eta_dual)
        fallback = np.argmax(q, axis=1)
    pi, mixed = _policy(x, lp, np.asarray(fallback))
    steps = float(np.sum(x))
    p_goal = float(lp.p_goal @ x)
    return ConstrainedSolution(
        delta=float(delta),
        feasible=bool(feasible),
        travel_return=-step_cost * steps + goal_reward * p_goal,
        p_fail=float(lp.p_fail @ x),
        p_goal=p_goal,
        steps=steps,
        eta_dual=eta_dual,
        policy=pi,
        randomized_states=mixed,
        min_p_fail=float(best_p),
    )


@dataclass(frozen=True)
class MixtureOptimum:
    """The best mixture of given deterministic policies meeting Delta (``mixture_optimum``)."""

    delta: float
    feasible: bool
    travel_return: float  # NaN when infeasible
    p_fail: float  # NaN when infeasible
    eta: float  # the slope of the hull there: the mixture's Lagrange multiplier (NaN: infeasible)
    min_p_fail: float


def mixture_optimum(p_fail: np.ndarray, travel_return: np.ndarray, delta: float) -> MixtureOptimum:
    """max E[J] s.t. E[P_fail] <= delta over mixtures (one policy drawn per episode) of policies
    with the given values: the upper concave hull of the points (P_fail, J), read at
    min(delta, P_fail of the best J). Where the points are the optimal policies of every eta (the
    vertices of the exact step function) this is Problem 1's optimum, the LP's (tested).
    """
    p, j = np.asarray(p_fail, dtype=float), np.asarray(travel_return, dtype=float)
    keep = np.isfinite(p) & np.isfinite(j)
    p, j = p[keep], j[keep]
    best_p = float(p.min()) if p.size else np.nan
    if not p.size or delta < best_p:
        return MixtureOptimum(float(delta), False, np.nan, np.nan, np.nan, best_p)
    order = np.lexsort((-j, p))  # by P_fail, the best J first among equal P_fail
    hull: list[tuple[float, float]] = []
    for x, y in zip(p[order], j[order], strict=True):
        if hull and x == hull[-1][0]:
            continue
        while len(hull) >= 2:  # upper hull: drop the last point while it lies below the chord
            (x1, y1), (x2, y2) = hull[-2], hull[-1]
            if (y2 - y1) * (x - x1) <= (y - y1) * (x2 - x1):
                hull.pop()
            else:
                break
        hull.append((float(x), float(y)))
    top = max(range(len(hull)), key=lambda k: hull[k][1])  # the hull rises up to its best J
    hull = hull[: top + 1]
    if delta >= hull[-1][0]:
        return MixtureOptimum(float(delta), True, hull[-1][1], hull[-1][0], 0.0, best_p)
    for (x1, y1), (x2, y2) in zip(hull, hull[1:], strict=False):
        if x1 <= delta < x2:
            slope = (y2 - y1) / (x2 - x1)
            return MixtureOptimum(float(delta), True, y1 + slope * (delta - x1), float(delta), slope, best_p)
    raise AssertionError("unreachable: delta lies within the hull's P_fail range")
