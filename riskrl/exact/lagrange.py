"""Problem 1 (eq. 7) on large grids without the LP: Lagrangian duality on the exact envelope.

The occupancy LP of ``exact.lp`` is exact but HiGHS's simplex needs about one pivot per state:
minutes on a 128x128 map. With lambda > 0 its optimum follows from Problem 2's solutions alone
(strong duality for a constrained MDP with one constraint; Altman, *Constrained Markov Decision
Processes*, ch. 3 and 12; Beutler & Ross 1985):

* ``J*(Delta) = min_eta (V*(eta) + eta * Delta)`` with ``V*(eta)`` the envelope of the lines
  ``J - eta * P_fail`` of deterministic policies (``exact.breakpoints``). For Delta between the
  P_fail of two adjacent vertices, the minimiser ``eta_dual`` is their breakpoint and ``J*`` lies on
  the segment between them; ``Delta`` at least the P_fail of the eta = 0 policy is slack
  (``eta_dual = 0``); below the smallest P_fail of any surely terminating policy it is infeasible.
* The smallest P_fail, and the best travel return among the policies that attain it, come from a
  lexicographic policy iteration (``safest_policy``): the optimum as eta -> infinity.
* A policy on the segment: at ``eta_dual`` every action optimal for Problem 2 in its state keeps a
  policy optimal (lambda > 0 makes every such policy terminate surely), so the policies that take
  the lower vertex's actions on the states it visits, the upper vertex's on the states it visits,
  and an optimal action elsewhere, all lie on the dual line. Switching the states where the two
  differ one at a time walks from one P_fail to the other; bisection finds two neighbours
  ``sigma_j``, ``sigma_j+1`` (one state apart) whose P_fail straddle Delta. The convex combination
  of their occupancy measures with P_fail = Delta is feasible for the flow equations and on the
  dual line, hence optimal; its policy randomises in the one state where they differ.

The solution is returned as the LP's vector ``x`` (visits of each (safe state, action)), so
``exact.constrained.solve_constrained`` reports it exactly as an LP optimum. Each step costs a sparse LU
solve (``exact.grid``), a few dozen in all.
"""

from __future__ import annotations

import numpy as np

from riskrl.base.jit import jit
from riskrl.envs.grid import CELL_SAFE
from riskrl.exact.breakpoints import GridSolver, Vertex, above, crossing
from riskrl.exact.grid import (
    PolicyEval,
    evaluate_policy,
    lagrangian_q,
    lagrangian_values,
    reachable,
    visits,
)
from riskrl.exact.lp import OccupancyLP

# An occupancy measure on the dual line: |J - eta * P_fail - V*| within this (relative) margin.
_LINE_TOL = 1e-9


def safest_policy(
    solver: GridSolver,
    policy: np.ndarray | None = None,
    ev: PolicyEval | None = None,
    tol_p: float = 1e-10,
    tie_tol: float = 1e-9,
    max_iter: int = 500,
) -> tuple[np.ndarray, PolicyEval]:
    """(S,) policy with the smallest P_fail from every state among surely terminating policies,
    and among those the best travel return; and its evaluation.

    Policy iteration in two phases from ``policy`` (surely terminating; ``ev`` its evaluation;
    default the solver's eta = 0 policy), each step an exact evaluation. Phase 1 minimises
    P_fail: a state switches to its action of smallest Q_P where that beats the current one by
    more than ``tol_p``. Phase 2 maximises the travel return over the actions within ``tol_p``
    of the smallest Q_P (fixed from phase 1's values): a state switches to the best of them
    where it beats the current one by more than ``tie_tol`` (relative). Every iterate
    terminates surely: around a closed cycle of safe states, the stationary average of
    Q_P - P_fail is 0 (no failure on it), so phase 1 cannot have a switch there, and that of
    Q_J - J is -lambda < 0, so phase 2 cannot either.
    Each fixed point is optimal for its objective (for any surely terminating mu,
    ``p - p_mu <= P_mu (p - p_mu) <= P_mu^n (p - p_mu) -> 0``; likewise for J).
    """

    model, lam, rg = solver.model, solver.step_cost, solver.goal_reward
    if not lam > 0.0:
        raise ValueError("safest_policy needs step_cost > 0")
    if policy is None:
        policy = solver.policy(0.0)
    ev = solver.evaluation(policy) if ev is None else ev
    policy = np.array(policy, dtype=np.int64)
    safe = model.kind == CELL_SAFE
    q = np.empty(model.next_state.shape[:2])
    allowed = None
    for _ in range(max_iter):
        if not np.all(np.isfinite(ev.steps)):
            raise RuntimeError("safest_policy: an iterate may never terminate")
        if allowed is None:  # phase 1
            _expect(model.next_state, model.prob, ev.p_fail, 0.0, q)
            if _improve_p(q, policy, safe, tol_p) == 0:
                allowed = q <= q.min(axis=1, keepdims=True) + tol_p
            else:
                ev = evaluate_policy(model, policy)
                continue
        _expect(model.next_state, model.prob, ev.travel_return(lam, rg), -lam, q)
        if _improve_j(q, allowed, policy, safe, tie_tol) == 0:
            return policy, ev
        ev = evaluate_policy(model, policy)
    raise RuntimeError(f"safest_policy: no convergence in {max_iter} steps")


@jit
def _expect(next_state, prob, values, reward, out):
    """out (S, A) = sum_k prob[s, a, k] * (reward + values[next_state[s, a, k]])."""
    n_states, n_actions, n_out = next_state.shape
    for s in range(n_states):
        for a in range(n_actions):
            acc = 0.0
            for k in range(n_out):
                acc += prob[s, a, k] * (reward + values[next_state[s, a, k]])
            out[s, a] = acc


@jit
def _improve_p(q_p, policy, safe, tol_p):
    """Phase 1 step in place: to the (first) action of smallest Q_P where the current action's
    Q_P is more than tol_p above it; returns the number of states switched."""
    n_states, n_actions = q_p.shape
    switched = 0
    for s in range(n_states):
        if safe[s]:
            best = 0
            for a in range(1, n_actions):
                if q_p[s, a] < q_p[s, best]:
                    best = a
            if q_p[s, policy[s]] > q_p[s, best] + tol_p:
                policy[s] = best
                switched += 1
    return switched


@jit
def _improve_j(q_j, allowed, policy, safe, tie_tol):
    """Phase 2 step in place: to the (first) allowed action of largest Q_J where it beats the
    current action by more than tie_tol * max(1, |Q_J|); returns the number of states switched."""
    n_states, n_actions = q_j.shape
    switched = 0
    for s in range(n_states):
        if safe[s]:
            best = policy[s]
            for a in range(n_actions):
                if allowed[s, a] and q_j[s, a] > q_j[s, best]:
                    best = a
            cur = q_j[s, policy[s]]
            if q_j[s, best] > cur + tie_tol * max(1.0, abs(cur)):
                policy[s] = best
                switched += 1
    return switched


def safest(lp: OccupancyLP, step_cost: float, goal_reward: float) -> tuple[float, np.ndarray]:
    """``constrained.min_p_fail`` by ``safest_policy``: the smallest P_fail from I and its visits x."""
    v = _safest(lp, step_cost, goal_reward)
    return v.p_fail, _measure(lp, v.policy)


def _riskiest(lp: OccupancyLP, step_cost: float, goal_reward: float) -> Vertex:
    """The eta = 0 optimum (largest travel return), cached on lp."""
    key = ("eta=0", step_cost, goal_reward)
    if key not in lp.cache:
        solver = _solver(lp, step_cost, goal_reward)
        lp.cache[key] = solver.vertex(solver.policy(0.0))
    return lp.cache[key]


def _safest(lp: OccupancyLP, step_cost: float, goal_reward: float) -> Vertex:
    """The vertex of ``safest_policy``, cached on lp.

    It starts from a policy that already avoids risk, the optimum at a large eta: one that
    makes a failure cost more than ten straight crossings of the map (10 lambda sqrt(S) + R^G);
    from the eta = 0 optimum it needs four times the solves on a 128x128 map.
    """
    key = ("safest", step_cost, goal_reward)
    if key not in lp.cache:
        solver = _solver(lp, step_cost, goal_reward)
        eta_start = 10.0 * step_cost * np.sqrt(lp.safe.size) + abs(goal_reward)
        policy, ev = safest_policy(solver, solver.policy(eta_start))
        lp.cache[key] = solver.vertex(policy, ev)
    return lp.cache[key]


def constrained(
    lp: OccupancyLP, step_cost: float, goal_reward: float, delta: float
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Problem 1's optimum for one Delta as (x, eta_dual, actions): see the module docstring;
    actions (S,) is an optimal action of Problem 2 at eta_dual in every state (the greedy
    action of its exact Q), for the states the optimum never visits.

    None when Delta is infeasible, or (never seen; a guard) when a policy of the walk falls off
    the dual line: the caller then uses the LP.
    """

    solver = _solver(lp, step_cost, goal_reward)
    model = solver.model
    lo = _riskiest(lp, step_cost, goal_reward)
    safe = model.kind == CELL_SAFE
    if delta >= lo.p_fail:  # slack: the eta = 0 optimum
        values = np.where(safe, lo.warm[0], 0.0)
        actions = np.argmax(lagrangian_q(model, step_cost, goal_reward, 0.0, values), axis=1)
        return _measure(lp, lo.policy), 0.0, actions
    hi = _safest(lp, step_cost, goal_reward)
    if delta < hi.p_fail:
        return None
    # Narrow to the two adjacent vertices around Delta (the hull search along one path).
    while True:
        eta_c = crossing(lo, hi)
        policy_c = solver.between(eta_c, lo, hi)
        mid = solver.vertex(policy_c)
        if not above(mid, lo, hi, eta_c):
            break
        if mid.p_fail >= delta:
            lo = mid
        else:
            hi = mid
    eta_dual = eta_c
    # An optimal action at eta_dual in every state, for the states neither vertex visits.
    values = lagrangian_values(solver.evaluation(policy_c), step_cost, goal_reward, eta_dual, safe)
    base = np.argmax(lagrangian_q(model, step_cost, goal_reward, eta_dual, values), axis=1)
    sigma_lo = np.where(reachable(model, lo.policy), lo.policy, base)
    sigma_hi = np.where(reachable(model, hi.policy), hi.policy, base)
    differ = np.flatnonzero(sigma_lo != sigma_hi)
    v_star = lo.value(eta_dual)

    def walk(j: int) -> tuple[np.ndarray, float]:
        """x of sigma_hi with the first j differing states switched to sigma_lo, and its P_fail."""
        pol = sigma_hi.copy()
        pol[differ[:j]] = sigma_lo[differ[:j]]
        x = _measure(lp, pol)
        return x, float(lp.p_fail @ x)

    def on_line(x: np.ndarray, p_fail: float) -> bool:
        j = -step_cost * float(np.sum(x)) + goal_reward * float(lp.p_goal @ x)
        return abs(j - eta_dual * p_fail - v_star) <= _LINE_TOL * max(1.0, abs(v_star))

    try:
        found = _bisect(walk, on_line, differ.size, delta)
    except ValueError:  # a policy of the walk may not terminate (a guard, never seen)
        return None
    return None if found is None else (found, float(eta_dual), base)


def _bisect(walk, on_line, n: int, delta: float) -> np.ndarray | None:
    """Two neighbours of the walk (0: P_fail <= delta, n: P_fail >= delta) straddling delta, and
    the convex combination of their measures with P_fail = delta; None if one is off the line."""
    a, b = 0, n
    (x_a, p_a), (x_b, p_b) = walk(a), walk(b)
    while b - a > 1:
        m = (a + b) // 2
        x_m, p_m = walk(m)
        if not on_line(x_m, p_m):
            return None
        if p_m <= delta:
            a, x_a, p_a = m, x_m, p_m
        else:
            b, x_b, p_b = m, x_m, p_m
    if not (on_line(x_a, p_a) and on_line(x_b, p_b)):
        return None
    theta = (delta - p_a) / (p_b - p_a) if p_b > p_a else 0.0
    theta = min(max(theta, 0.0), 1.0)
    return (1.0 - theta) * x_a + theta * x_b


def _solver(lp: OccupancyLP, step_cost: float, goal_reward: float) -> GridSolver:
    key = ("solver", step_cost, goal_reward)
    if key not in lp.cache:
        lp.cache[key] = GridSolver(lp.model, step_cost, goal_reward)
    return lp.cache[key]


def _measure(lp: OccupancyLP, policy: np.ndarray) -> np.ndarray:
    """The LP's vector x (T*A,) of a deterministic policy: its visits from I on (s, policy[s])."""

    x = np.zeros(lp.safe.size * lp.n_actions)
    x[np.arange(lp.safe.size) * lp.n_actions + np.asarray(policy)[lp.safe]] = visits(lp.model, policy)[
        lp.safe
    ]
    return x
