"""Exact dynamic programming on a grid model (or any finite model with the same arrays).

* ``value_iteration``: Q* and V* of the Lagrangian reward of eq. (10) for one eta.
* ``evaluate_policy``: exact P_fail, P_goal and expected steps of a (possibly randomised)
  stationary policy from every state, as an absorbing Markov chain (one sparse linear solve).
* ``evaluate_policy_horizon``: the same within a step cap (the kernels' ``max_steps``).

A policy that, from some state, never terminates with positive probability has infinite
expected steps there (travel return -inf when lambda > 0); its P_fail counts only the mass
that does reach an unsafe state.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, CELL_UNSAFE, GridModel


def terminal_rewards(model: GridModel, step_cost: float, goal_reward: float, eta: float) -> np.ndarray:
    """Reward for entering each state: -lambda, plus R^G at a goal, minus eta at an unsafe state."""
    r = np.full(model.kind.shape, -float(step_cost))
    r[model.kind == CELL_GOAL] += goal_reward
    r[model.kind == CELL_UNSAFE] -= eta
    return r


def value_iteration(
    model: GridModel,
    step_cost: float,
    goal_reward: float,
    eta: float,
    gamma: float = 1.0,
    tol: float = 1e-12,
    max_iter: int = 1_000_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Q* (S, A) and V* (S,) of the Lagrangian reward; Q* = 0 at terminal states."""
    r_enter = terminal_rewards(model, step_cost, goal_reward, eta)
    safe = model.kind == CELL_SAFE
    # Expected immediate reward of (s, a) and the successor weights of safe successors.
    r_sa = np.sum(model.prob * r_enter[model.next_state], axis=2)
    cont = model.prob * safe[model.next_state] * gamma
    v = np.zeros(model.kind.shape)
    for _ in range(max_iter):
        q = r_sa + np.sum(cont * v[model.next_state], axis=2)
        q[~safe] = 0.0
        v_new = q.max(axis=1)
        if np.max(np.abs(v_new - v)) < tol:
            v = v_new
            break
        v = v_new
    else:
        raise RuntimeError(f"value iteration did not converge in {max_iter} sweeps")
    q = r_sa + np.sum(cont * v[model.next_state], axis=2)
    q[~safe] = 0.0
    return q, q.max(axis=1)


def policy_matrix(policy: np.ndarray, n_actions: int) -> np.ndarray:
    """(S,) actions -> (S, A) one-hot probabilities; (S, A) probabilities pass through."""
    policy = np.asarray(policy)
    if policy.ndim == 2:
        return policy.astype(float)
    pi = np.zeros((policy.shape[0], n_actions))
    pi[np.arange(policy.shape[0]), policy] = 1.0
    return pi


def chain(model: GridModel, policy: np.ndarray):
    """Sparse transition matrix P_pi[s, s'] of the policy (terminal rows zero: absorbing)."""
    import scipy.sparse as sp  # imported here to keep CLI start-up fast

    n_states, n_actions, n_out = model.next_state.shape
    pi = policy_matrix(policy, n_actions)
    w = pi[:, :, None] * model.prob
    w[model.kind != CELL_SAFE] = 0.0
    rows = np.broadcast_to(np.arange(n_states)[:, None, None], w.shape)
    return sp.csr_matrix((w.ravel(), (rows.ravel(), model.next_state.ravel())), shape=(n_states, n_states))


class PolicyEval(NamedTuple):
    """Per-state exact values of a policy: shapes (S,)."""

    p_fail: np.ndarray
    p_goal: np.ndarray
    steps: np.ndarray  # expected steps to termination (inf where it may never terminate)

    def travel_return(self, step_cost: float, goal_reward: float) -> np.ndarray:
        """E[-lambda * steps + R^G * 1{goal}]; -inf where steps are infinite and lambda > 0."""
        with np.errstate(invalid="ignore"):
            cost = np.where(np.isinf(self.steps) & (step_cost == 0), 0.0, step_cost * self.steps)
        return -cost + goal_reward * self.p_goal


def evaluate_policy(model: GridModel, policy: np.ndarray) -> PolicyEval:
    """Exact P_fail, P_goal and expected steps from every state (untruncated episodes)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    P = chain(model, policy)
    safe = model.kind == CELL_SAFE
    # States from which some terminal state is reachable.
    reach = ~safe
    Pb = (P > 0).astype(np.int8).tocsr()
    while True:
        new = reach | (Pb @ reach.astype(np.int8) > 0)
        if np.array_equal(new, reach):
            break
        reach = new
    T = np.flatnonzero(safe & reach)
    p_fail = (~safe & (model.kind == CELL_UNSAFE)).astype(float)
    p_goal = (model.kind == CELL_GOAL).astype(float)
    steps = np.where(safe, np.inf, 0.0)
    if T.size:
        A = sp.identity(T.size, format="csc") - P[T][:, T].tocsc()
        to_unsafe = np.asarray(P[T][:, model.kind == CELL_UNSAFE].sum(axis=1)).ravel()
        to_goal = np.asarray(P[T][:, model.kind == CELL_GOAL].sum(axis=1)).ravel()
        lu = spla.splu(A)
        p_fail[T] = lu.solve(to_unsafe)
        p_goal[T] = lu.solve(to_goal)
        absorbed = p_fail[T] + p_goal[T]
        sure = np.zeros(model.kind.shape, dtype=bool)
        sure[T] = absorbed > 1.0 - 1e-9
        if sure.any():
            S_ = np.flatnonzero(sure)
            # States that terminate surely only lead to states that terminate surely.
            A2 = sp.identity(S_.size, format="csc") - P[S_][:, S_].tocsc()
            steps[S_] = spla.spsolve(A2, np.ones(S_.size))
    return PolicyEval(p_fail, p_goal, steps)


def evaluate_policy_horizon(model: GridModel, policy: np.ndarray, horizon: int) -> tuple[float, float, float]:
    """From the start: P(unsafe within horizon), P(goal within horizon), P(still running)."""
    P = chain(model, policy).T.tocsr()
    dist = np.zeros(model.kind.shape)
    dist[model.start] = 1.0
    unsafe = model.kind == CELL_UNSAFE
    goal = model.kind == CELL_GOAL
    p_fail = p_goal = 0.0
    for _ in range(horizon):
        dist = P @ dist
        p_fail += dist[unsafe].sum()
        p_goal += dist[goal].sum()
        dist[~(model.kind == CELL_SAFE)] = 0.0
    return float(p_fail), float(p_goal), float(dist.sum())
