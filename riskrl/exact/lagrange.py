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
``exact.lp.solve_constrained`` reports it exactly as an LP optimum. Each step costs a sparse LU
solve (``exact.grid``), a few dozen in all.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from riskrl.base.jit import jit
from riskrl.envs.grid import SAFE
from riskrl.exact.breakpoints import GridSolver, _vertex, above, crossing

if TYPE_CHECKING:
    from riskrl.exact.grid import PolicyEval
    from riskrl.exact.lp import OccupancyLP

# An occupancy measure on the dual line: |J - eta * P_fail - V*| within this (relative) margin.
_LINE_TOL = 1e-9


def safest_policy(
    solver: GridSolver, tol_p: float = 1e-12, tie_tol: float = 1e-9, max_iter: int = 500
) -> tuple[np.ndarray, PolicyEval]:
    """(S,) policy with the smallest P_fail from every state among surely terminating policies,
    and among those the best travel return; and its evaluation.

    Lexicographic policy iteration from the solver's policy of largest eta (else its eta = 0
    policy): a state switches to the action of smallest Q_P (within ``tol_p``), and among
    those of largest Q_J, when that beats its current action in P_fail by more than ``tol_p``,
    or ties it and beats it in travel return by more than ``tie_tol`` (relative). With lambda > 0
    every iterate terminates surely (a closed cycle of safe states would need a strict travel
    return improvement at zero P_fail cost around it, impossible when each step costs lambda),
    and the fixed point is optimal for both objectives (for any surely terminating mu,
    ``p - p_mu <= P_mu (p - p_mu) <= P_mu^n (p - p_mu) -> 0``; likewise for J on the ties).
    """
    from riskrl.exact.grid import evaluate_policy

    model, lam = solver.model, solver.step_cost
    if not lam > 0.0:
        raise ValueError("safest_policy needs step_cost > 0")
    if solver.solved:
        _, policy, ev = max(solver.solved, key=lambda t: t[0])
    else:
        policy = solver.policy(0.0)
        ev = solver.evaluation(policy)
    policy = np.array(policy, dtype=np.int64)
    safe = model.kind == SAFE
    q_p = np.empty(model.next_state.shape[:2])
    q_j = np.empty_like(q_p)
    for _ in range(max_iter):
        if not np.all(np.isfinite(ev.steps)):
            raise RuntimeError("safest_policy: an iterate may never terminate")
        _expect(model.next_state, model.prob, ev.p_fail, 0.0, q_p)
        _expect(model.next_state, model.prob, ev.travel_return(lam, solver.goal_reward), -lam, q_j)
        if _improve_lexicographic(q_p, q_j, policy, safe, tol_p, tie_tol) == 0:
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
def _improve_lexicographic(q_p, q_j, policy, safe, tol_p, tie_tol):
    """Lexicographic improvement step of ``safest_policy`` in place; returns states switched."""
    n_states, n_actions = q_p.shape
    switched = 0
    for s in range(n_states):
        if not safe[s]:
            continue
        low = q_p[s, 0]
        for a in range(1, n_actions):
            low = min(low, q_p[s, a])
        best = -1
        for a in range(n_actions):  # the lexicographic best: Q_P within tol_p of low, then max Q_J
            if (q_p[s, a] <= low + tol_p) & ((best < 0) or (q_j[s, a] > q_j[s, best])):
                best = a
        cur = policy[s]
        if q_p[s, cur] > low + tol_p:
            switch = True
        else:
            switch = q_j[s, best] > q_j[s, cur] + tie_tol * max(1.0, abs(q_j[s, cur]))
        if switch and best != cur:
            policy[s] = best
            switched += 1
    return switched


def safest(lp: OccupancyLP, step_cost: float, goal_reward: float) -> tuple[float, np.ndarray]:
    """``lp.min_p_fail`` by ``safest_policy``: the smallest P_fail from I and its visits x."""
    policy, ev = _safest(lp, step_cost, goal_reward)
    return float(ev.p_fail[lp.model.start]), _measure(lp, policy)


def _safest(lp: OccupancyLP, step_cost: float, goal_reward: float) -> tuple[np.ndarray, PolicyEval]:
    key = ("safest", step_cost, goal_reward)
    if key not in lp.cache:
        solver = _solver(lp, step_cost, goal_reward)
        lp.cache[key] = safest_policy(solver)
        solver.add(np.inf, *lp.cache[key])  # optimal for all large eta: a warm start
    return lp.cache[key]


def constrained(
    lp: OccupancyLP, step_cost: float, goal_reward: float, delta: float
) -> tuple[np.ndarray, float] | None:
    """Problem 1's optimum for one Delta as (x, eta_dual), see the module docstring.

    None when Delta is infeasible, or (never seen; a guard) when a policy of the walk falls off
    the dual line: the caller then uses the LP.
    """
    from riskrl.exact.grid import lagrangian_q, lagrangian_values, reachable

    solver = _solver(lp, step_cost, goal_reward)
    model = solver.model
    lo = solver.vertex(solver.policy(0.0))
    if delta >= lo.p_fail:
        return _measure(lp, lo.policy), 0.0
    safest_pol, safest_ev = _safest(lp, step_cost, goal_reward)
    hi = _vertex(safest_ev, model.start, safest_pol, step_cost, goal_reward)
    if delta < hi.p_fail:
        return None
    # Narrow to the two adjacent vertices around Delta (the hull search along one path).
    while True:
        eta_c = crossing(lo, hi)
        policy_c = solver.policy(eta_c)
        mid = solver.vertex(policy_c)
        if not above(mid, lo, hi, eta_c):
            break
        if mid.p_fail >= delta:
            lo = mid
        else:
            hi = mid
    eta_dual = eta_c
    # An optimal action at eta_dual in every state, for the states neither vertex visits.
    safe = model.kind == SAFE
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
        return _bisect(walk, on_line, differ.size, delta, eta_dual)
    except ValueError:  # a policy of the walk may not terminate (a guard, never seen)
        return None


def _bisect(walk, on_line, n: int, delta: float, eta_dual: float) -> tuple[np.ndarray, float] | None:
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
    return (1.0 - theta) * x_a + theta * x_b, float(eta_dual)


def _solver(lp: OccupancyLP, step_cost: float, goal_reward: float) -> GridSolver:
    key = ("solver", step_cost, goal_reward)
    if key not in lp.cache:
        lp.cache[key] = GridSolver(lp.model, step_cost, goal_reward)
    return lp.cache[key]


def _measure(lp: OccupancyLP, policy: np.ndarray) -> np.ndarray:
    """The LP's vector x (T*A,) of a deterministic policy: its visits from I on (s, policy[s])."""
    from riskrl.exact.grid import visits

    x = np.zeros(lp.safe.size * lp.n_actions)
    x[np.arange(lp.safe.size) * lp.n_actions + np.asarray(policy)[lp.safe]] = visits(lp.model, policy)[
        lp.safe
    ]
    return x
