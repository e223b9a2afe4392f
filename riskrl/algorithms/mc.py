"""Monte Carlo rollouts of fixed policies: P_fail, P_timeout and travel return."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from riskrl.algorithms.common import (
    OUTCOME_FAIL,
    OUTCOME_GOAL,
    OUTCOME_TIMEOUT,
    Chunker,
    RewardSpec,
    argmax_first,
    episode_chunks,
    interleaved,
)
from riskrl.algorithms.features import TILE, FeatureSpec, active_index, active_value, tile_policy_table
from riskrl.base.jit import jit, jit_inline, jit_parallel
from riskrl.base.rng import ZIG, draw, load, normal, store, uniform
from riskrl.envs.continuous import ContinuousModel, classify, move, move_heading
from riskrl.envs.finite import FiniteModel, kernel_form, model_step, n_starts, start_arrays, start_from
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, GridModel


class MCCounts(NamedTuple):
    """Per-run rollout totals.

    counts: (R, 3) int64 episodes ending at goal / unsafe / step cap.
    steps:  (R,) int64 total steps.
    travel: (R, 2) float64 sum and sum of squares of the travel return
            -lambda * steps + R^G * 1{goal} (a capped episode counts its capped steps).
    """

    counts: np.ndarray
    steps: np.ndarray
    travel: np.ndarray

    @property
    def episodes(self) -> np.ndarray:
        return self.counts.sum(axis=1)


def empty_counts(n_runs: int) -> MCCounts:
    return MCCounts(
        np.zeros((n_runs, 3), dtype=np.int64), np.zeros(n_runs, dtype=np.int64), np.zeros((n_runs, 2))
    )


@jit_parallel
def _mc_grid(model, policy, rewards, episodes, max_steps, rng, out):
    """Roll out policy[r] ``episodes`` times from I for every run r in parallel.

    model: GridModel or FiniteModel in ``kernel_form``. rewards: RewardSpec (for the travel return).
    rng: (R, 4) uint64, advanced in place. out: MCCounts, zero, written in place. One uniform
    per step; the RNG state and the run's totals stay in registers (as in ``_q_learning``).
    """
    step_cost = rewards.step_cost
    goal_reward = rewards.goal_reward
    # Bind the output arrays to locals: Numba (0.68) loses writes made through a NamedTuple
    # attribute inside a prange body (tests/test_grid_kernels.py guards this).
    counts, steps, travel_sums = out.counts, out.steps, out.travel
    next_state, cdf, kinds = model.next_state, model.cdf, model.kind
    start = model.start
    starts, start_cdf, _ = start_arrays(model)
    for r in prange(policy.shape[0]):
        pr = policy[r]
        rs = load(rng, r)
        # Totals in locals, continued from ``out`` (zero on a first call), so a run split into
        # chunks sums in the same order as one call: bit-identical.
        n_goal = counts[r, OUTCOME_GOAL]
        n_fail = counts[r, OUTCOME_FAIL]
        n_timeout = counts[r, OUTCOME_TIMEOUT]
        run_steps = steps[r]
        travel_sum = travel_sums[r, 0]
        travel_sq = travel_sums[r, 1]
        for _ in range(episodes):
            s = start
            if n_starts(model, starts) > 1:  # a start distribution: one draw (a grid has one start)
                rs, u = draw(rs)
                s = start_from(model, starts, start_cdf, u)
            t = 0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                rs, u = draw(rs)
                s2 = model_step(model, next_state, cdf, s, pr[s], u)
                t += 1
                kind = kinds[s2]
                if kind != CELL_SAFE:
                    outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                    break
                s = s2
            travel = -step_cost * t + (goal_reward if outcome == OUTCOME_GOAL else 0.0)
            if outcome == OUTCOME_GOAL:
                n_goal += 1
            elif outcome == OUTCOME_FAIL:
                n_fail += 1
            else:
                n_timeout += 1
            run_steps += t
            travel_sum += travel
            travel_sq += travel * travel
        counts[r, OUTCOME_GOAL] = n_goal
        counts[r, OUTCOME_FAIL] = n_fail
        counts[r, OUTCOME_TIMEOUT] = n_timeout
        steps[r] = run_steps
        travel_sums[r, 0] = travel_sum
        travel_sums[r, 1] = travel_sq
        store(rng, r, rs)


def mc_grid(
    model: GridModel | FiniteModel,
    policy: np.ndarray,
    rewards: RewardSpec,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
    group: np.ndarray | None = None,
    chunker: Chunker | None = None,
) -> MCCounts:
    """Monte Carlo rollouts of each run's policy (R, S) from I; rng (R, 4) (copied).

    group: e.g. each run's eta; runs are dealt out over threads by ``interleaved(group)`` (speed
    only: results do not depend on it). ``chunker``: as ``q_learning``'s.
    """
    policy = np.ascontiguousarray(policy, dtype=np.int64)
    return ordered_rollouts(
        _mc_grid, (kernel_form(model),), policy, rewards, episodes, max_steps, rng, group, chunker
    )


def ordered_rollouts(
    kernel,
    fixed: tuple,
    per_run: np.ndarray,
    rewards: RewardSpec,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
    group: np.ndarray | None,
    chunker: Chunker | None,
) -> MCCounts:
    """``kernel(*fixed, per_run, rewards, n, max_steps, rng, out)`` over the episode chunks, the
    runs (rows of ``per_run``: policies or weights, and of ``rng``, copied) dealt out over threads
    by ``interleaved(group)``; the totals come back in the callers' run order (speed only: the
    results do not depend on ``group`` or ``chunker``). The Monte Carlo kernels' one wrapper."""
    order = np.arange(per_run.shape[0]) if group is None else interleaved(group)
    out = empty_counts(per_run.shape[0])
    per_run, rng, rewards = per_run[order], rng[order], rewards.typed()
    for first, last in episode_chunks(int(episodes), chunker):
        kernel(*fixed, per_run, rewards, last - first, int(max_steps), rng, out)
    inverse = np.argsort(order)
    return MCCounts(*(a[inverse] for a in out))


@jit
def _trajectories_grid(model, policy, max_steps, state, states, outcomes):
    """Noisy episodes of one policy from I; one uniform per step, in the order of ``_mc_grid``.

    policy: (S,) int64. state: (4,) uint64 SFC64, advanced in place.
    states: (n, max_steps + 1) int64 filled with -1, written in place. outcomes: (n,) int64.
    """
    next_state, cdf, kinds = model.next_state, model.cdf, model.kind
    starts, start_cdf, _ = start_arrays(model)
    for i in range(states.shape[0]):
        s = model.start
        if n_starts(model, starts) > 1:  # a start distribution: one draw (a grid has one start)
            s = start_from(model, starts, start_cdf, uniform(state))
        states[i, 0] = s
        outcome = OUTCOME_TIMEOUT
        for t in range(max_steps):
            s2 = model_step(model, next_state, cdf, s, policy[s], uniform(state))
            states[i, t + 1] = s2
            kind = kinds[s2]
            if kind != CELL_SAFE:
                outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                break
            s = s2
        outcomes[i] = outcome


def trajectories_grid(
    model: GridModel, policy: np.ndarray, n: int, max_steps: int, rng: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` noisy episodes of one greedy policy from I (for plotting).

    policy: (S,) actions. rng: (4,) uint64 SFC64 state of the run's stream (not modified).
    Returns states (n, max_steps + 1) int64, the visited cells padded with -1 after the episode
    ends, and outcomes (n,) int64 OUTCOME_GOAL / OUTCOME_FAIL / OUTCOME_TIMEOUT. With the PHASE_MC
    stream the episodes are the first ``n`` episodes of ``mc_grid`` for that run.
    """
    model = kernel_form(model)
    policy = np.ascontiguousarray(policy, dtype=np.int64)
    if policy.ndim != 1 or np.asarray(rng).shape != (4,):
        raise ValueError("trajectories_grid takes one policy (S,) and one (4,) rng state")
    states = np.full((int(n), int(max_steps) + 1), -1, dtype=np.int64)
    outcomes = np.empty(int(n), dtype=np.int64)
    _trajectories_grid(model, policy, int(max_steps), np.array(rng, dtype=np.uint64), states, outcomes)
    return states, outcomes


# --------------------------------------------------------------------------------------------
# Continuous world


@jit_inline
def tally(counts, steps, travel_sums, r, outcome, t, step_cost, goal_reward):
    """Add one episode of run r (its outcome, t steps) to the Monte Carlo totals (``MCCounts``'
    arrays, bound to locals in the kernel), its travel return -step_cost * t + R^G * 1{goal}."""
    travel = -step_cost * t + (goal_reward if outcome == OUTCOME_GOAL else 0.0)
    counts[r, outcome] += 1
    steps[r] += t
    travel_sums[r, 0] += travel
    travel_sums[r, 1] += travel * travel


@jit_inline
def _greedy_at(spec, w, x, y, q):
    """Greedy action of weights w (A, F) at (x, y); q (A,) is scratch. Ties: lowest index.
    Inlined (``jit_inline``): the continuous rollouts call it every step with arrays."""
    q[:] = 0.0
    for k in range(spec.n_active):
        i = active_index(spec, k, x, y)
        value = active_value(spec, k, x, y)
        for b in range(w.shape[0]):
            q[b] += w[b, i] * value
    return argmax_first(q)


@jit_parallel
def _mc_continuous(model, spec, weights, rewards, episodes, max_steps, rng, out):
    """Roll out the greedy policy of weights[r] ``episodes`` times from I for every run r.

    weights: (R, A, F). rewards: RewardSpec (for the travel return). Two rng.normal draws per
    step. out: MCCounts, accumulated in place.
    """
    step_cost = rewards.step_cost
    goal_reward = rewards.goal_reward
    counts, steps, travel_sums = out.counts, out.steps, out.travel
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.moves
    noise_std, segment = model.noise_std, model.segment
    x0 = model.start[0]
    y0 = model.start[1]
    zig = ZIG
    for r in prange(weights.shape[0]):
        wr = weights[r]
        rs = load(rng, r)
        q = np.empty(wr.shape[0])
        # One tiling: the greedy policy is a table over tiles (features.tile_policy_table).
        tabular = spec.kind == TILE and spec.n_active == 1
        table = tile_policy_table(spec, wr)
        for _ in range(episodes):
            x = x0
            y = y0
            t = 0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                if tabular:
                    a = table[active_index(spec, 0, x, y)]
                else:
                    a = _greedy_at(spec, wr, x, y, q)
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
                x2, y2 = move(beta, noise_std, x, y, a, n1, n2)
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                if kind != CELL_SAFE:
                    outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                    break
                x = x2
                y = y2
            tally(counts, steps, travel_sums, r, outcome, t, step_cost, goal_reward)
        store(rng, r, rs)


def mc_continuous(
    model: ContinuousModel,
    spec: FeatureSpec,
    weights: np.ndarray,
    rewards: RewardSpec,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
    group: np.ndarray | None = None,
    chunker: Chunker | None = None,
) -> MCCounts:
    """Monte Carlo rollouts of each run's greedy policy; weights (R, A, F), rng (R, 4) (copied).

    group: e.g. each run's eta; runs are dealt out over threads by ``interleaved(group)`` (speed
    only: results do not depend on it). ``chunker``: as ``q_learning``'s.
    """
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    return ordered_rollouts(
        _mc_continuous, (model, spec), weights, rewards, episodes, max_steps, rng, group, chunker
    )


@jit
def _trajectories_continuous(model, spec, w, max_steps, noise, state, paths, outcomes):
    """Episodes of one greedy policy from I; paths (n, max_steps + 1, 2) NaN-filled in place."""
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.moves
    q = np.empty(w.shape[0])
    zig = ZIG
    rs = (state[0], state[1], state[2], state[3])
    for i in range(paths.shape[0]):
        x = model.start[0]
        y = model.start[1]
        paths[i, 0, 0] = x
        paths[i, 0, 1] = y
        outcome = OUTCOME_TIMEOUT
        for t in range(max_steps):
            a = _greedy_at(spec, w, x, y, q)
            n1 = 0.0
            n2 = 0.0
            if noise:
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
            x2, y2 = move(beta, model.noise_std, x, y, a, n1, n2)
            kind = classify(box, obstacles, goals, model.segment, x, y, x2, y2)
            paths[i, t + 1, 0] = x2
            paths[i, t + 1, 1] = y2
            if kind != CELL_SAFE:
                outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                break
            x = x2
            y = y2
        outcomes[i] = outcome


def trajectories_continuous(
    model: ContinuousModel,
    spec: FeatureSpec,
    weights: np.ndarray,
    n: int,
    max_steps: int,
    rng: np.ndarray | None = None,
    noise: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` episodes of one greedy policy from I (for plotting, Figs. 7 and 8a).

    weights: (A, F) one run's SARSA weights. rng: (4,) uint64 SFC64 state (not modified), e.g.
    ``Runs.streams(master, PHASE_MC)[r]`` -- then the noisy episodes are the first ``n`` of
    ``mc_continuous`` for that run; not needed when ``noise=False`` (noise-free dynamics: every
    episode is the same). Returns paths (n, max_steps + 1, 2) float64, the visited points from
    I to the terminal end point, NaN after the episode ends, and outcomes (n,) int64
    OUTCOME_GOAL / OUTCOME_FAIL / OUTCOME_TIMEOUT.
    """
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    if weights.ndim != 2 or weights.shape[1] != spec.n_features:
        raise ValueError(f"trajectories_continuous takes one run's weights (A, {spec.n_features})")
    if rng is None:
        if noise:
            raise ValueError("trajectories_continuous: noisy episodes need an rng state (4,)")
        rng = np.zeros(4, dtype=np.uint64)
    if np.asarray(rng).shape != (4,):
        raise ValueError("rng must be one (4,) uint64 SFC64 state")
    paths = np.full((int(n), int(max_steps) + 1, 2), np.nan)
    outcomes = np.empty(int(n), dtype=np.int64)
    _trajectories_continuous(
        model, spec, weights, int(max_steps), bool(noise), np.array(rng, dtype=np.uint64), paths, outcomes
    )
    return paths, outcomes


# --------------------------------------------------------------------------------------------
# Policies that riskrl did not learn (`riskrl evaluate`)


@jit_parallel
def _mc_grid_stochastic(model, action_cdf, rewards, episodes, max_steps, rng, out):
    """As ``_mc_grid`` for randomised policies: action_cdf (R, S, A) cumulative action
    probabilities per state (last = 1); each step draws one uniform for the action, then one
    for the move."""
    counts, steps, travel_sums = out.counts, out.steps, out.travel
    next_state, cdf, kinds = model.next_state, model.cdf, model.kind
    start = model.start
    starts, start_cdf, _ = start_arrays(model)
    last = action_cdf.shape[2] - 1
    for r in prange(action_cdf.shape[0]):
        pr = action_cdf[r]
        rs = load(rng, r)  # the run's SFC64 state, kept in registers (as _mc_grid)
        for _ in range(episodes):
            s = start
            if n_starts(model, starts) > 1:  # a start distribution: one draw (a grid has one start)
                rs, u = draw(rs)
                s = start_from(model, starts, start_cdf, u)
            t = 0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                rs, u = draw(rs)
                a = 0
                while a < last and u >= pr[s, a]:
                    a += 1
                rs, u = draw(rs)
                s2 = model_step(model, next_state, cdf, s, a, u)
                t += 1
                kind = kinds[s2]
                if kind != CELL_SAFE:
                    outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                    break
                s = s2
            tally(counts, steps, travel_sums, r, outcome, t, rewards.step_cost, rewards.goal_reward)
        store(rng, r, rs)


def mc_grid_stochastic(
    model: GridModel | FiniteModel,
    policy: np.ndarray,
    rewards: RewardSpec,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
) -> MCCounts:
    """Monte Carlo of randomised grid policies: policy (R, S, A) action probabilities (rows
    summing to 1), rng (R, 4) (copied). Counts as ``mc_grid``."""
    model = kernel_form(model)  # the shape the grid kernels are compiled for
    action_cdf = np.cumsum(np.asarray(policy, dtype=np.float64), axis=2)
    action_cdf[:, :, -1] = 1.0  # the last action catches every u < 1
    out = empty_counts(action_cdf.shape[0])
    _mc_grid_stochastic(
        model, np.ascontiguousarray(action_cdf), rewards.typed(), int(episodes), int(max_steps),
        rng.copy(), out,
    )  # fmt: skip
    return out


@jit_parallel
def _mc_lattice(model, table, lattice, rewards, episodes, max_steps, rng, out):
    """Roll out lattice policies from I: table (R, NX, NY) int64 actions of the lattice cells,
    lattice = (x_low, y_low, hx, hy) the lower corner of cell (0, 0) and the cell size; a point
    acts as the cell it lies in (indices clamped to the table). Two normals per step."""
    counts, steps, travel_sums = out.counts, out.steps, out.travel
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.moves
    noise_std, segment = model.noise_std, model.segment
    nx = table.shape[1]
    ny = table.shape[2]
    zig = ZIG
    for r in prange(table.shape[0]):
        tr = table[r]
        rs = load(rng, r)
        for _ in range(episodes):
            x = model.start[0]
            y = model.start[1]
            t = 0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                i = min(max(int(np.floor((x - lattice[0]) / lattice[2])), 0), nx - 1)
                j = min(max(int(np.floor((y - lattice[1]) / lattice[3])), 0), ny - 1)
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
                x2, y2 = move(beta, noise_std, x, y, tr[i, j], n1, n2)
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                if kind != CELL_SAFE:
                    outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                    break
                x = x2
                y = y2
            tally(counts, steps, travel_sums, r, outcome, t, rewards.step_cost, rewards.goal_reward)
        store(rng, r, rs)


def mc_lattice(
    model: ContinuousModel,
    table: np.ndarray,
    lattice: np.ndarray,
    rewards: RewardSpec,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
) -> MCCounts:
    """Monte Carlo of action tables on a lattice of cells (see ``_mc_lattice``): table
    (R, NX, NY), lattice (4,) (x_low, y_low, hx, hy), rng (R, 4) (copied)."""
    out = empty_counts(table.shape[0])
    _mc_lattice(
        model, np.ascontiguousarray(table, dtype=np.int64), np.asarray(lattice, dtype=np.float64),
        rewards.typed(), int(episodes), int(max_steps), rng.copy(), out,
    )  # fmt: skip
    return out


@jit_parallel
def _mc_lattice_angles(model, table, speeds, lattice, rewards, episodes, max_steps, rng, out):
    """``_mc_lattice`` for heading angles: table (R, NX, NY) float64 angles (radians, wrapped
    by ``move_heading``), speeds (R, NX, NY) their speed factors (ones without a speed factor:
    the step is then ``move_angle``'s bit for bit), the step ``move_heading``; the same draws
    (two normals per step)."""
    counts, steps, travel_sums = out.counts, out.steps, out.travel
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.step
    noise_std, segment = model.noise_std, model.segment
    nx = table.shape[1]
    ny = table.shape[2]
    zig = ZIG
    for r in prange(table.shape[0]):
        tr = table[r]
        sr = speeds[r]
        rs = load(rng, r)
        for _ in range(episodes):
            x = model.start[0]
            y = model.start[1]
            t = 0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                i = min(max(int(np.floor((x - lattice[0]) / lattice[2])), 0), nx - 1)
                j = min(max(int(np.floor((y - lattice[1]) / lattice[3])), 0), ny - 1)
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
                x2, y2 = move_heading(beta, noise_std, x, y, tr[i, j], sr[i, j], n1, n2)
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                if kind != CELL_SAFE:
                    outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                    break
                x = x2
                y = y2
            tally(counts, steps, travel_sums, r, outcome, t, rewards.step_cost, rewards.goal_reward)
        store(rng, r, rs)


def mc_lattice_angles(
    model: ContinuousModel,
    table: np.ndarray,
    lattice: np.ndarray,
    rewards: RewardSpec,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
) -> MCCounts:
    """Monte Carlo of heading-angle tables on a lattice of cells (``_mc_lattice_angles``, as
    ``mc_lattice``): table (R, NX, NY) float64 radians or, with a speed factor, (R, NX, NY, 2)
    (angle, speed), lattice (4,), rng (R, 4) (copied)."""
    table = np.asarray(table, dtype=np.float64)
    if table.ndim == 4:
        angles, speeds = table[..., 0], table[..., 1]
    else:
        angles, speeds = table, np.ones(table.shape)
    out = empty_counts(table.shape[0])
    _mc_lattice_angles(
        model, np.ascontiguousarray(angles), np.ascontiguousarray(speeds),
        np.asarray(lattice, dtype=np.float64), rewards.typed(), int(episodes), int(max_steps),
        rng.copy(), out,
    )  # fmt: skip
    return out
