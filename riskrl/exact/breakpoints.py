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
from typing import TYPE_CHECKING

import numpy as np

from riskrl.envs.grid import SAFE, GridModel

if TYPE_CHECKING:
    from riskrl.exact.grid import PolicyEval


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


def same_line(a: Vertex, b: Vertex) -> bool:
    """Whether two vertices have the same (P_fail, travel return) up to rounding."""
    scale = max(1.0, abs(a.travel_return), abs(b.travel_return))
    return abs(a.p_fail - b.p_fail) <= 1e-12 and abs(a.travel_return - b.travel_return) <= 1e-9 * scale


def crossing(v1: Vertex, v2: Vertex) -> float:
    """eta where the lines J - eta * P_fail of v1 and v2 cross (v1 the riskier)."""
    return (v1.travel_return - v2.travel_return) / (v1.p_fail - v2.p_fail)


def above(v3: Vertex, v1: Vertex, v2: Vertex, eta_c: float, hull_tol: float = 1e-9) -> bool:
    """Whether v3's line beats the crossing point of v1 and v2 at eta_c (a new vertex)."""
    line = v1.value(eta_c)
    return v3.value(eta_c) > line + hull_tol * max(1.0, abs(line)) and not (
        same_line(v3, v1) or same_line(v3, v2)
    )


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

    def recurse(v1: Vertex, v2: Vertex) -> None:
        # v1 optimal left of v2; a different optimal line has strictly smaller P_fail.
        if same_line(v1, v2) or v1.p_fail - v2.p_fail <= 1e-12:
            return
        eta_c = crossing(v1, v2)
        v3 = evaluate(solve(eta_c))
        if above(v3, v1, v2, eta_c, hull_tol):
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

    return _vertex(evaluate_policy(model, policy), model.start, policy, step_cost, goal_reward)


def _vertex(ev, start: int, policy: np.ndarray, step_cost: float, goal_reward: float) -> Vertex:
    return Vertex(
        float(ev.p_fail[start]),
        float(ev.p_goal[start]),
        float(ev.steps[start]),
        float(ev.travel_return(step_cost, goal_reward)[start]),
        np.asarray(policy).copy(),
    )


class GridSolver:
    """Optimal deterministic policies of Problem 2 on one grid model at many eta (warm starts).

    ``policy(eta)`` is ``optimal_policy(model, step_cost, goal_reward, eta)[0]`` up to the
    rounding of the solvers, by policy iteration (``exact.grid.policy_iteration``) when
    lambda > 0. Warm: when a kept eta is within half of the larger one, or kept etas lie on both
    sides, it starts from the kept policies' exact values at the new eta -- per state linear in
    eta, ``V = J - eta * P_fail``, so no solve -- switching in each state to the best of them.
    Cold: from the greedy policy of a rough value iteration (value iteration needs about eta
    sweeps to 1e-12; policy iteration from a distant policy about as many solves). Then
    ``greedy`` of the final Q (value iteration's tie rule). Exact value iteration
    (``optimal_policy``) when policy iteration meets a policy that may not terminate, and always
    when lambda = 0 (there with the LP).

    Each policy returned is evaluated exactly once (``evaluate_policy``), for ``vertex`` and as
    a later warm start; the last ``keep`` evaluations are kept. ``counts`` tallies the methods.
    """

    def __init__(
        self, model: GridModel, step_cost: float, goal_reward: float, tie_tol: float = 1e-9, keep: int = 16
    ) -> None:
        self.model, self.step_cost, self.goal_reward, self.tie_tol = model, step_cost, goal_reward, tie_tol
        self.keep = keep
        self.solved: list[tuple[float, np.ndarray, PolicyEval]] = []  # (eta, policy, evaluation)
        self.counts = {"policy_iteration": 0, "value_iteration": 0, "exact_value_iteration": 0}
        self._last: tuple[np.ndarray, PolicyEval] | None = None

    def policy(self, eta: float) -> np.ndarray:
        """(S,) optimal deterministic policy at eta (see the class docstring)."""
        from riskrl.exact.grid import evaluate_policy, policy_iteration, value_iteration

        model, lam, rg = self.model, self.step_cost, self.goal_reward
        result = None
        if lam > 0.0 and self._warm(eta):
            start, values = self._warm_start(eta)
            result = policy_iteration(model, lam, rg, eta, start, values, self.tie_tol)
            self.counts["policy_iteration"] += 1
        elif lam > 0.0:
            # Cold: a rough value iteration (to 1e-6 eta, a third of the sweeps to 1e-12), then
            # policy iteration from its greedy policy.
            q, _ = value_iteration(model, lam, rg, eta, tol=1e-6 * max(1.0, abs(eta)))
            result = policy_iteration(model, lam, rg, eta, greedy(q, self.tie_tol), None, self.tie_tol)
            self.counts["value_iteration"] += 1
        if result is None:
            policy = optimal_policy(model, lam, rg, eta, self.tie_tol)[0]
            ev = evaluate_policy(model, policy)
            self.counts["exact_value_iteration"] += 1
        else:
            final, q, ev = result
            policy = greedy(q, self.tie_tol)
            if not np.array_equal(policy, final):
                ev = evaluate_policy(model, policy)
        if lam > 0.0 and np.all(np.isfinite(ev.steps)):  # a valid warm start
            self.add(eta, policy, ev)
        self._last = (policy, ev)
        return policy

    def _warm(self, eta: float) -> bool:
        """Warm-start at eta: a kept eta within half of the larger one, or kept etas on both sides."""
        etas = [t[0] for t in self.solved]
        if not etas:
            return False
        near = min(etas, key=lambda e: abs(e - eta))
        return abs(near - eta) <= 0.5 * max(abs(near), abs(eta)) or min(etas) <= eta <= max(etas)

    def add(self, eta: float, policy: np.ndarray, ev: PolicyEval) -> None:
        """Keep a policy and its evaluation as a warm start (eta may be inf: optimal as eta grows)."""
        self.solved.append((float(eta), policy, ev))
        del self.solved[: -self.keep]

    def _warm_start(self, eta: float) -> tuple[np.ndarray, np.ndarray]:
        """The switching policy of the kept policies at eta and its lower bound on V*: in each
        state the largest of their exact values (V = J - eta * P_fail) and that policy's action."""
        from riskrl.exact.grid import lagrangian_values

        safe = self.model.kind == SAFE
        best_v = best_pol = None
        for _, pol, ev in self.solved:
            v = lagrangian_values(ev, self.step_cost, self.goal_reward, eta, safe)
            if best_v is None:
                best_v, best_pol = v.copy(), pol.copy()
            else:
                better = v > best_v
                best_v[better] = v[better]
                best_pol[better] = pol[better]
        return best_pol, best_v

    def evaluation(self, policy: np.ndarray) -> PolicyEval:
        """``evaluate_policy`` of a policy (no new solve for the policy just returned)."""
        from riskrl.exact.grid import evaluate_policy

        if self._last is not None and self._last[0] is policy:
            return self._last[1]
        return evaluate_policy(self.model, policy)

    def vertex(self, policy: np.ndarray) -> Vertex:
        """Exact values of a policy from the start (``grid_vertex``)."""
        return _vertex(self.evaluation(policy), self.model.start, policy, self.step_cost, self.goal_reward)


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

    lambda = 0: optimal among surely terminating policies (``optimal_policy``). The solves reuse
    each other's work (``GridSolver``).
    """
    solver = GridSolver(model, step_cost, goal_reward, tie_tol)
    return trace_breakpoints(solver.policy, solver.vertex, eta_max)
