"""Robust evaluation and control when the transition probabilities are known only to intervals.

An interval model (IMDP; bounded-parameter MDP) gives, per (s, a) and successor slot k, bounds
``prob_low[s, a, k] <= P(next_state[s, a, k] | s, a) <= prob_high[s, a, k]``; the true row is some
point of the polytope {x : low <= x <= high, sum x = 1}. "Nature" picks that point, possibly a
different one in every state and at every visit (the (s, a)-rectangular uncertainty of Givan,
Leach & Dean 2000, "Bounded-parameter Markov decision processes", Artificial Intelligence 122;
Nilim & El Ghaoui 2005; Iyengar 2005). For reachability and total-reward objectives a memoryless
choice of a vertex per (s, a) is optimal for nature, so the extreme values solve the interval
Bellman equations

    V_max(s) = max_{x in P(s, pi(s))} sum_k x_k V_max(next_k)      (worst case P_fail)
    V_min(s) = min_{x in P(s, pi(s))} sum_k x_k V_min(next_k)      (best case P_fail)

with V = 1 at unsafe states and 0 at goals. The inner problem is a fractional knapsack: start
from x = low, then give the remaining mass 1 - sum(low) to the successors in decreasing (for the
max; increasing for the min) order of value, each up to its upper bound -- O(K log K) per
(s, a) (Givan et al. 2000; the order-based step of interval iteration in Haddad & Monmege 2018,
"Interval iteration algorithm for MDPs and IMDPs", Theoretical Computer Science 735, as in the
interval-MDP engines of model checkers such as PRISM and Storm). Bounds need not be tight: the
greedy step is optimal for any bounds with sum(low) <= 1 <= sum(high).

Solution (``robust_evaluate``): interval value iteration from below (V = 0 on safe states),
which converges to the least fixed point, i.e. the optimum (Haddad & Monmege 2018); then
nature's greedy vertex is fixed and its Markov chain solved exactly (``exact.grid.
evaluate_policy``, one sparse LU). For the max, greedy choices can tie with staying in a cycle
that never fails; so the choice is improved where a backup of the exact values gains (policy
iteration for nature) until the exact values are a fixed point of the max operator to ``tol``.
An achievable value that is a fixed point is the optimum (achievable: <= V_max; a fixed point:
>= the least fixed point V_max). For the min, a choice greedy for the least fixed point is
optimal (its chain's least fixed point is <= V_min), and the value-iteration values from below
bracket it (``RobustEval.gap``).

The grid's slip model (``slip_intervals``) is a one-parameter family: intended successor with
probability p, the K - 1 slips with (1 - p) / (K - 1) each. ``success_prob in [p_lo, p_hi]``
gives intervals [p_lo, p_hi] for the intended slot and [(1 - p_hi), (1 - p_lo)] / (K - 1) for
each slip. That *interval relaxation* is larger than the family: it allows unequal slips, and a
different p in every state. Its worst case is therefore an upper bound (its best case a lower
bound) on the worst (best) case over the family; ``parametric_p_fail`` computes the family's own
extremes exactly (one p shared by every state, evaluated over a grid of p) for comparison.

``robust_value_iteration``: the robust-optimal policy for one eta, value iteration of the
Lagrangian reward (-lambda per step, +R^G on entering a goal, -eta on entering an unsafe state)
with nature minimising: V(s) = max_a min_{x in P(s, a)} sum_k x_k (r(next_k) + gamma V(next_k)).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from riskrl.base.jit import jit
from riskrl.envs.finite import FiniteModel, cumulative, start_value
from riskrl.envs.grid import CELL_SAFE, CELL_UNSAFE, GridModel
from riskrl.exact.grid import evaluate_policy, terminal_rewards

# A row's probabilities may miss the polytope {low <= x <= high, sum x = 1} by this much.
INTERVAL_TOL = 1e-9
# Nature's improvement steps (``robust_evaluate``) before giving up.
MAX_IMPROVE = 100


class IntervalModel(NamedTuple):
    """A finite model whose transition probabilities lie in intervals.

    next_state: (S, A, K) int64, the successor slots (as in ``GridModel``).
    prob_low:   (S, A, K) float64, lower bounds on each slot's probability.
    prob_high:  (S, A, K) float64, upper bounds.
    model:      the nominal model (kind, start, a point of the intervals as ``prob``); its
                ``prob`` is replaced by nature's choice when a chain is solved exactly.
    """

    next_state: np.ndarray
    prob_low: np.ndarray
    prob_high: np.ndarray
    model: GridModel | FiniteModel

    @property
    def kind(self) -> np.ndarray:
        return self.model.kind


def interval_model(model: GridModel | FiniteModel, prob_low, prob_high) -> IntervalModel:
    """An ``IntervalModel`` over ``model``'s successor slots; ValueError (one line, naming the
    array and index) if the bounds are not probabilities, low > high, or some safe (s, a) has
    an empty polytope (sum(low) > 1 or sum(high) < 1)."""
    low = np.ascontiguousarray(prob_low, dtype=np.float64)
    high = np.ascontiguousarray(prob_high, dtype=np.float64)
    shape = model.next_state.shape
    for name, arr in (("prob_low", low), ("prob_high", high)):
        if arr.shape != shape:
            raise ValueError(f"{name}: shape {arr.shape} differs from next_state's {shape}")
        bad = ~((arr >= 0) & (arr <= 1))
        if bad.any():
            s, a, k = np.argwhere(bad)[0]
            raise ValueError(f"{name}[{s}, {a}, {k}]: {arr[s, a, k]} is not a probability")
    bad = low > high
    if bad.any():
        s, a, k = np.argwhere(bad)[0]
        raise ValueError(f"prob_low[{s}, {a}, {k}]: {low[s, a, k]} exceeds prob_high ({high[s, a, k]})")
    safe = (model.kind == CELL_SAFE)[:, None]
    for name, sums, off in (
        ("prob_low", low.sum(axis=2), lambda x: x > 1 + INTERVAL_TOL),
        ("prob_high", high.sum(axis=2), lambda x: x < 1 - INTERVAL_TOL),
    ):
        empty = safe & off(sums)
        if empty.any():
            s, a = np.argwhere(empty)[0]
            raise ValueError(
                f"{name}[{s}, {a}]: sums to {sums[s, a]!r}, so no row in the intervals sums to 1"
            )
    return IntervalModel(np.ascontiguousarray(model.next_state, dtype=np.int64), low, high, model)


def slip_intervals(model: GridModel | FiniteModel, success_low: float, success_high: float) -> IntervalModel:
    """The interval relaxation of ``success_prob in [success_low, success_high]`` for a slip
    model: slot 0 of every (s, a) is the intended successor, slots 1..K-1 the slips, sharing
    1 - success_prob equally (``envs.grid.build_grid``). ValueError if ``model`` is not of
    that form (for some success probability of its own) or the range is not in [0, 1]."""
    if not 0.0 <= success_low <= success_high <= 1.0:
        raise ValueError(f"success_prob: need 0 <= low <= high <= 1, got [{success_low}, {success_high}]")
    _check_slip_model(model)
    n_out = model.next_state.shape[2]
    low = np.empty(model.next_state.shape)
    high = np.empty(model.next_state.shape)
    low[..., 0], high[..., 0] = success_low, success_high
    low[..., 1:] = (1.0 - success_high) / (n_out - 1)
    high[..., 1:] = (1.0 - success_low) / (n_out - 1)
    return interval_model(model, low, high)


def slip_model(model: GridModel | FiniteModel, success_prob: float) -> GridModel | FiniteModel:
    """The slip model with every (s, a) at ``success_prob`` (slot 0 intended, the rest slips)."""
    _check_slip_model(model)
    n_out = model.next_state.shape[2]
    row = np.array([success_prob] + [(1.0 - success_prob) / (n_out - 1)] * (n_out - 1))
    prob = np.broadcast_to(row, model.next_state.shape).copy()
    return model._replace(prob=prob, cdf=cumulative(prob))


def _check_slip_model(model: GridModel | FiniteModel) -> None:
    n_out = model.next_state.shape[2]
    if n_out < 2:
        raise ValueError("slip model: needs at least 2 successor slots (the intended one and a slip)")
    safe = model.kind == CELL_SAFE
    p = model.prob[safe]
    if not np.allclose(p[..., 1:], (1.0 - p[..., :1]) / (n_out - 1), rtol=0, atol=1e-12):
        raise ValueError("slip model: slots 1..K-1 must share 1 - prob[..., 0] equally in every safe row")


class RobustEval(NamedTuple):
    """Worst and best case P_fail of a policy over an interval model; shapes (S,) / (S, K).

    p_fail_worst, p_fail_best: (S,) per state (1 at unsafe states, 0 at goals).
    start_worst, start_best: from the start (its distribution, for a ``FiniteModel``).
    worst_prob, best_prob: (S, K) nature's choice of the policy's row in each safe state (a
    vertex of the polytope), whose chain has these P_fail exactly (terminal rows: unused).
    residual: max |T(V) - V| over both, the Bellman residual of the exact values.
    gap: max |exact - value iteration| over both (value iteration stops at ``tol`` per sweep;
    from below, so for the min it and the exact values bracket the optimum).
    sweeps: value-iteration sweeps (max and min together).
    """

    p_fail_worst: np.ndarray
    p_fail_best: np.ndarray
    start_worst: float
    start_best: float
    worst_prob: np.ndarray
    best_prob: np.ndarray
    residual: float
    gap: float
    sweeps: int


def robust_evaluate(
    imodel: IntervalModel, policy: np.ndarray, tol: float = 1e-12, max_iter: int = 1_000_000
) -> RobustEval:
    """Worst- and best-case P_fail of a deterministic ``policy`` (S,) over ``imodel``.

    Interval value iteration, then exact solution of nature's chain, improved until its values
    are a fixed point (module docstring). RuntimeError if value iteration needs more than
    ``max_iter`` sweeps or the exact values miss the fixed point by more than max(1e3 tol, 1e-9).
    """
    policy = np.asarray(policy, dtype=np.int64)
    n_states = imodel.kind.shape[0]
    if policy.shape != (n_states,):
        raise ValueError(f"policy: must be ({n_states},) actions, got shape {policy.shape}")
    if policy.min() < 0 or policy.max() >= imodel.next_state.shape[1]:
        raise ValueError(f"policy: actions must be in 0..{imodel.next_state.shape[1] - 1}")
    safe = imodel.kind == CELL_SAFE
    results, sweeps = [], 0
    for sign in (1.0, -1.0):
        v = (imodel.kind == CELL_UNSAFE).astype(float)
        done = _interval_sweeps(
            imodel.next_state,
            imodel.prob_low,
            imodel.prob_high,
            policy,
            safe,
            v,
            sign,
            float(tol),
            int(max_iter),
        )
        if done < 0:
            raise RuntimeError(f"interval value iteration did not converge in {max_iter} sweeps")
        sweeps += done
        results.append(_exact_choice(imodel, policy, safe, v, sign, tol))
    (worst, worst_prob, res_max, gap_max), (best, best_prob, res_min, gap_min) = results
    model = imodel.model
    return RobustEval(
        worst, best, start_value(model, worst), start_value(model, best), worst_prob, best_prob,
        max(res_max, res_min), max(gap_max, gap_min), sweeps,
    )  # fmt: skip


def _exact_choice(imodel: IntervalModel, policy, safe, v_iter, sign, tol):
    """Nature's vertex, greedy for the value-iteration values, improved where a backup of its
    exact P_fail gains by more than ``tol`` (policy iteration for nature, which only improves:
    the old values are a pre-fixed point of the new choice's operator); stops when none does.
    Returns (exact values, choice, residual, gap to the value-iteration values)."""
    choice = np.empty((safe.size, imodel.next_state.shape[2]))
    backup = np.empty(safe.size)
    args = (imodel.next_state, imodel.prob_low, imodel.prob_high, policy, safe)
    _interval_backup(*args, v_iter, sign, backup, choice)
    new_choice = np.empty_like(choice)
    for _ in range(MAX_IMPROVE):
        exact = _chain_p_fail(imodel, policy, choice)
        _interval_backup(*args, exact, sign, backup, new_choice)
        improve = safe & (sign * (backup - exact) > tol)
        if not improve.any():
            residual = float(np.max(np.abs(backup - exact)[safe], initial=0.0))
            gap = float(np.max(np.abs(exact - v_iter)[safe], initial=0.0))
            if residual > max(1e3 * tol, 1e-9):
                raise RuntimeError(f"robust_evaluate: exact values off the fixed point by {residual:.3g}")
            return exact, choice, residual, gap
        choice[improve] = new_choice[improve]
    raise RuntimeError("robust_evaluate: nature's choice did not settle")


def _chain_p_fail(imodel: IntervalModel, policy: np.ndarray, choice: np.ndarray) -> np.ndarray:
    """Exact P_fail (S,) of the policy when each safe state's row is ``choice`` (S, K)."""
    model = imodel.model
    prob = model.prob.copy()
    safe = model.kind == CELL_SAFE
    states = np.flatnonzero(safe)
    prob[states, policy[states]] = choice[states]
    return evaluate_policy(model._replace(prob=prob, cdf=cumulative(prob)), policy).p_fail


@jit
def _best_row(w, low, high, sign, order, x):
    """Fractional knapsack: x (K,) in {low <= x <= high, sum x = 1} maximising sign * (x . w);
    returns x . w. ``order`` (K,) is scratch. Insertion sort of the K slots by sign * w,
    descending (stable: ties keep slot order)."""
    n_out = w.shape[0]
    for k in range(n_out):
        j = k
        while j > 0 and sign * w[order[j - 1]] < sign * w[k]:
            order[j] = order[j - 1]
            j -= 1
        order[j] = k
    rest = 1.0
    for k in range(n_out):
        x[k] = low[k]
        rest -= low[k]
    for i in range(n_out):
        k = order[i]
        if rest <= 0.0:
            break
        add = min(high[k] - low[k], rest)
        x[k] += add
        rest -= add
    acc = 0.0
    for k in range(n_out):
        acc += x[k] * w[k]
    return acc


@jit
def _interval_backup(next_state, low, high, policy, safe, v, sign, out, choice):
    """One interval Bellman backup of v (S,) under the policy: out (S,) and nature's rows
    choice (S, K); terminal states keep their value (their rows are set to low, unused)."""
    n_states, _, n_out = next_state.shape
    w = np.empty(n_out)
    order = np.empty(n_out, dtype=np.int64)
    x = np.empty(n_out)
    for s in range(n_states):
        a = policy[s]
        if not safe[s]:
            out[s] = v[s]
            for k in range(n_out):
                choice[s, k] = low[s, a, k]
            continue
        for k in range(n_out):
            w[k] = v[next_state[s, a, k]]
        out[s] = _best_row(w, low[s, a], high[s, a], sign, order, x)
        for k in range(n_out):
            choice[s, k] = x[k]


@jit
def _interval_sweeps(next_state, low, high, policy, safe, v, sign, tol, max_iter):
    """Jacobi sweeps of the interval Bellman operator on v (S,) in place; sweeps done, or -1.

    v starts at 1 on unsafe states and 0 elsewhere (from below); stops when no value moves by
    tol in a sweep."""
    n_states, _, n_out = next_state.shape
    v_new = np.empty(n_states)
    w = np.empty(n_out)
    order = np.empty(n_out, dtype=np.int64)
    x = np.empty(n_out)
    for sweep in range(max_iter):
        diff = 0.0
        for s in range(n_states):
            if not safe[s]:
                v_new[s] = v[s]
                continue
            a = policy[s]
            for k in range(n_out):
                w[k] = v[next_state[s, a, k]]
            v_new[s] = _best_row(w, low[s, a], high[s, a], sign, order, x)
            d = abs(v_new[s] - v[s])
            if not d <= diff:
                diff = d
        v[:] = v_new
        if diff < tol:
            return sweep + 1
    return -1


class ParametricEval(NamedTuple):
    """Exact P_fail over a grid of one shared success probability.

    success_probs: (G,) the grid. p_fail: (G, S) per grid value and state.
    worst, best: (S,) the maximum and minimum over the grid.
    start: (G,) from the start. monotone: the start's P_fail is monotone over the grid (then
    its extremes over [grid[0], grid[-1]] sit at the endpoints, as far as the grid can tell).
    """

    success_probs: np.ndarray
    p_fail: np.ndarray
    worst: np.ndarray
    best: np.ndarray
    start: np.ndarray
    monotone: bool


def parametric_p_fail(model: GridModel | FiniteModel, policy: np.ndarray, success_probs) -> ParametricEval:
    """Exact P_fail of ``policy`` in the slip model at each success probability of the grid
    (the same one in every state): the parametric set's own extremes, which the interval
    relaxation (``slip_intervals``) bounds from outside."""
    grid = np.asarray(success_probs, dtype=float)
    if grid.ndim != 1 or grid.size == 0 or grid.min() < 0 or grid.max() > 1:
        raise ValueError("success_probs: a non-empty 1-d grid of probabilities")
    p_fail = np.stack([evaluate_policy(slip_model(model, p), policy).p_fail for p in grid])
    start = np.array([start_value(model, row) for row in p_fail])
    steps = np.diff(start)
    monotone = bool(np.all(steps <= 0) or np.all(steps >= 0))
    return ParametricEval(grid, p_fail, p_fail.max(axis=0), p_fail.min(axis=0), start, monotone)


class RobustSolution(NamedTuple):
    """Robust-optimal policy for one eta; shapes (S,), (S, A).

    policy: (S,) greedy actions (first maximum; 0 at terminal states). q: (S, A) worst-case
    Q-values of the Lagrangian reward (0 at terminal states). v: (S,) their maximum.
    p_fail_worst: (S,) the policy's worst-case P_fail (``robust_evaluate``; nature's choice that
    maximises P_fail need not be the one that minimises the Lagrangian value).
    sweeps: value-iteration sweeps.
    """

    policy: np.ndarray
    q: np.ndarray
    v: np.ndarray
    p_fail_worst: np.ndarray
    sweeps: int


def robust_value_iteration(
    imodel: IntervalModel,
    step_cost: float,
    goal_reward: float,
    eta: float,
    gamma: float = 1.0,
    tol: float = 1e-12,
    max_iter: int = 1_000_000,
) -> RobustSolution:
    """Robust value iteration of the Lagrangian reward with nature minimising (module docstring).

    Jacobi sweeps from V = 0 until no value moves by ``tol``, as ``exact.grid.value_iteration``.
    With gamma = 1 it needs every policy it meets to terminate under every choice of nature;
    where nature can keep the agent from terminating the worst-case value is -inf and the
    sweeps do not converge (RuntimeError after ``max_iter``).
    """
    r_enter = terminal_rewards(imodel.model, step_cost, goal_reward, eta)
    safe = imodel.kind == CELL_SAFE
    cont = safe.astype(float) * gamma
    v = np.zeros(safe.size)
    done = _robust_control_sweeps(
        imodel.next_state,
        imodel.prob_low,
        imodel.prob_high,
        r_enter,
        cont,
        safe,
        v,
        float(tol),
        int(max_iter),
    )
    if done < 0:
        raise RuntimeError(f"robust value iteration did not converge in {max_iter} sweeps")
    q = np.empty(imodel.next_state.shape[:2])
    _robust_q(imodel.next_state, imodel.prob_low, imodel.prob_high, r_enter, cont, safe, v, q)
    policy = np.where(safe, q.argmax(axis=1), 0)
    worst = robust_evaluate(imodel, policy, tol).p_fail_worst
    return RobustSolution(policy, q, q.max(axis=1), worst, done)


@jit
def _robust_q(next_state, low, high, r_enter, cont, safe, v, q):
    """q (S, A) = min over nature of sum_k x_k (r_enter[t] + cont[t] v[t]); 0 at terminal states."""
    n_states, n_actions, n_out = next_state.shape
    w = np.empty(n_out)
    order = np.empty(n_out, dtype=np.int64)
    x = np.empty(n_out)
    for s in range(n_states):
        for a in range(n_actions):
            if not safe[s]:
                q[s, a] = 0.0
                continue
            for k in range(n_out):
                t = next_state[s, a, k]
                w[k] = r_enter[t] + cont[t] * v[t]
            q[s, a] = _best_row(w, low[s, a], high[s, a], -1.0, order, x)


@jit
def _robust_control_sweeps(next_state, low, high, r_enter, cont, safe, v, tol, max_iter):
    """Jacobi sweeps of V(s) = max_a min_x sum_k x_k (r_enter[t] + cont[t] V[t]) on v in place;
    sweeps done, or -1 (a NaN difference never stops, as in ``exact.grid``)."""
    n_states, n_actions, n_out = next_state.shape
    v_new = np.empty(n_states)
    w = np.empty(n_out)
    order = np.empty(n_out, dtype=np.int64)
    x = np.empty(n_out)
    for sweep in range(max_iter):
        diff = 0.0
        for s in range(n_states):
            best = 0.0
            if safe[s]:
                best = -np.inf
                for a in range(n_actions):
                    for k in range(n_out):
                        t = next_state[s, a, k]
                        w[k] = r_enter[t] + cont[t] * v[t]
                    value = _best_row(w, low[s, a], high[s, a], -1.0, order, x)
                    if (value > best) | (value != value):
                        best = value
            v_new[s] = best
            d = abs(best - v[s])
            if not d <= diff:
                diff = d
        v[:] = v_new
        if diff < tol:
            return sweep + 1
    return -1


__all__ = [
    "IntervalModel",
    "ParametricEval",
    "RobustEval",
    "RobustSolution",
    "interval_model",
    "parametric_p_fail",
    "robust_evaluate",
    "robust_value_iteration",
    "slip_intervals",
    "slip_model",
]
