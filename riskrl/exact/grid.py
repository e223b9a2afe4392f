"""Exact dynamic programming on a grid model (or any finite model with the same arrays).

* ``value_iteration``: Q* and V* of the Lagrangian reward of eq. (10) for one eta (Numba sweeps).
* ``policy_iteration``: the same optimum from a surely terminating start policy, each step an
  exact policy evaluation; started from a neighbouring eta's policy it needs one or two
  (``breakpoints.GridSolver``). Value iteration stops when no value moves by 1e-12 in a sweep,
  which on large maps leaves its values up to ~1e-8 from the fixed point; policy iteration's
  are exact up to the linear solve.
* ``evaluate_policy``: exact P_fail, P_goal and expected steps of a (possibly randomised)
  stationary policy from every state, as an absorbing Markov chain (one sparse LU).
* ``evaluate_policy_horizon``: P_fail, P_goal, P_timeout and expected steps within a step cap
  (the kernels' ``max_steps``).
* ``visits`` (the occupancy measure from I), ``reachable`` (states visited from I),
  ``terminates_possibly`` (states from which a terminal state is reachable).

The model's sparse structure is used throughout: each (s, a) has K successors
(``next_state`` (S, A, K), ``prob``); no dense S x S matrix is formed.

A policy that, from some state, never terminates with positive probability has infinite
expected steps there (travel return -inf when lambda > 0); its P_fail counts only the mass
that does reach an unsafe state.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from riskrl.base.jit import jit
from riskrl.envs.finite import FiniteModel, start_probs, start_vector
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, CELL_UNSAFE, GridModel
from riskrl.exact import topological
from riskrl.exact.topological import evaluate_deterministic

# evaluate_policy: SuperLU's COLAMD column order up to this many states, the natural order above.
COLAMD_MAX_STATES = 2000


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
    """Q* (S, A) and V* (S,) of the Lagrangian reward; Q* = 0 at terminal states.

    Synchronous (Jacobi) sweeps from V = 0 until no value moves by ``tol``; the kernel does the
    arithmetic of the NumPy reference (``tests/naive.py``) in the same order, so the result is
    bit-identical to it.
    """
    r_sa, cont, safe = _bellman_arrays(model, step_cost, goal_reward, eta, gamma)
    v = np.zeros(model.kind.shape)
    if _value_sweeps(model.next_state, cont, r_sa, safe, v, float(tol), int(max_iter)) < 0:
        raise RuntimeError(f"value iteration did not converge in {max_iter} sweeps")
    q = np.empty(r_sa.shape)
    _q_values(model.next_state, cont, r_sa, safe, v, q)
    return q, q.max(axis=1)


def _bellman_arrays(
    model: GridModel, step_cost: float, goal_reward: float, eta: float, gamma: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Expected immediate reward r_sa (S, A), safe-successor weights cont (S, A, K), safe (S,)."""
    r_enter = terminal_rewards(model, step_cost, goal_reward, eta)
    safe = model.kind == CELL_SAFE
    r_sa = np.empty(model.next_state.shape[:2])
    cont = np.empty(model.next_state.shape)
    _bellman_kernel(model.next_state, model.prob, safe, r_enter, float(gamma), r_sa, cont)
    return r_sa, cont, safe


@jit
def _bellman_kernel(next_state, prob, safe, r_enter, gamma, r_sa, cont):
    """``r_sa = sum(prob * r_enter[next], axis=2)`` and ``cont = prob * safe[next] * gamma`` in
    place, with NumPy's arithmetic in its order (``((x0 + x1) + x2)``, as ``_value_sweeps``):
    bit-identical to those expressions, without their (S, A, K) temporaries."""
    n_states, n_actions, n_out = next_state.shape
    for s in range(n_states):
        for a in range(n_actions):
            t = next_state[s, a, 0]
            acc = prob[s, a, 0] * r_enter[t]
            cont[s, a, 0] = prob[s, a, 0] * (1.0 if safe[t] else 0.0) * gamma
            for k in range(1, n_out):
                t = next_state[s, a, k]
                acc += prob[s, a, k] * r_enter[t]
                cont[s, a, k] = prob[s, a, k] * (1.0 if safe[t] else 0.0) * gamma
            r_sa[s, a] = acc


@jit
def _value_sweeps(next_state, cont, r_sa, safe, v, tol, max_iter):
    """Jacobi sweeps of the Bellman optimality operator on v (S,) in place; sweeps done, or -1.

    Per (s, a): ``r_sa + ((c0 v0 + c1 v1) + c2 v2)``, NumPy's order of ``sum(axis=2)``; the stop
    test is NumPy's ``max|v_new - v| < tol`` (a NaN difference never stops).
    """
    n_states, n_actions, n_out = next_state.shape
    v_new = np.empty(n_states)
    for sweep in range(max_iter):
        diff = 0.0
        for s in range(n_states):
            best = 0.0
            if safe[s]:
                best = -np.inf
                for a in range(n_actions):
                    acc = cont[s, a, 0] * v[next_state[s, a, 0]]
                    for k in range(1, n_out):
                        acc += cont[s, a, k] * v[next_state[s, a, k]]
                    x = r_sa[s, a] + acc
                    if (x > best) | (x != x):
                        best = x
            v_new[s] = best
            d = abs(best - v[s])
            if not d <= diff:
                diff = d
        v[:] = v_new
        if diff < tol:
            return sweep + 1
    return -1


def lagrangian_q(
    model: GridModel, step_cost: float, goal_reward: float, eta: float, values: np.ndarray
) -> np.ndarray:
    """Q (S, A) of the Lagrangian reward at eta from state values V (S,) (one Bellman backup)."""
    r_sa, cont, safe = _bellman_arrays(model, step_cost, goal_reward, eta)
    q = np.empty(r_sa.shape)
    _q_values(model.next_state, cont, r_sa, safe, values, q)
    return q


@jit
def _q_values(next_state, cont, r_sa, safe, v, q):
    """q (S, A) = r_sa + sum_k cont v[next] (NumPy's order), 0 at terminal states."""
    n_states, n_actions, n_out = next_state.shape
    for s in range(n_states):
        for a in range(n_actions):
            if safe[s]:
                acc = cont[s, a, 0] * v[next_state[s, a, 0]]
                for k in range(1, n_out):
                    acc += cont[s, a, k] * v[next_state[s, a, k]]
                q[s, a] = r_sa[s, a] + acc
            else:
                q[s, a] = 0.0


def policy_iteration(
    model: GridModel,
    step_cost: float,
    goal_reward: float,
    eta: float,
    policy: np.ndarray,
    values: np.ndarray | None = None,
    tie_tol: float = 1e-9,
    max_iter: int = 50,
) -> tuple[np.ndarray, np.ndarray, PolicyEval] | None:
    """Policy iteration for the Lagrangian reward (gamma = 1) from a surely terminating policy.

    policy: (S,) start actions. values: (S,) values at this eta to improve on first, instead of
    evaluating the start policy: its own, or the pointwise maximum of several policies' values
    with ``policy`` the one switching between them (in each state the action of the policy
    attaining the maximum); either way the first greedy step beats every one of them. The first
    step is a full greedy step (the tie rule of ``breakpoints.greedy``). After it, each
    step evaluates the policy exactly (``evaluate_policy``) and switches a state only where its
    action is worse than the best by more than ``tie_tol`` (relative; to the tie rule's action),
    so every switch is a strict improvement and the iteration cannot cycle; at the end every
    action is within ``tie_tol`` of the best, as in value iteration's greedy policy.

    Returns the final policy, its Q (S, A) -- Q* up to rounding -- and its evaluation; None when
    an iterate may not terminate from some state or ``max_iter`` steps do not converge (the
    caller then uses value iteration). Needs ``step_cost > 0``, which keeps improved policies
    surely terminating.
    """
    r_sa, cont, safe = _bellman_arrays(model, step_cost, goal_reward, eta)
    policy = np.array(policy, dtype=np.int64)
    q = np.empty(r_sa.shape)
    ev = None
    for step in range(max_iter):
        if values is None:
            ev = evaluate_policy(model, policy)
            values = lagrangian_values(ev, step_cost, goal_reward, eta, safe)
            if values is None:
                return None
        _q_values(model.next_state, cont, r_sa, safe, values, q)
        switched = _retie(q, policy, safe, tie_tol, step > 0)  # the first step re-ties every state
        if switched == 0 and ev is not None:
            return policy, q, ev
        values = None
    return None


@jit
def _retie(q, policy, safe, tie_tol, keep_within):
    """policy (S,) in place := the tie rule's action (the lowest index within
    ``tie_tol * max(1, |best|)`` of the best) in every safe state; with ``keep_within`` a state
    whose current action is within that margin keeps it (policy improvement). Returns the number
    of states changed."""
    n_states, n_actions = q.shape
    switched = 0
    for s in range(n_states):
        if safe[s]:
            best = q[s, 0]
            for a in range(1, n_actions):
                best = max(best, q[s, a])
            floor = best - tie_tol * max(1.0, abs(best))
            if keep_within and q[s, policy[s]] >= floor:
                continue
            a = 0
            while q[s, a] < floor:
                a += 1
            if a != policy[s]:
                policy[s] = a
                switched += 1
    return switched


def lagrangian_values(
    ev: PolicyEval, step_cost: float, goal_reward: float, eta: float, safe: np.ndarray
) -> np.ndarray | None:
    """V (S,) of the Lagrangian reward from an evaluation: J - eta * P_fail, 0 at terminal
    states (value iteration's convention); None if some state may never terminate."""
    if not np.all(np.isfinite(ev.steps)):
        return None
    return np.where(safe, ev.travel_return(step_cost, goal_reward) - eta * ev.p_fail, 0.0)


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
    """Exact P_fail, P_goal and expected steps from every state (untruncated episodes).

    One sparse LU factorisation (SuperLU) of ``I - P_pi`` on the states that can terminate,
    solved for the three right-hand sides. The system is assembled by a kernel
    (``_absorbing_system``) with the values, order and rounding of the SciPy expression
    ``identity - chain(model, policy)[T][:, T]`` (``tests/naive.py``). Up to
    ``COLAMD_MAX_STATES`` states SuperLU reorders columns by COLAMD, as before, and the result
    is bit-identical to the reference; above, it keeps the natural (row-major) order, in which
    a grid policy's ``I - P_pi`` is nearly banded and factors in half the time (values then
    differ from COLAMD's in the last bits, ~1e-14).
    """
    if isinstance(model, FiniteModel) and np.ndim(policy) == 1:  # one pass in topological order
        p_fail, p_goal, steps, solved = evaluate_deterministic(
            model.next_state,
            model.prob,
            np.asarray(policy, dtype=np.int64),
            model.kind,
            topological.MAX_BLOCK,
        )
        if solved:
            return PolicyEval(p_fail, p_goal, steps)

    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    n_states, n_actions, n_out = model.next_state.shape
    pi = policy_matrix(policy, n_actions)
    safe = model.kind == CELL_SAFE
    reach = np.empty(n_states, dtype=np.bool_)
    _reaches_terminal(model.next_state, model.prob, pi, safe, reach)
    T = np.flatnonzero(safe & reach)
    p_fail = (~safe & (model.kind == CELL_UNSAFE)).astype(float)
    p_goal = (model.kind == CELL_GOAL).astype(float)
    steps = np.where(safe, np.inf, 0.0)
    if T.size:
        if n_actions * n_out <= 16:  # SciPy's sort of a row's entries is then stable
            A, to_unsafe, to_goal = _absorbing_matrix(model, pi, T)
        else:
            P = chain(model, policy)
            PT = P[T]
            A = sp.identity(T.size, format="csc") - PT[:, T].tocsc()
            to_unsafe = np.asarray(PT[:, model.kind == CELL_UNSAFE].sum(axis=1)).ravel()
            to_goal = np.asarray(PT[:, model.kind == CELL_GOAL].sum(axis=1)).ravel()
        lu = spla.splu(A, permc_spec="COLAMD" if T.size <= COLAMD_MAX_STATES else "NATURAL")
        p_fail[T] = lu.solve(to_unsafe)
        p_goal[T] = lu.solve(to_goal)
        absorbed = p_fail[T] + p_goal[T]
        sure = np.zeros(model.kind.shape, dtype=bool)
        sure[T] = absorbed > 1.0 - 1e-9
        if sure[T].all():
            # The usual case: the same matrix (with COLAMD, splu's solve equals spsolve's bit
            # for bit).
            steps[T] = lu.solve(np.ones(T.size))
        elif sure.any():
            S_ = np.flatnonzero(sure)
            # States that terminate surely only lead to states that terminate surely.
            P = chain(model, policy)
            A2 = sp.identity(S_.size, format="csc") - P[S_][:, S_].tocsc()
            steps[S_] = spla.spsolve(A2, np.ones(S_.size))
    return PolicyEval(p_fail, p_goal, steps)


def _absorbing_matrix(model: GridModel, pi: np.ndarray, T: np.ndarray):
    """``I - P_TT`` (CSC) and the one-step absorption vectors into unsafe / goal states."""
    import scipy.sparse as sp

    n_states, n_actions, n_out = model.next_state.shape
    pos = np.full(n_states, -1, dtype=np.int64)
    pos[T] = np.arange(T.size)
    width = n_actions * n_out + 1
    indptr = np.zeros(T.size + 1, dtype=np.int64)
    indices = np.empty(T.size * width, dtype=np.int64)
    data = np.empty(T.size * width)
    to_unsafe, to_goal = np.empty(T.size), np.empty(T.size)
    _absorbing_system(
        model.next_state, model.prob, pi, model.kind, T, pos, indptr, indices, data, to_unsafe, to_goal
    )
    nnz = indptr[-1]
    csr = sp.csr_matrix(
        (data[:nnz], indices[:nnz].astype(np.int32), indptr.astype(np.int32)), shape=(T.size, T.size)
    )
    return csr.tocsc(), to_unsafe, to_goal


@jit
def _absorbing_system(next_state, prob, pi, kind, rows, pos, indptr, indices, data, to_unsafe, to_goal):
    """Rows of ``I - P_TT`` in CSR (sorted columns, zeros dropped) and P(unsafe), P(goal) per row.

    SciPy's arithmetic, step by step: the chain's row holds ``pi[s, a] * prob[s, a, k]`` for
    every (a, k) in that order, explicit zeros included; it is sorted by column (stably) and
    duplicates are summed left to right; ``identity - P`` stores ``1 - v`` on the diagonal and
    ``0 - v`` elsewhere, dropping zero results; the absorption vectors are ``np.add.reduceat``
    over a row's unsafe (goal) entries in column order (``_reduce_sum``).
    """
    n_actions, n_out = next_state.shape[1], next_state.shape[2]
    m = n_actions * n_out
    cols = np.empty(m, dtype=np.int64)
    vals = np.empty(m)
    unsafe_vals = np.empty(m)
    goal_vals = np.empty(m)
    nnz = 0
    for i in range(rows.size):
        s = rows[i]
        n = 0
        for a in range(n_actions):  # insertion sort by column: stable, as SciPy's for <= 16
            for k in range(n_out):
                c = next_state[s, a, k]
                v = pi[s, a] * prob[s, a, k]
                j = n
                while j > 0 and cols[j - 1] > c:
                    cols[j] = cols[j - 1]
                    vals[j] = vals[j - 1]
                    j -= 1
                cols[j] = c
                vals[j] = v
                n += 1
        n_unsafe = 0
        n_goal = 0
        diag_done = False
        j = 0
        while j < n:
            c = cols[j]
            v = vals[j]
            j += 1
            while j < n and cols[j] == c:
                v += vals[j]
                j += 1
            if kind[c] == 1:  # CELL_UNSAFE
                unsafe_vals[n_unsafe] = v
                n_unsafe += 1
            elif kind[c] == 2:  # CELL_GOAL
                goal_vals[n_goal] = v
                n_goal += 1
            t = pos[c]
            if t < 0:
                continue
            if not diag_done and t > i:
                indices[nnz] = i
                data[nnz] = 1.0
                nnz += 1
                diag_done = True
            x = (1.0 - v) if t == i else (0.0 - v)
            if t == i:
                diag_done = True
            if x != 0.0:
                indices[nnz] = t
                data[nnz] = x
                nnz += 1
        if not diag_done:
            indices[nnz] = i
            data[nnz] = 1.0
            nnz += 1
        to_unsafe[i] = _reduce_sum(unsafe_vals, n_unsafe)
        to_goal[i] = _reduce_sum(goal_vals, n_goal)
        indptr[i + 1] = nnz


@jit
def _reduce_sum(x, n):
    """``np.add.reduce(x[:n])`` bit for bit: ``x[0] + pairwise_sum(x[1:n])`` (NumPy's reduction
    loop), the pairwise sum sequential from 0 below 8 terms, else 8 strided accumulators."""
    if n == 0:
        return 0.0
    m = n - 1
    if m < 8:
        rest = 0.0
        for i in range(1, n):
            rest += x[i]
        return x[0] + rest
    r = np.empty(8)
    for j in range(8):
        r[j] = x[1 + j]
    i = 8
    while i < m - m % 8:
        for j in range(8):
            r[j] += x[1 + i + j]
        i += 8
    rest = (r[0] + r[1] + (r[2] + r[3])) + (r[4] + r[5] + (r[6] + r[7]))
    while i < m:
        rest += x[1 + i]
        i += 1
    return x[0] + rest


def terminates_possibly(model: GridModel, policy: np.ndarray) -> np.ndarray:
    """(S,) bool: from s, the policy reaches a terminal state with positive probability.

    Terminal states count as reached. A policy terminates surely from every state iff this is
    all True (finite chain).
    """
    pi = policy_matrix(policy, model.next_state.shape[1])
    reach = np.empty(model.kind.shape, dtype=np.bool_)
    _reaches_terminal(model.next_state, model.prob, pi, model.kind == CELL_SAFE, reach)
    return reach


@jit
def _reaches_terminal(next_state, prob, pi, safe, reach):
    """Backward breadth-first search from the terminal states over the edges of the chain.

    Edge s -> s' for a safe s with pi[s, a] > 0 and prob[s, a, k] > 0 (s' = next_state[s, a, k]).
    """
    n_states, n_actions, n_out = next_state.shape
    start = np.zeros(n_states + 1, dtype=np.int64)  # predecessor lists, CSR by successor
    for s in range(n_states):
        if safe[s]:
            for a in range(n_actions):
                if pi[s, a] > 0.0:
                    for k in range(n_out):
                        if prob[s, a, k] > 0.0:
                            start[next_state[s, a, k] + 1] += 1
    for t in range(n_states):
        start[t + 1] += start[t]
    fill = start[:-1].copy()
    pred = np.empty(start[n_states], dtype=np.int64)
    for s in range(n_states):
        if safe[s]:
            for a in range(n_actions):
                if pi[s, a] > 0.0:
                    for k in range(n_out):
                        if prob[s, a, k] > 0.0:
                            t = next_state[s, a, k]
                            pred[fill[t]] = s
                            fill[t] += 1
    queue = np.empty(n_states, dtype=np.int64)
    n_queued = 0
    for s in range(n_states):
        reach[s] = not safe[s]
        if reach[s]:
            queue[n_queued] = s
            n_queued += 1
    head = 0
    while head < n_queued:
        t = queue[head]
        head += 1
        for i in range(start[t], start[t + 1]):
            s = pred[i]
            if not reach[s]:
                reach[s] = True
                queue[n_queued] = s
                n_queued += 1


def visits(model: GridModel, policy: np.ndarray) -> np.ndarray:
    """(S,) expected visits of each state from the start under a deterministic policy that
    terminates surely from every state (0 at terminal states): ``(I - P_pi)^T x = e_I``, the
    occupancy measure of the flow equations in ``exact.lp``."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    policy = np.asarray(policy)
    if not terminates_possibly(model, policy).all():
        raise ValueError("visits: the policy may never terminate from some state")
    safe = model.kind == CELL_SAFE
    states = np.flatnonzero(safe)
    index = np.full(safe.size, -1)
    index[states] = np.arange(states.size)
    succ = model.next_state[states, policy[states]]  # (T, K)
    weight = model.prob[states, policy[states]]
    keep = safe[succ]
    rows = np.broadcast_to(np.arange(states.size)[:, None], succ.shape)[keep]
    p_tt = sp.csc_matrix((weight[keep], (rows, index[succ[keep]])), shape=(states.size, states.size))
    e_start = start_vector(model)[states]
    x = np.zeros(safe.size)
    a = sp.identity(states.size, format="csc") - p_tt
    x[states] = spla.splu(a, permc_spec="NATURAL").solve(e_start, trans="T")
    return x


def reachable(model: GridModel, policy: np.ndarray) -> np.ndarray:
    """(S,) bool: states the deterministic policy visits from the start with positive probability."""
    out = np.zeros(model.kind.shape, dtype=np.bool_)
    _reachable(
        model.next_state,
        model.prob,
        np.asarray(policy, dtype=np.int64),
        model.kind == CELL_SAFE,
        start_probs(model)[0],
        out,
    )
    return out


@jit
def _reachable(next_state, prob, policy, safe, starts, out):
    """Forward depth-first search from the start states along the policy's transitions."""
    n_out = next_state.shape[2]
    stack = np.empty(safe.size, dtype=np.int64)
    top = 0
    for s in starts:
        if not out[s]:
            out[s] = True
            stack[top] = s
            top += 1
    while top > 0:
        top -= 1
        s = stack[top]
        if safe[s]:
            for k in range(n_out):
                t = next_state[s, policy[s], k]
                if prob[s, policy[s], k] > 0.0 and not out[t]:
                    out[t] = True
                    stack[top] = t
                    top += 1


def evaluate_policy_horizon(
    model: GridModel, policy: np.ndarray, horizon: int
) -> tuple[float, float, float, float]:
    """From the start, within ``horizon`` steps (the Monte Carlo event): P(unsafe), P(goal),
    P(still running) = P_timeout, and E[min(T, horizon)], the expected steps of a capped episode."""
    P = chain(model, policy).T.tocsr()
    dist = start_vector(model)
    unsafe = model.kind == CELL_UNSAFE
    goal = model.kind == CELL_GOAL
    p_fail = p_goal = steps = 0.0
    for _ in range(horizon):
        steps += dist.sum()  # P(T > t): the mass still running takes step t + 1
        dist = P @ dist
        p_fail += dist[unsafe].sum()
        p_goal += dist[goal].sum()
        dist[~(model.kind == CELL_SAFE)] = 0.0
    return float(p_fail), float(p_goal), float(dist.sum()), float(steps)
