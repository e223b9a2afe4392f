"""The exact step function eta -> optimal policy of Problem 2 (eq. 8) on [0, eta_max].

Method: the upper envelope of lines (equivalently, the concave hull of the vertices). Every
deterministic stationary policy pi has, from the start I, a travel return ``J(pi)`` and a
failure probability ``p(pi)``; its Lagrangian value ``J - eta * p`` is a line in eta. The
optimal value ``V*(eta) = max_pi (J - eta * p)`` is therefore convex and piecewise linear, and
the optimal policy (from I) changes exactly at its kinks. Equivalently the optimal (p, J) pairs
are the vertices of the concave hull of the achievable (P_fail, travel return) set, which the
occupancy LP (``exact.lp``) traces between them by randomising.

We trace the envelope by recursive intersection (an exact "Eisner-Severance" / hull search):
given vertices v1 optimal at eta_lo and v2 optimal at eta_hi with different lines, their lines
cross at ``eta_c = (J1 - J2) / (p1 - p2)``. Value iteration at eta_c either finds a policy whose
line lies above that crossing point (a new vertex: recurse on both sides) or not (eta_c is a
breakpoint). Breakpoints are intersections of exactly evaluated lines, so they are exact up to
the accuracy of the policy evaluation (~1e-10), far inside the required 1e-6; no bisection.

Ties. At a breakpoint two policies are optimal; value iteration's greedy step uses one tie rule
everywhere: among actions within ``tie_tol`` of the best Q, take the lowest index (N, W, S, E).
Which of the tied policies comes back does not matter: a policy whose line merely touches the
envelope at eta_c is not above it, and the vertex test only accepts lines strictly above (by
``hull_tol``). Each vertex's (p, J) comes from an exact absorbing-chain solve, never from the
converged values.

The search is generic: ``trace_breakpoints`` takes a solver ``eta -> policy`` and an evaluator
``policy -> PointValue``, so the discretised continuous model (``exact.continuous_dp``) reuses it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from riskrl.envs.grid import GridModel


@dataclass
class Vertex:
    """A deterministic policy's exact values from the start; ``policy``: (S,) actions."""

    p_fail: float
    p_goal: float
    steps: float
    travel_return: float
    policy: np.ndarray

    def value(self, eta: float) -> float:
        """Lagrangian value J - eta * P_fail (eq. 8)."""
        return self.travel_return - eta * self.p_fail


@dataclass
class StepFunction:
    """eta -> optimal policy on [0, eta_max]: interval k is [eta_low[k], eta_high[k]].

    vertices[k] is optimal on interval k; p_fail decreases and travel return decreases with k.
    """

    eta_low: np.ndarray
    eta_high: np.ndarray
    vertices: list[Vertex]

    @property
    def breakpoints(self) -> np.ndarray:
        return self.eta_low[1:]

    def interval(self, eta: float) -> int:
        """Index of the interval containing eta (at a breakpoint: the one above it)."""
        return int(np.searchsorted(self.eta_low, eta, side="right") - 1)

    def best_meeting(self, delta: float) -> int | None:
        """Interval of the best deterministic eta-policy with P_fail <= delta (None if none)."""
        ok = [k for k, v in enumerate(self.vertices) if v.p_fail <= delta]
        return ok[0] if ok else None


def greedy(q: np.ndarray, tie_tol: float = 1e-9) -> np.ndarray:
    """(S,) greedy actions of Q (S, A): the lowest-index action within tie_tol of the max."""
    best = q.max(axis=1, keepdims=True)
    close = q >= best - tie_tol * np.maximum(1.0, np.abs(best))
    return np.argmax(close, axis=1)


def trace_breakpoints(
    solve: Callable[[float], np.ndarray],
    evaluate: Callable[[np.ndarray], Vertex],
    eta_max: float,
    hull_tol: float = 1e-9,
    max_vertices: int = 10_000,
) -> StepFunction:
    """Trace the convex envelope V*(eta) on [0, eta_max] (see the module docstring).

    solve: eta -> optimal deterministic policy. evaluate: policy -> its exact Vertex from I.
    hull_tol: relative margin by which a new line must beat the crossing point to count.
    """
    if not eta_max > 0:
        raise ValueError(f"eta_max must be > 0, got {eta_max}")
    lo, hi = evaluate(solve(0.0)), evaluate(solve(float(eta_max)))
    found: list[tuple[float, Vertex]] = []  # (breakpoint, vertex above it)
    count = [2]

    def same(a: Vertex, b: Vertex) -> bool:
        scale = max(1.0, abs(a.travel_return), abs(b.travel_return))
        return abs(a.p_fail - b.p_fail) <= 1e-12 and abs(a.travel_return - b.travel_return) <= 1e-9 * scale

    def recurse(v1: Vertex, v2: Vertex) -> None:
        # v1 optimal left of v2; a different optimal line has strictly smaller P_fail.
        if same(v1, v2) or v1.p_fail - v2.p_fail <= 1e-12:
            return
        eta_c = (v1.travel_return - v2.travel_return) / (v1.p_fail - v2.p_fail)
        v3 = evaluate(solve(eta_c))
        line = v1.value(eta_c)
        if v3.value(eta_c) > line + hull_tol * max(1.0, abs(line)) and not (same(v3, v1) or same(v3, v2)):
            count[0] += 1
            if count[0] > max_vertices:
                raise RuntimeError(f"more than {max_vertices} optimal policies; check the model")
            recurse(v1, v3)
            recurse(v3, v2)
        else:
            found.append((min(max(eta_c, 0.0), float(eta_max)), v2))

    recurse(lo, hi)
    found.sort(key=lambda t: t[0])
    lows = [0.0] + [b for b, _ in found]
    verts = [lo] + [v for _, v in found]
    highs = lows[1:] + [float(eta_max)]
    return StepFunction(np.array(lows), np.array(highs), verts)


def grid_vertex(model: GridModel, policy: np.ndarray, step_cost: float, goal_reward: float) -> Vertex:
    """Exact values of a deterministic grid policy from the start (absorbing-chain solve)."""
    from riskrl.exact.grid import evaluate_policy

    ev = evaluate_policy(model, policy)
    s = model.start
    return Vertex(
        float(ev.p_fail[s]),
        float(ev.p_goal[s]),
        float(ev.steps[s]),
        float(ev.travel_return(step_cost, goal_reward)[s]),
        np.asarray(policy).copy(),
    )


def optimal_policy(
    model: GridModel, step_cost: float, goal_reward: float, eta: float, tie_tol: float = 1e-9
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal deterministic policy (S,) of Problem 2 at eta and Q (S, A) of value iteration.

    lambda > 0: value iteration's greedy policy (``greedy`` tie rule). lambda = 0: value
    iteration's greedy policy can be improper (free cycles tie with progress), so the policy
    comes from the occupancy LP over surely terminating policies (``lp.solve_lagrangian``); the
    returned Q is then value iteration's, which may include parking values.
    """
    from riskrl.exact.grid import value_iteration

    q, _ = value_iteration(model, step_cost, goal_reward, eta)
    policy = greedy(q, tie_tol)
    if step_cost == 0.0:
        from riskrl.exact.lp import solve_lagrangian

        policy = solve_lagrangian(model, step_cost, goal_reward, eta, policy)
    return policy, q


def grid_breakpoints(
    model: GridModel, step_cost: float, goal_reward: float, eta_max: float, tie_tol: float = 1e-9
) -> StepFunction:
    """Exact eta -> optimal policy step function of a grid model on [0, eta_max].

    lambda = 0: optimal among surely terminating policies (``optimal_policy``).
    """

    def solve(eta: float) -> np.ndarray:
        return optimal_policy(model, step_cost, goal_reward, eta, tie_tol)[0]

    return trace_breakpoints(solve, lambda pol: grid_vertex(model, pol, step_cost, goal_reward), eta_max)
