"""The exact solvers at scale (issue 13): Numba kernels against the NumPy references of
tests/naive.py, warm-started policy iteration against value iteration, and the LP-free Problem 1
(exact.lagrange) against HiGHS, on small random maps (benchmarks.maps, fixed seeds)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.maps import experiment, hazard_layout
from riskrl.base.config import load_experiment, validate
from riskrl.envs.grid import CELL_SAFE, build_grid
from riskrl.exact.breakpoints import (
    GridSolver,
    greedy,
    grid_breakpoints,
    grid_vertex,
    optimal_policy,
    trace_breakpoints,
)
from riskrl.exact.constrained import min_p_fail, occupancy_lp, solve_constrained
from riskrl.exact.grid import (
    COLAMD_MAX_STATES,
    evaluate_policy,
    policy_iteration,
    reachable,
    terminates_possibly,
    value_iteration,
    visits,
)
from riskrl.exact.lagrange import safest_policy
from tests import naive
from tests.conftest import PAPER_GRID
from tests.test_breakpoints import four_routes
from tests.test_lp import two_route

# (side, seed) of the random maps: 12% hazards, start and goal in opposite corners.
MAPS = [(6, 1), (9, 2), (12, 3), (16, 4)]


def random_model(n: int, seed: int):
    return build_grid(validate(experiment(n, seed=seed), "random").env)[0]


@pytest.fixture(scope="module", params=MAPS, ids=lambda p: f"{p[0]}x{p[0]}-seed{p[1]}")
def model(request):
    return random_model(*request.param)


def test_maps_are_reproducible_and_connected():
    a, b = hazard_layout(32, seed=5), hazard_layout(32, seed=5)
    assert a == b and a != hazard_layout(32, seed=6)
    rows = a.splitlines()
    assert len(rows) == 32 and all(len(r) == 32 for r in rows)
    assert rows[0][0] == "S" and rows[-1][-1] == "G"
    assert a.count("#") == round(0.12 * 32 * 32)
    # A free 4-neighbour path from S to G exists (checked by flood fill here, independently).
    free = {(r, c) for r in range(32) for c in range(32) if rows[r][c] != "#"}
    seen, todo = {(0, 0)}, [(0, 0)]
    while todo:
        r, c = todo.pop()
        for nb in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if nb in free and nb not in seen:
                seen.add(nb)
                todo.append(nb)
    assert (31, 31) in seen


@pytest.mark.parametrize("eta", [0.0, 3.0, 40.0, 400.0])
def test_value_iteration_kernel_is_bit_identical_to_numpy(model, eta):
    for gamma in (1.0, 0.95):
        q, v = value_iteration(model, 1.0, 5.0, eta, gamma)
        q_ref, v_ref = naive.value_iteration_numpy(model, 1.0, 5.0, eta, gamma)
        np.testing.assert_array_equal(q, q_ref)
        np.testing.assert_array_equal(v, v_ref)


def test_value_iteration_kernel_on_two_successor_models():
    for m in (four_routes(), two_route()):
        for eta in (0.0, 2.0, 10.0):
            q, _ = value_iteration(m, 1.0, 1.0, eta)
            np.testing.assert_array_equal(q, naive.value_iteration_numpy(m, 1.0, 1.0, eta)[0])


def test_paper_grid_value_iteration_bit_identical():
    m, _ = build_grid(load_experiment(PAPER_GRID).env)
    for eta in (15.0, 50.0):
        np.testing.assert_array_equal(
            value_iteration(m, 1.0, 5.0, eta)[0], naive.value_iteration_numpy(m, 1.0, 5.0, eta)[0]
        )


def test_evaluate_policy_is_bit_identical_to_numpy(model):
    """Random deterministic policies (many never terminate from some states) and random
    randomised ones (seed 0)."""
    rng = np.random.default_rng(0)
    n_states = model.kind.size
    policies = [rng.integers(0, 4, n_states) for _ in range(6)]
    policies += [rng.dirichlet(np.ones(4), n_states) for _ in range(3)]
    policies.append(greedy(value_iteration(model, 1.0, 5.0, 30.0)[0]))
    for pol in policies:
        ev = evaluate_policy(model, pol)
        for got, want in zip(ev, naive.evaluate_policy_numpy(model, pol), strict=True):
            np.testing.assert_array_equal(got, want)


def test_evaluate_policy_on_a_large_map_matches_numpy():
    """Above COLAMD_MAX_STATES the LU keeps the natural order: equal to rounding (1e-12)."""
    model = random_model(50, 7)
    assert np.sum(model.kind == CELL_SAFE) > COLAMD_MAX_STATES
    pol = greedy(value_iteration(model, 1.0, 5.0, 100.0)[0])
    for got, want in zip(evaluate_policy(model, pol), naive.evaluate_policy_numpy(model, pol), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)


def test_reachability_helpers(model):
    rng = np.random.default_rng(1)
    for _ in range(5):
        pol = rng.integers(0, 4, model.kind.size)
        ev = naive.evaluate_policy_numpy(model, pol)
        safe = model.kind == CELL_SAFE
        # Can terminate from s <=> the chain puts positive mass on absorption.
        np.testing.assert_array_equal(terminates_possibly(model, pol)[safe], (ev[0] + ev[1] > 0)[safe])
        seen = reachable(model, pol)
        assert seen[model.start]
        # Closed under the policy's transitions from safe states.
        for s in np.flatnonzero(seen & safe):
            nxt = model.next_state[s, pol[s]][model.prob[s, pol[s]] > 0]
            assert seen[nxt].all()


def test_visits_are_the_occupancy_measure(model):
    pol = greedy(value_iteration(model, 1.0, 5.0, 30.0)[0])
    x = visits(model, pol)
    ev = evaluate_policy(model, pol)
    assert np.sum(x) == pytest.approx(ev.steps[model.start], rel=1e-12)
    assert np.all(x[~reachable(model, pol)] == 0.0)


@pytest.mark.parametrize("eta", [5.0, 60.0, 600.0])
def test_policy_iteration_matches_value_iteration(model, eta):
    """From the eta = 0 optimum: the same greedy policy's values, Q* to 1e-7 (value iteration
    itself is only that close: it stops on a 1e-12 change per sweep)."""
    start = greedy(value_iteration(model, 1.0, 5.0, 0.0)[0])
    _, q_pi, _ = policy_iteration(model, 1.0, 5.0, eta, start)
    q_vi, _ = value_iteration(model, 1.0, 5.0, eta)
    safe = model.kind == CELL_SAFE
    np.testing.assert_allclose(q_pi[safe], q_vi[safe], rtol=0, atol=1e-7 * max(1.0, eta))
    a = grid_vertex(model, greedy(q_pi), 1.0, 5.0)
    b = grid_vertex(model, greedy(q_vi), 1.0, 5.0)
    assert a.value(eta) == pytest.approx(b.value(eta), abs=1e-9 * max(1.0, eta))


def test_policy_iteration_refuses_a_policy_that_may_not_terminate():
    exp = validate(experiment(6, seed=1), "x")
    raw = exp.to_dict()
    raw["env"]["layout"] = "S....\n.....\n....G"  # no hazards: W at a left edge cell parks
    m, _ = build_grid(validate(raw, "x").env)
    assert policy_iteration(m, 1.0, 5.0, 10.0, np.full(m.kind.size, 1)) is None


def test_warm_started_breakpoints_match_value_iteration_search(model):
    """GridSolver's hull search against the plain one (NumPy value iteration at every eta)."""
    sf = grid_breakpoints(model, 1.0, 5.0, 500.0)

    def solve(eta):
        return greedy(naive.value_iteration_numpy(model, 1.0, 5.0, eta)[0])

    ref = trace_breakpoints(solve, lambda pol: grid_vertex(model, pol, 1.0, 5.0), 500.0)
    assert len(sf.vertices) == len(ref.vertices)
    np.testing.assert_allclose(sf.eta_low, ref.eta_low, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose([v.p_fail for v in sf.vertices], [v.p_fail for v in ref.vertices], atol=1e-12)
    np.testing.assert_allclose(
        [v.travel_return for v in sf.vertices], [v.travel_return for v in ref.vertices], atol=1e-9
    )


def test_grid_solver_warm_starts_from_two_vertices(model):
    """between() warm-starts from two vertices of the solver: the same policy (by values) as a
    cold solve; a vertex without its per-state values means a cold solve."""
    solver = GridSolver(model, 1.0, 5.0)
    v_lo = solver.vertex(solver.policy(10.0))
    v_hi = solver.vertex(solver.policy(300.0))
    for eta in (150.0, 60.0, 200.0):
        pol = solver.between(eta, v_lo, v_hi)
        want = grid_vertex(model, optimal_policy(model, 1.0, 5.0, eta)[0], 1.0, 5.0)
        got = solver.vertex(pol)
        np.testing.assert_array_equal(got.policy, pol)
        assert got.value(eta) == pytest.approx(want.value(eta), abs=1e-9 * eta)
    assert solver.counts["warm"] == 3 and solver.counts["cold"] == 2
    solver.between(100.0, grid_vertex(model, v_lo.policy, 1.0, 5.0), v_hi)
    assert solver.counts["cold"] == 3


def test_breakpoints_do_not_depend_on_threads(model):
    one = grid_breakpoints(model, 1.0, 5.0, 500.0, threads=1)
    two = grid_breakpoints(model, 1.0, 5.0, 500.0, threads=2)
    np.testing.assert_array_equal(one.eta_low, two.eta_low)
    for a, b in zip(one.vertices, two.vertices, strict=True):
        np.testing.assert_array_equal(a.policy, b.policy)
        assert a.warm is None and (a.p_fail, a.travel_return) == (b.p_fail, b.travel_return)


def test_safest_policy_matches_the_lp(model):
    lp = occupancy_lp(model)
    best_lp, x_lp = min_p_fail(lp, 1.0, 5.0, method="lp")
    best, x = min_p_fail(occupancy_lp(model), 1.0, 5.0, method="duality")
    assert best == pytest.approx(best_lp, abs=1e-9)
    j = lambda x: -np.sum(x) + 5.0 * lp.p_goal @ x  # noqa: E731
    assert j(x) == pytest.approx(j(x_lp), abs=1e-6)  # HiGHS: primal feasibility 1e-7
    policy, ev = safest_policy(GridSolver(model, 1.0, 5.0))
    assert np.all(np.isfinite(ev.steps))
    assert ev.p_fail[model.start] == best


@pytest.mark.parametrize("delta", [0.02, 0.1, 0.25, 0.5, 0.9])
def test_duality_matches_the_lp(model, delta):
    """Problem 1 by duality equals HiGHS's optimum (to HiGHS's tolerances), is exact for its
    own policy (evaluate_policy reproduces it to 1e-10), and randomises in at most one state."""
    lp_sol = solve_constrained(model, 1.0, 5.0, delta, method="lp")
    sol = solve_constrained(model, 1.0, 5.0, delta, method="duality")
    assert sol.feasible == lp_sol.feasible
    if not sol.feasible:
        assert sol.min_p_fail == pytest.approx(lp_sol.min_p_fail, abs=1e-9)
        return
    assert sol.travel_return == pytest.approx(lp_sol.travel_return, abs=1e-5)
    assert sol.p_fail <= delta + 1e-12
    assert sol.randomized_states.size <= 1
    ev = evaluate_policy(model, sol.policy)
    s = model.start
    assert ev.p_fail[s] == pytest.approx(sol.p_fail, abs=1e-10)
    assert ev.travel_return(1.0, 5.0)[s] == pytest.approx(sol.travel_return, abs=1e-9)
    if sol.eta_dual > 0:
        # The dual is a breakpoint of the exact step function.
        sf = grid_breakpoints(model, 1.0, 5.0, 1.01 * sol.eta_dual)
        assert np.min(np.abs(sf.breakpoints - sol.eta_dual)) <= 1e-9 * sol.eta_dual
        assert sol.eta_dual == pytest.approx(lp_sol.eta_dual, rel=1e-4)


def test_duality_on_hand_solvable_models():
    m = two_route()
    lp = occupancy_lp(m)
    sol = solve_constrained(m, 1.0, 1.0, 0.3, lp=lp, method="duality")
    assert sol.travel_return == pytest.approx(-0.8, abs=1e-12)
    assert sol.eta_dual == pytest.approx(1.5, abs=1e-12)
    np.testing.assert_allclose(sol.policy[0], [0.5, 0.5], atol=1e-12)
    loose = solve_constrained(m, 1.0, 1.0, 0.7, lp=lp, method="duality")
    assert loose.eta_dual == 0.0 and loose.travel_return == pytest.approx(-0.5, abs=1e-12)
    tight = solve_constrained(m, 1.0, 1.0, 0.05, lp=lp, method="duality")
    assert not tight.feasible and tight.min_p_fail == pytest.approx(0.1, abs=1e-12)
    # four routes: Delta 0.3 lies between A (0.5) and B (0.2); the dual is their breakpoint 7/3.
    sol = solve_constrained(four_routes(), 1.0, 1.0, 0.3, method="duality")
    assert sol.eta_dual == pytest.approx(7 / 3, abs=1e-12)
    assert sol.travel_return == pytest.approx(-0.5 + (0.5 - 0.3) / 0.3 * (-1.2 + 0.5), abs=1e-12)


def test_auto_method_and_its_limits():
    m, _ = build_grid(load_experiment(PAPER_GRID).env)
    lp = occupancy_lp(m)
    assert (
        solve_constrained(m, 1.0, 5.0, 0.4, lp=lp).eta_dual
        == solve_constrained(m, 1.0, 5.0, 0.4, method="lp").eta_dual
    )
    with pytest.raises(ValueError, match="duality"):
        solve_constrained(m, 0.0, 5.0, 0.4, method="duality")
    with pytest.raises(ValueError, match="method"):
        min_p_fail(lp, 1.0, 5.0, method="simplex")
