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

On grids (``grid_breakpoints``) each solve at a crossing starts from the two vertices whose lines
cross there (``GridSolver``: policy iteration from their exact values, typically one or two
sparse solves instead of a value iteration of ~eta sweeps), and independent intervals of the
search run on several threads; neither changes the result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from riskrl.envs.finite import start_value
from riskrl.envs.grid import CELL_SAFE, GridModel
from riskrl.exact.grid import PolicyEval, evaluate_policy, policy_iteration, value_iteration
from riskrl.exact.lp import solve_lagrangian


@dataclass
class Vertex:
    """A deterministic policy's exact values from the start; ``policy``: (S,) actions."""

    p_fail: float
    p_goal: float
    steps: float
    travel_return: float
    policy: np.ndarray
    # (J, P_fail) per state (S,) while a solver may warm-start from this vertex (GridSolver).
    warm: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False, compare=False)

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
    solve_between: Callable[[float, Vertex, Vertex], np.ndarray] | None = None,
    threads: int = 1,
) -> StepFunction:
    """Trace the convex envelope V*(eta) on [0, eta_max] (see the module docstring).

    solve: eta -> optimal deterministic policy. evaluate: policy -> its exact Vertex from I.
    hull_tol: relative margin by which a new line must beat the crossing point to count.
    solve_between: (eta_c, v1, v2) -> optimal policy at the crossing eta_c of v1 and v2 (a solver
    that warm-starts from their policies); default ``solve(eta_c)``. threads: the intervals of
    the search are independent, so up to this many are solved at once (the callables must be
    thread-safe); the result does not depend on it.
    """
    if not eta_max > 0:
        raise ValueError(f"eta_max must be > 0, got {eta_max}")
    lo, hi = evaluate(solve(0.0)), evaluate(solve(float(eta_max)))
    # (breakpoint, position in the search tree, vertex above it); the position orders equal
    # (clamped) breakpoints as the depth-first search meets them.
    found: list[tuple[float, tuple[int, ...], Vertex]] = []
    count = 2

    def crossing_vertex(v1: Vertex, v2: Vertex) -> tuple[float, Vertex] | None:
        # v1 optimal left of v2; a different optimal line has strictly smaller P_fail.
        if same_line(v1, v2) or v1.p_fail - v2.p_fail <= 1e-12:
            return None
        eta_c = crossing(v1, v2)
        return eta_c, evaluate(solve(eta_c) if solve_between is None else solve_between(eta_c, v1, v2))

    def settle(v1: Vertex, v2: Vertex, path: tuple[int, ...], result) -> list:
        """Record the interval's outcome; the two sub-intervals to search when v3 is new."""
        nonlocal count
        if result is None:
            return []
        eta_c, v3 = result
        if above(v3, v1, v2, eta_c, hull_tol):
            count += 1
            if count > max_vertices:
                raise RuntimeError(f"more than {max_vertices} optimal policies; check the model")
            return [(v1, v3, (*path, 0)), (v3, v2, (*path, 1))]
        found.append((min(max(eta_c, 0.0), float(eta_max)), path, v2))
        return []

    if threads <= 1:
        stack = [(lo, hi, ())]
        while stack:
            v1, v2, path = stack.pop()
            stack.extend(reversed(settle(v1, v2, path, crossing_vertex(v1, v2))))
    else:
        from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

        with ThreadPoolExecutor(threads) as pool:
            running = {pool.submit(crossing_vertex, lo, hi): (lo, hi, ())}
            while running:
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    v1, v2, path = running.pop(future)
                    for task in settle(v1, v2, path, future.result()):
                        running[pool.submit(crossing_vertex, task[0], task[1])] = task
    found.sort(key=lambda t: (t[0], t[1]))
    lows = [0.0] + [b for b, _, _ in found]
    verts = [lo] + [v for _, _, v in found]
    highs = lows[1:] + [float(eta_max)]
    return StepFunction(np.array(lows), np.array(highs), verts)


def grid_vertex(model: GridModel, policy: np.ndarray, step_cost: float, goal_reward: float) -> Vertex:
    """Exact values of a deterministic grid policy from the start (absorbing-chain solve)."""

    return _vertex(evaluate_policy(model, policy), model, policy, step_cost, goal_reward)


def _vertex(ev, model: GridModel, policy: np.ndarray, step_cost: float, goal_reward: float) -> Vertex:
    """The values of ``ev`` from the start (their mean over a start distribution)."""
    return Vertex(
        start_value(model, ev.p_fail),
        start_value(model, ev.p_goal),
        start_value(model, ev.steps),
        start_value(model, ev.travel_return(step_cost, goal_reward)),
        np.asarray(policy).copy(),
    )


class GridSolver:
    """Optimal deterministic policies of Problem 2 on one grid model at many eta (warm starts).

    ``policy(eta)`` and ``between(eta, v1, v2)`` return ``optimal_policy(model, step_cost,
    goal_reward, eta)[0]`` up to the rounding of the solvers, by policy iteration
    (``exact.grid.policy_iteration``) when lambda > 0:

    * ``between``: started from the policies of two vertices found at other eta (the hull
      search's neighbours of eta). Their exact per-state P_fail and travel return (kept on the
      vertex, ``Vertex.warm``) give their values at the new eta without a solve (per state
      ``V = J - eta * P_fail``, linear in eta); each state starts from the better of the two.
      Usually one or two solves.
    * ``policy``: from the greedy policy of a rough value iteration (value iteration needs about
      eta sweeps to converge to 1e-12; to 1e-6 eta, a third of them).

    Then ``greedy`` of the final Q (value iteration's tie rule). Exact value iteration
    (``optimal_policy``) when policy iteration meets a policy that may not terminate, and always
    when lambda = 0 (there with the LP). A result depends only on the arguments, never on
    earlier calls, and the methods are thread-safe (``trace_breakpoints(threads=...)``).

    Each policy returned is evaluated exactly once (``evaluate_policy``); ``vertex`` of it, in
    the same thread, needs no new solve. ``counts`` tallies the methods.
    """

    def __init__(self, model: GridModel, step_cost: float, goal_reward: float, tie_tol: float = 1e-9) -> None:
        import threading

        self.model, self.step_cost, self.goal_reward, self.tie_tol = model, step_cost, goal_reward, tie_tol
        self.counts = {"warm": 0, "cold": 0, "value_iteration": 0}
        self._lock = threading.Lock()
        self._local = threading.local()  # .last: (policy, evaluation) returned last in this thread

    def _count(self, key: str) -> None:
        with self._lock:
            self.counts[key] += 1

    def policy(self, eta: float) -> np.ndarray:
        """(S,) optimal deterministic policy at eta, from scratch."""

        result = None
        if self.step_cost > 0.0:
            m, lam, rg = self.model, self.step_cost, self.goal_reward
            q, _ = value_iteration(m, lam, rg, eta, tol=1e-6 * max(1.0, abs(eta)))
            result = policy_iteration(m, lam, rg, eta, greedy(q, self.tie_tol), None, self.tie_tol)
            self._count("cold")
        return self._finish(eta, result)

    def between(self, eta: float, v1: Vertex, v2: Vertex) -> np.ndarray:
        """(S,) optimal deterministic policy at eta, warm-started from two vertices' policies
        (made by ``vertex`` of this solver; else, or when lambda = 0, as ``policy``)."""

        if self.step_cost == 0.0 or v1.warm is None or v2.warm is None:
            return self.policy(eta)
        safe = self.model.kind == CELL_SAFE
        (j1, p1), (j2, p2) = v1.warm, v2.warm
        values1 = np.where(safe, j1 - eta * p1, 0.0)
        values2 = np.where(safe, j2 - eta * p2, 0.0)
        second = values2 > values1
        start = np.where(second, v2.policy, v1.policy)
        values = np.where(second, values2, values1)
        result = policy_iteration(
            self.model, self.step_cost, self.goal_reward, eta, start, values, self.tie_tol
        )
        self._count("warm")
        return self._finish(eta, result)

    def _finish(self, eta: float, result) -> np.ndarray:

        if result is None:
            policy = optimal_policy(self.model, self.step_cost, self.goal_reward, eta, self.tie_tol)[0]
            ev = evaluate_policy(self.model, policy)
            self._count("value_iteration")
        else:
            final, q, ev = result
            policy = greedy(q, self.tie_tol)
            if not np.array_equal(policy, final):
                ev = evaluate_policy(self.model, policy)
        self._local.last = (policy, ev)
        return policy

    def evaluation(self, policy: np.ndarray) -> PolicyEval:
        """``evaluate_policy`` of a policy (no new solve for the policy just returned)."""

        last = getattr(self._local, "last", None)
        if last is not None and last[0] is policy:
            return last[1]
        return evaluate_policy(self.model, policy)

    def vertex(self, policy: np.ndarray, ev: PolicyEval | None = None) -> Vertex:
        """Exact values of a policy from the start (``grid_vertex``), with its per-state J and
        P_fail for ``between`` (16 bytes a state) when it terminates from everywhere; ev: its
        evaluation if known."""
        ev = self.evaluation(policy) if ev is None else ev
        v = _vertex(ev, self.model, policy, self.step_cost, self.goal_reward)
        if self.step_cost > 0.0 and np.all(np.isfinite(ev.steps)):
            v.warm = (ev.travel_return(self.step_cost, self.goal_reward), ev.p_fail)
        return v


def optimal_policy(
    model: GridModel, step_cost: float, goal_reward: float, eta: float, tie_tol: float = 1e-9
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal deterministic policy (S,) of Problem 2 at eta and Q (S, A) of value iteration.

    lambda > 0: value iteration's greedy policy (``greedy`` tie rule). lambda = 0: value
    iteration's greedy policy can be improper (free cycles tie with progress), so the policy
    comes from the occupancy LP over surely terminating policies (``lp.solve_lagrangian``); the
    returned Q is then value iteration's, which may include parking values.
    """

    q, _ = value_iteration(model, step_cost, goal_reward, eta)
    policy = greedy(q, tie_tol)
    if step_cost == 0.0:
        policy = solve_lagrangian(model, step_cost, goal_reward, eta, policy)
    return policy, q


def grid_breakpoints(
    model: GridModel,
    step_cost: float,
    goal_reward: float,
    eta_max: float,
    tie_tol: float = 1e-9,
    threads: int | None = None,
) -> StepFunction:
    """Exact eta -> optimal policy step function of a grid model on [0, eta_max].

    lambda = 0: optimal among surely terminating policies (``optimal_policy``). The solves reuse
    each other's work (``GridSolver``); threads: intervals searched at once (default Numba's
    thread count); the result does not depend on it.
    """
    solver = GridSolver(model, step_cost, goal_reward, tie_tol)
    if threads is None:
        import numba

        threads = numba.get_num_threads()
    sf = trace_breakpoints(
        solver.policy, solver.vertex, eta_max, solve_between=solver.between, threads=threads
    )
    for v in sf.vertices:
        v.warm = None  # the per-state arrays were for the search only
    return sf
