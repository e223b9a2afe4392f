"""The chance-constrained problem (Problem 1, eq. 7) solved exactly as a linear program.

Over randomised stationary policies, Problem 1 of a finite absorbing MDP is the occupancy-measure
linear program of constrained MDPs (Altman, *Constrained Markov Decision Processes*, ch. 3/8).
The variables are the expected visit counts ``x(s, a) >= 0`` of every safe (non-terminal) state
``s`` and action ``a`` from the start I; with ``P`` the transition kernel restricted to safe
successors they satisfy the flow equations

    sum_a x(s', a) - sum_{s, a} P(s' | s, a) x(s, a) = 1{s' = I}      for every safe s'.

Then ``steps = sum x``, ``P_fail = sum x(s, a) P(unsafe | s, a)``, ``P_goal = sum x(s, a)
P(goal | s, a)``, and the travel return (Problem 1's objective without eta) is
``J = -lambda * steps + R^G * P_goal``. We solve

    maximise J(x)  subject to  flow(x) = e_I,  P_fail(x) <= Delta,  x >= 0

with SciPy's HiGHS (``linprog(method="highs")``). The paper writes the constraint strictly,
``P_fail < Delta`` (eq. 5); its supremum equals the optimum with ``<=``, which is attained, so we
solve and report the ``<=`` problem. The policy is ``pi(a | s) = x(s, a) / sum_a x(s, a)``; a basic
optimum randomises in at most one state (one constraint besides the flow equations).
``eta_dual`` is the constraint's Lagrange multiplier ``dJ*/dDelta >= 0``: by strong duality the
optimum is also optimal for Problem 2 (eq. 8) at ``eta = eta_dual``, and when it randomises,
``eta_dual`` is the breakpoint eta at which the two mixed deterministic policies tie.

Policies that never terminate. A finite occupancy measure describes a policy that ends (at a
goal or an unsafe state) with probability 1 from I; a policy that keeps probability mass in the
safe set forever has infinite expected steps. With ``lambda > 0`` such a policy has travel return
``-inf`` and is never optimal, so nothing is lost. With ``lambda = 0`` steps are free and the LP
is restricted to policies that terminate surely: a policy that parks mass forever (``P_fail +
P_goal < 1``) is not represented, and where parking would help meet the constraint the true
supremum over all policies can be higher than the LP value. Also with ``lambda = 0`` the optimal
occupancy measure is not unique (circulations cost nothing), so a second LP picks, among the
optimal measures, the one with the fewest expected steps; its policy terminates surely. The
same convention holds for Problem 2 at lambda = 0 (``solve_lagrangian``, used by the breakpoint
search and ``riskrl solve``): value iteration's greedy policy can be improper there (a cycle
among equally valued states ties with progress), so the optimum is taken by LP over surely
terminating policies. Parking forever can then be better for Problem 2 at large eta (its value
counts only the failures on the way to the parking cycle); it is excluded by this convention.

Infeasible Delta (below the smallest P_fail of any surely terminating policy): reported as
``feasible = False`` with that smallest P_fail (a second LP minimising P_fail, then, among the
safest measures, maximising J); ``policy`` is then the safest policy.

Large maps. HiGHS needs about one simplex pivot per state (~30 s per LP at 14,000 safe states),
so above ``LP_MAX_STATES`` safe states and with lambda > 0, ``solve_constrained`` and
``min_p_fail`` (``method="auto"``) take the same optimum from Problem 2's exact solutions by
Lagrangian duality instead (``exact.lagrange``), reported in the same form (the vector x).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from riskrl.envs.finite import start_probs
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, CELL_UNSAFE, GridModel

if TYPE_CHECKING:  # scipy.sparse / .optimize (~0.5 s) at the first LP: import riskrl.gym does without
    import scipy.sparse as sp

# x(s, a) below this fraction of the state's total visits is solver noise, not randomisation.
_MIX_TOL = 1e-7
# method="auto": HiGHS up to this many safe states, Lagrangian duality (``exact.lagrange``) above
# (with lambda > 0). HiGHS takes ~0.1 s at 1,000 safe states, ~3 s at 3,600, ~30 s at 14,000.
LP_MAX_STATES = 2000


class LPError(RuntimeError):
    """The LP could not be solved (e.g. no policy terminates surely from the start)."""


@dataclass
class OccupancyLP:
    """The pieces of the occupancy-measure LP of a finite model.

    safe:   (T,) indices of the safe states (the LP's states), in order.
    a_eq:   (T, T*A) sparse flow matrix; column ``t * A + a`` is (safe[t], a).
    b_eq:   (T,) the start indicator.
    p_fail: (T*A,) P(next state unsafe | s, a).
    p_goal: (T*A,) P(next state goal | s, a).
    model:  the model (for ``method="duality"``); cache: that method's solves, reused.
    """

    n_states: int
    n_actions: int
    safe: np.ndarray
    a_eq: sp.csr_matrix
    b_eq: np.ndarray
    p_fail: np.ndarray
    p_goal: np.ndarray
    model: GridModel | None = None
    cache: dict = field(default_factory=dict, repr=False, compare=False)


def occupancy_lp(model: GridModel) -> OccupancyLP:
    """Flow equations and per-(s, a) failure / goal probabilities of a grid model."""
    import scipy.sparse as sp  # deferred, as the TYPE_CHECKING import above

    n_states, n_actions, n_out = model.next_state.shape
    starts, start_prob = start_probs(model)
    if (model.kind[starts] != CELL_SAFE).any():
        raise LPError("the start state is terminal")
    safe = np.flatnonzero(model.kind == CELL_SAFE)
    index = np.full(n_states, -1)
    index[safe] = np.arange(safe.size)
    nxt = model.next_state[safe]  # (T, A, K)
    prob = model.prob[safe]
    kind_next = model.kind[nxt]
    p_fail = np.sum(prob * (kind_next == CELL_UNSAFE), axis=2).ravel()
    p_goal = np.sum(prob * (kind_next == CELL_GOAL), axis=2).ravel()
    col = np.broadcast_to(np.arange(safe.size * n_actions).reshape(safe.size, n_actions, 1), nxt.shape)
    keep = kind_next == CELL_SAFE
    rows = np.concatenate([np.repeat(np.arange(safe.size), n_actions), index[nxt[keep]]])
    cols = np.concatenate([np.arange(safe.size * n_actions), col[keep]])
    vals = np.concatenate([np.ones(safe.size * n_actions), -prob[keep]])
    a_eq = sp.csr_matrix((vals, (rows, cols)), shape=(safe.size, safe.size * n_actions))
    b_eq = np.zeros(safe.size)
    b_eq[index[starts]] = start_prob
    return OccupancyLP(n_states, n_actions, safe, a_eq, b_eq, p_fail, p_goal, model)


@dataclass
class ConstrainedSolution:
    """Exact optimum of Problem 1 for one Delta.

    policy: (S, A) action probabilities (rows of terminal and never-visited states: see
    ``solve_constrained``). randomized_states: state indices where the policy mixes actions.
    When infeasible, the values describe the safest surely-terminating policy and
    ``min_p_fail`` is the smallest achievable P_fail (always filled in when computed).
    """

    delta: float
    feasible: bool
    travel_return: float
    p_fail: float
    p_goal: float
    steps: float
    eta_dual: float
    policy: np.ndarray
    randomized_states: np.ndarray
    min_p_fail: float


def _linprog(c, lp: OccupancyLP, a_ub=None, b_ub=None):
    from scipy.optimize import linprog  # deferred, as scipy.sparse above

    return linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=lp.a_eq, b_eq=lp.b_eq, bounds=(0, None), method="highs")


def _check(res, what: str) -> None:
    if res.status == 2:
        raise LPError(f"{what}: infeasible (no policy reaches a goal or unsafe state surely from I)")
    if res.status != 0:
        raise LPError(f"{what}: HiGHS stopped with status {res.status}: {res.message}")


def _policy(x: np.ndarray, lp: OccupancyLP, fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, A) policy from visit counts and the states where it randomises."""
    xs = np.clip(x, 0.0, None).reshape(lp.safe.size, lp.n_actions)
    total = xs.sum(axis=1)
    pi = np.zeros((lp.n_states, lp.n_actions))
    pi[np.arange(lp.n_states), fallback] = 1.0
    visited = total > 1e-12
    frac = xs[visited] / total[visited, None]
    frac[frac < _MIX_TOL] = 0.0
    frac /= frac.sum(axis=1, keepdims=True)
    pi[lp.safe[visited]] = frac
    mixed = lp.safe[visited][np.sum(frac > 0.0, axis=1) > 1]
    return pi, mixed


def _constrained_lp(
    lp: OccupancyLP, step_cost: float, goal_reward: float, delta: float
) -> tuple[np.ndarray, float] | None:
    """HiGHS optimum (x, eta_dual) of Problem 1 at delta; None when delta is infeasible."""
    c = step_cost - goal_reward * lp.p_goal  # minimise -J
    res = _linprog(c, lp, lp.p_fail[None, :], np.array([delta]))
    if res.status == 2:
        return None
    _check(res, f"Delta = {delta}")
    x = res.x
    eta_dual = max(0.0, -float(res.ineqlin.marginals[0]))
    if step_cost == 0.0:
        # Circulations are free at lambda = 0: among optimal measures take the fewest steps.
        tol = 1e-12 * max(1.0, abs(res.fun))
        import scipy.sparse as sp

        a_ub = sp.vstack([sp.csr_matrix(lp.p_fail[None, :]), sp.csr_matrix(c[None, :])])
        res2 = _linprog(np.ones_like(c), lp, a_ub, np.array([delta, res.fun + tol]))
        _check(res2, f"fewest steps at Delta = {delta}")
        x = res2.x
    return x, eta_dual


def solve_lagrangian(
    model: GridModel,
    step_cost: float,
    goal_reward: float,
    eta: float,
    fallback: np.ndarray,
    lp: OccupancyLP | None = None,
) -> np.ndarray:
    """(S,) optimal deterministic policy of Problem 2 (eq. 8) among surely terminating policies.

    The unconstrained occupancy LP ``max J - eta * P_fail`` (a basic optimum is deterministic),
    then, among optimal measures, the fewest expected steps. Used at lambda = 0, where value
    iteration's greedy policy can be improper: with free steps, an action that cycles among
    states of equal value ties with progress. States the policy never visits from I take
    ``fallback`` actions.
    """
    lp = lp or occupancy_lp(model)
    c = step_cost - goal_reward * lp.p_goal + eta * lp.p_fail
    res = _linprog(c, lp)
    _check(res, f"Problem 2 at eta = {eta}")
    tol = 1e-12 * max(1.0, abs(res.fun))
    import scipy.sparse as sp

    res2 = _linprog(np.ones_like(c), lp, sp.csr_matrix(c[None, :]), np.array([res.fun + tol]))
    _check(res2, f"fewest steps at eta = {eta}")
    xs = np.clip(res2.x, 0.0, None).reshape(lp.safe.size, lp.n_actions)
    policy = np.asarray(fallback).copy()
    visited = xs.sum(axis=1) > 1e-12
    policy[lp.safe[visited]] = np.argmax(xs[visited], axis=1)
    return policy
