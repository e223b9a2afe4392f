"""Interval-MDP robust evaluation and control (riskrl.exact.robust) against brute force."""

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from riskrl.envs.finite import finite_model
from riskrl.envs.grid import build_grid
from riskrl.exact.grid import evaluate_policy, value_iteration
from riskrl.exact.robust import (
    _best_row,
    _exact_choice,
    interval_model,
    parametric_p_fail,
    robust_evaluate,
    robust_value_iteration,
    slip_intervals,
    slip_model,
)

SAFE, UNSAFE, GOAL = 0, 1, 2


# Slow, obviously-correct references ---------------------------------------------------------------


def polytope_vertices(low, high):
    """Vertices of {low <= x <= high, sum x = 1}: every coordinate but one at a bound, that one
    taking the rest (if it fits)."""
    n_out = low.size
    found = []
    for free in range(n_out):
        others = [k for k in range(n_out) if k != free]
        for ends in itertools.product((0, 1), repeat=n_out - 1):
            x = np.empty(n_out)
            for k, end in zip(others, ends, strict=True):
                x[k] = high[k] if end else low[k]
            x[free] = 1.0 - x[others].sum()
            if low[free] - 1e-12 <= x[free] <= high[free] + 1e-12 and not any(
                np.allclose(x, y) for y in found
            ):
                found.append(x)
    return found


def chain_values(next_state, kind, policy, rows, reward=None):
    """Exact values of the Markov chain whose safe state s moves by ``rows[s]`` over
    next_state[s, policy[s]]: P_fail (reward None) or the expected total reward (entering
    rewards ``reward`` (S,)); by a dense linear solve on the states that can terminate (P_fail:
    0 elsewhere; reward: -inf elsewhere)."""
    n_states = kind.size
    safe = np.flatnonzero(kind == SAFE)
    P = np.zeros((n_states, n_states))
    for s in safe:
        for k, t in enumerate(next_state[s, policy[s]]):
            P[s, t] += rows[s][k]
    # Which safe states reach a terminal state (backward search).
    reach = kind != SAFE
    while True:
        more = reach | ((P > 0) & reach[None, :]).any(axis=1)
        if (more == reach).all():
            break
        reach = more
    T = np.array([s for s in safe if reach[s]], dtype=int)
    if reward is None:
        out = (kind == UNSAFE).astype(float)
        out[safe] = 0.0
        b = P[np.ix_(T, np.flatnonzero(kind == UNSAFE))].sum(axis=1)
    else:
        out = np.zeros(n_states)
        out[safe] = -np.inf
        b = P[T] @ reward
    if T.size:
        out[T] = np.linalg.solve(np.eye(T.size) - P[np.ix_(T, T)], b)
    return out


def brute_force_extremes(next_state, kind, low, high, policy, reward=None):
    """Per-state max and min over every stationary vertex choice of nature."""
    safe = np.flatnonzero(kind == SAFE)
    choices = [polytope_vertices(low[s, policy[s]], high[s, policy[s]]) for s in safe]
    values = []
    for combo in itertools.product(*choices):
        rows = dict(zip(safe, combo, strict=True))
        values.append(chain_values(next_state, kind, policy, rows, reward))
    values = np.array(values)
    return values.max(axis=0), values.min(axis=0)


# Tiny hand-built models ---------------------------------------------------------------------------


def tiny_model(seed: int):
    """3 safe states (0, 1, 2), an unsafe state 3 and a goal 4; 2 actions, 3 successor slots.
    Seeded random successors and intervals; slot 2 of every (s, a) is a terminal state with
    a lower bound > 0, so every choice of nature terminates."""
    rng = np.random.default_rng(seed)
    kind = np.array([SAFE, SAFE, SAFE, UNSAFE, GOAL])
    next_state = rng.integers(0, 5, size=(5, 2, 3))
    next_state[:, :, 2] = rng.choice([3, 4], size=(5, 2))
    nominal = rng.dirichlet(np.ones(3), size=(5, 2)) * 0.8
    nominal[:, :, 2] += 0.2
    width = rng.uniform(0.0, 0.25, size=(5, 2, 3))
    low = np.clip(nominal - width, 0.0, 1.0)
    low[:, :, 2] = np.maximum(low[:, :, 2], 0.05)
    high = np.clip(nominal + rng.uniform(0.0, 0.25, size=(5, 2, 3)), 0.0, 1.0)
    model = finite_model(next_state, nominal, kind, 0)
    return interval_model(model, low, high)


def trap_model():
    """Nature may keep state 0 in place forever (self-loop in [0, 1]); state 1 may loop or move
    to 2, which fails surely. Worst case from 0: 1 (half to unsafe, the rest looping back);
    best case: 0 (loop, or go to the goal)."""
    kind = np.array([SAFE, SAFE, SAFE, UNSAFE, GOAL])
    next_state = np.array([[[0, 3, 4]], [[1, 2, 4]], [[3, 3, 3]], [[3, 3, 3]], [[4, 4, 4]]])
    low = np.zeros((5, 1, 3))
    high = np.array([[[1.0, 0.5, 0.5]], [[1.0, 1.0, 0.0]], [[1.0, 1.0, 1.0]], [[1, 1, 1]], [[1, 1, 1]]])
    low[2, 0] = [1.0, 0.0, 0.0]
    nominal = np.array([[[0.5, 0.25, 0.25]], [[0.5, 0.5, 0.0]], [[1.0, 0, 0]], [[1.0, 0, 0]], [[1.0, 0, 0]]])
    return interval_model(finite_model(next_state, nominal, kind, 0), low, high)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_interval_value_iteration_matches_a_brute_force_adversary(seed):
    """Every deterministic policy of a tiny seeded model: worst and best P_fail per state equal
    the max / min over all stationary vertex choices (each chain solved exactly) to 1e-9."""
    imodel = tiny_model(seed)
    for policy in itertools.product(range(2), repeat=3):
        policy = np.array([*policy, 0, 0])
        worst, best = brute_force_extremes(
            imodel.next_state, imodel.kind, imodel.prob_low, imodel.prob_high, policy
        )
        r = robust_evaluate(imodel, policy)
        np.testing.assert_allclose(r.p_fail_worst, worst, atol=1e-9)
        np.testing.assert_allclose(r.p_fail_best, best, atol=1e-9)
        assert r.start_worst == r.p_fail_worst[0] and r.residual < 1e-9
        # Nature's rows lie in the intervals and sum to 1; their chains give the values.
        safe = imodel.kind == SAFE
        for choice in (r.worst_prob, r.best_prob):
            rows = imodel.prob_low[np.arange(5), policy][safe], imodel.prob_high[np.arange(5), policy][safe]
            assert np.all(choice[safe] >= rows[0] - 1e-15) and np.all(choice[safe] <= rows[1] + 1e-15)
            np.testing.assert_allclose(choice[safe].sum(axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(
            chain_values(imodel.next_state, imodel.kind, policy, dict(enumerate(r.worst_prob))),
            worst,
            atol=1e-9,
        )


def test_a_model_where_nature_can_stop_the_chain():
    imodel = trap_model()
    policy = np.zeros(5, dtype=int)
    worst, best = brute_force_extremes(
        imodel.next_state, imodel.kind, imodel.prob_low, imodel.prob_high, policy
    )
    r = robust_evaluate(imodel, policy)
    np.testing.assert_allclose(r.p_fail_worst, worst, atol=1e-9)
    np.testing.assert_allclose(r.p_fail_best, best, atol=1e-9)
    np.testing.assert_allclose(r.p_fail_worst[:3], [1.0, 1.0, 1.0], atol=1e-9)
    assert r.p_fail_best[0] == 0.0 and r.p_fail_best[1] == 0.0


def test_nature_leaves_a_cycle_that_only_ties_with_failing():
    """From the exact worst-case values (1 at states 1 and 2), staying in state 1 ties with
    moving to 2; the greedy step (ties to the first slot) picks staying, whose chain never
    fails. The improvement step must leave that cycle: the exercised branch of the max case."""
    imodel = trap_model()
    policy = np.zeros(5, dtype=int)
    v_exact = np.array([1.0, 1.0, 1.0, 1.0, 0.0])
    exact, choice, residual, _ = _exact_choice(imodel, policy, imodel.kind == SAFE, v_exact, 1.0, 1e-12)
    np.testing.assert_allclose(exact[:3], 1.0, atol=1e-12)
    assert choice[1, 1] == 1.0 and residual < 1e-12


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_robust_value_iteration_matches_brute_force_max_min(seed):
    """Lagrangian reward (lambda 1, R^G 5, eta 10): V*(s) = max over the 8 deterministic policies
    of the min over nature's vertex choices (exact chains), to 1e-9; the returned policy attains
    it in every state."""
    imodel = tiny_model(seed)
    reward = np.array([-1.0, -1.0, -1.0, -11.0, 4.0])  # entering: -lambda, -eta, +R^G
    sol = robust_value_iteration(imodel, 1.0, 5.0, 10.0)
    by_policy = {}
    for policy in itertools.product(range(2), repeat=3):
        policy = np.array([*policy, 0, 0])
        _, worst_value = brute_force_extremes(
            imodel.next_state, imodel.kind, imodel.prob_low, imodel.prob_high, policy, reward
        )
        by_policy[tuple(policy[:3])] = worst_value
    best = np.max(list(by_policy.values()), axis=0)
    np.testing.assert_allclose(sol.v[:3], best[:3], atol=1e-9)
    np.testing.assert_allclose(by_policy[tuple(sol.policy[:3])][:3], best[:3], atol=1e-9)
    np.testing.assert_allclose(sol.p_fail_worst, robust_evaluate(imodel, sol.policy).p_fail_worst)


def test_the_inner_problem_against_linprog():
    """The fractional-knapsack step against HiGHS on 300 random polytopes (seed 5, K = 2..6),
    maximising and minimising, to 1e-9."""
    rng = np.random.default_rng(5)
    for _ in range(300):
        n_out = int(rng.integers(2, 7))
        centre = rng.dirichlet(np.ones(n_out))
        low = np.clip(centre - rng.uniform(0, 0.3, n_out), 0, 1)
        high = np.clip(centre + rng.uniform(0, 0.3, n_out), 0, 1)
        w = rng.normal(size=n_out)
        if rng.random() < 0.3:
            w[1] = w[0]  # ties
        for sign in (1.0, -1.0):
            x = np.empty(n_out)
            value = _best_row(w, low, high, sign, np.empty(n_out, dtype=np.int64), x)
            lp = linprog(
                -sign * w, A_eq=np.ones((1, n_out)), b_eq=[1.0], bounds=list(zip(low, high, strict=True))
            )
            np.testing.assert_allclose(value, -sign * lp.fun, atol=1e-9)
            np.testing.assert_allclose(x @ w, value, atol=1e-12)
            assert np.all(x >= low) and np.all(x <= high + 1e-15) and abs(x.sum() - 1) < 1e-12


# The paper grid -----------------------------------------------------------------------------------

GRID_PROBS = np.linspace(0.85, 0.95, 11)


@pytest.fixture(scope="module")
def grid_policies():
    from riskrl.base.config import load_experiment
    from tests.conftest import PAPER_GRID

    model, _ = build_grid(load_experiment(PAPER_GRID).env)
    policies = {eta: value_iteration(model, 1.0, 5.0, eta)[0].argmax(axis=1) for eta in (15.0, 50.0)}
    return model, policies


def test_worst_and_best_case_bracket_every_fixed_success_prob(grid_policies):
    """Paper grid, the optimal policies at eta 15 and 50, success_prob in [0.85, 0.95]: at every
    state the interval worst case is >= the exact P_fail at each of 11 fixed success
    probabilities in the range, and the best case <=. Measured from the start: eta 15 worst
    0.61672 / best 0.25846 (nominal 0.46083 at 0.9); eta 50: 0.47120 / 0.17995 (0.33660)."""
    model, policies = grid_policies
    imodel = slip_intervals(model, 0.85, 0.95)
    for eta, policy in policies.items():
        r = robust_evaluate(imodel, policy)
        for p in GRID_PROBS:
            exact = evaluate_policy(slip_model(model, p), policy).p_fail
            assert np.all(exact <= r.p_fail_worst + 1e-12) and np.all(exact >= r.p_fail_best - 1e-12), (
                eta,
                p,
            )
        # The one-parameter family's own extremes (one p for every state) lie inside the
        # relaxation's, and strictly so from the start: unequal slips and a p per state help nature.
        par = parametric_p_fail(model, policy, np.linspace(0.85, 0.95, 201))
        assert np.all(par.worst <= r.p_fail_worst + 1e-12) and np.all(par.best >= r.p_fail_best - 1e-12)
        assert par.start.max() < r.start_worst - 1e-3 and par.start.min() > r.start_best + 1e-3
        # P_fail from the start falls as success_prob rises: the family's extremes are its endpoints.
        assert par.monotone and par.start[0] == par.start.max() and par.start[-1] == par.start.min()
    assert round(robust_evaluate(imodel, policies[15.0]).start_worst, 5) == 0.61672


@pytest.mark.parametrize("p", [0.9, 0.87])
def test_a_degenerate_interval_is_the_exact_evaluation(grid_policies, p):
    model, policies = grid_policies
    imodel = slip_intervals(model, p, p)
    for policy in policies.values():
        exact = evaluate_policy(slip_model(model, p), policy).p_fail
        r = robust_evaluate(imodel, policy)
        np.testing.assert_allclose(r.p_fail_worst, exact, atol=1e-12)
        np.testing.assert_allclose(r.p_fail_best, exact, atol=1e-12)


def test_robust_control_with_a_degenerate_interval_is_value_iteration(grid_policies):
    model, _ = grid_policies
    for eta in (15.0, 50.0):
        q, v = value_iteration(model, 1.0, 5.0, eta)
        sol = robust_value_iteration(slip_intervals(model, 0.9, 0.9), 1.0, 5.0, eta)
        safe = model.kind == SAFE
        np.testing.assert_allclose(sol.q, q, atol=1e-9)
        assert np.array_equal(sol.policy[safe], q.argmax(axis=1)[safe])


def test_robust_control_on_the_grid(grid_policies):
    """success_prob in [0.85, 0.95]: the robust value from the start is at most the optimum at
    success_prob 0.85 (one of nature's choices), hence at most the nominal optimum, and the
    policy's worst-case P_fail is what ``robust_evaluate`` says."""
    model, _ = grid_policies
    imodel = slip_intervals(model, 0.85, 0.95)
    for eta in (15.0, 50.0):
        sol = robust_value_iteration(imodel, 1.0, 5.0, eta)
        _, v_nominal = value_iteration(model, 1.0, 5.0, eta)
        assert sol.v[model.start] <= v_nominal[model.start]
        _, v_low = value_iteration(slip_model(model, 0.85), 1.0, 5.0, eta)
        assert sol.v[model.start] <= v_low[model.start] + 1e-9
        np.testing.assert_allclose(sol.p_fail_worst, robust_evaluate(imodel, sol.policy).p_fail_worst)


def test_bad_intervals_are_refused(grid_policies):
    model, _ = grid_policies
    low = np.full(model.prob.shape, 0.1)
    high = np.full(model.prob.shape, 0.2)
    with pytest.raises(ValueError, match=r"prob_high\[.*no row"):
        interval_model(model, low, high)
    with pytest.raises(ValueError, match="exceeds prob_high"):
        interval_model(model, high, low)
    with pytest.raises(ValueError, match="not a probability"):
        interval_model(model, low - 1, high)
    with pytest.raises(ValueError, match="success_prob"):
        slip_intervals(model, 0.95, 0.85)
    bent = model._replace(prob=np.broadcast_to([0.8, 0.15, 0.05], model.prob.shape).copy())
    with pytest.raises(ValueError, match="slip model"):
        slip_intervals(bent, 0.8, 0.9)
    with pytest.raises(ValueError, match="policy"):
        robust_evaluate(slip_intervals(model, 0.8, 0.9), np.zeros(3, dtype=int))
