"""Near-optimal reference for the continuous world (Section III) by dynamic programming.

Discretisation. The open safe box is cut into ``resolution x resolution`` cells; cell (i, j)
stands for its centre. A cell's kind is the kind of its centre point (``envs.continuous.classify``
of a zero-length step: outside the box / in an obstacle -> unsafe, in a goal -> goal). From a
centre ``c`` action ``a`` moves to ``c + beta_a + n`` with ``n ~ N(0, sigma^2 I)`` (eqs. 17, 18);
the noise is independent per axis, so the probability of landing in cell (i', j') is the product
of two 1-D Gaussian interval masses, and the mass outside the box is a failure. This Gaussian
step kernel makes a finite absorbing MDP whose Bellman backup is two small matrix products per
action, ``Q_a = -lambda + Mx_a W My_a^T - eta * P(out of box)``, with ``W`` = V on safe cells,
R^G on goal cells and -eta on obstacle cells.

Solution. Value iteration (gamma = 1, Lagrangian reward of eq. 10, ties to the lowest action
index) gives the greedy cell policy. The start I is not a cell centre: its Q(I, .) is a one-step
backup from the exact point I, and I's action is the argmax of that. The policy is then rolled
out by Monte Carlo in the true continuous dynamics (``envs.continuous.move`` / ``classify``: the
real Gaussian steps, the real geometry, ``collision: segment`` if configured), each state acting
as its cell does; P_fail gets a 95% Wilson interval. The DP model's own values from I
(``*_dp`` columns) measure the discretisation; ``resolution`` defaults to a value at which
halving the cell size changes the paper domain's P_fail by < 0.01 (docs/exact-results.md).

Scope: the DP models endpoint collisions (a step's end point decides its outcome); with
``collision: segment`` the DP policy is still evaluated exactly as the world behaves, it is just
not optimised for corner-cutting steps. Non-terminating policies: with lambda > 0 their value is
-inf and value iteration never picks them; with lambda = 0 value iteration may return a policy
that parks in the safe set (P_fail + P_goal < 1 in the DP model, timeouts in the MC).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import prange

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT, RewardSpec
from riskrl.base import rng as rngmod
from riskrl.base.jit import jit_parallel
from riskrl.base.stats import wilson_interval
from riskrl.envs.continuous import (
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    ContinuousModel,
    classify,
    move,
)

# Default cells per axis of the box: halving the cell size (120 -> 240) changes the DP P_fail of
# the paper domain's reference by ~0.001 at eta = 15 and 70 (60 -> 120: ~0.006); see
# docs/exact-results.md. Multiples of 6 put the paper domain's 0.1-grid edges on cell edges.
DEFAULT_RESOLUTION = 120
# Etas of the approximate breakpoint sweep, and its resolution (at most the reference's): at 60
# cells per axis one value iteration costs ~1/8 of one at 120, and P_fail differs by ~0.006.
DEFAULT_SWEEP = 41
SWEEP_RESOLUTION = 60


@dataclass
class DPGrid:
    """The discretised world.

    kind: (N, N) [ix, iy] CELL_SAFE / CELL_UNSAFE / CELL_GOAL of the cell centres.
    """

    model: ContinuousModel
    edges_x: np.ndarray  # (N + 1,)
    edges_y: np.ndarray  # (N + 1,)
    kind: np.ndarray  # (N, N) int64

    @property
    def n(self) -> int:
        return self.kind.shape[0]

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        return 0.5 * (self.edges_x[:-1] + self.edges_x[1:]), 0.5 * (self.edges_y[:-1] + self.edges_y[1:])


def build_dp_grid(model: ContinuousModel, resolution: int) -> DPGrid:
    if resolution < 4:
        raise ValueError(f"resolution must be >= 4, got {resolution}")
    x0, y0, x1, y1 = model.box
    ex, ey = np.linspace(x0, x1, resolution + 1), np.linspace(y0, y1, resolution + 1)
    cx, cy = 0.5 * (ex[:-1] + ex[1:]), 0.5 * (ey[:-1] + ey[1:])
    kind = np.empty((resolution, resolution), dtype=np.int64)
    for i, x in enumerate(cx):
        for j, y in enumerate(cy):
            kind[i, j] = classify(model.box, model.obstacles, model.goals, False, x, y, x, y)
    return DPGrid(model, ex, ey, kind)


def _step_vector(model: ContinuousModel, a: int) -> tuple[float, float]:
    return move(model.moves, 0.0, 0.0, 0.0, a, 0.0, 0.0)


def interval_masses(means: np.ndarray, edges: np.ndarray, sigma: float) -> np.ndarray:
    """(M, N) probability that mean + N(0, sigma^2) lands in each of the N cells of ``edges``."""
    if sigma > 0:
        from scipy.special import ndtr  # deferred: import riskrl.gym does without scipy

        cdf = ndtr((edges[None, :] - means[:, None]) / sigma)
        return np.diff(cdf, axis=1)
    return ((edges[None, :-1] <= means[:, None]) & (means[:, None] < edges[None, 1:])).astype(float)


@dataclass
class Kernel:
    """Per-action 1-D masses: mx[a] (N, N) from cell centres, sx[a] (N,) from the start."""

    mx: np.ndarray  # (A, N, N)
    my: np.ndarray  # (A, N, N)
    out: np.ndarray  # (A, N, N) P(end point outside the box) from each cell centre
    sx: np.ndarray  # (A, N)
    sy: np.ndarray  # (A, N)
    s_out: np.ndarray  # (A,)


def gaussian_kernel(grid: DPGrid) -> Kernel:
    m = grid.model
    cx, cy = grid.centres()
    sigma = m.noise_std
    mx, my, out, sx, sy, s_out = [], [], [], [], [], []
    for a in range(m.moves.shape[0]):
        dx, dy = _step_vector(m, a)
        mx.append(interval_masses(cx + dx, grid.edges_x, sigma))
        my.append(interval_masses(cy + dy, grid.edges_y, sigma))
        out.append(1.0 - np.outer(mx[-1].sum(axis=1), my[-1].sum(axis=1)))
        sx.append(interval_masses(np.array([m.start[0] + dx]), grid.edges_x, sigma)[0])
        sy.append(interval_masses(np.array([m.start[1] + dy]), grid.edges_y, sigma)[0])
        s_out.append(1.0 - sx[-1].sum() * sy[-1].sum())
    return Kernel(*(np.array(v) for v in (mx, my, out, sx, sy, s_out)))


def _backup(k: Kernel, w: np.ndarray, out_value: float, const: float) -> np.ndarray:
    """(A, N, N): const + E[w(next cell)] + out_value * P(out of box), from every centre."""
    # One stacked matmul per factor: NumPy calls the same BLAS gemm on each (N, N) slice as the
    # per-action ``k.mx[a] @ w @ k.my[a].T`` did (bit for bit the same Q), with one Python call
    # instead of A (3x faster with 64 headings at 120 cells).
    return const + np.matmul(np.matmul(k.mx, w), k.my.transpose(0, 2, 1)) + out_value * k.out


def _start_backup(k: Kernel, w: np.ndarray, out_value: float, const: float) -> np.ndarray:
    return np.array([const + k.sx[a] @ w @ k.sy[a] + out_value * k.s_out[a] for a in range(k.mx.shape[0])])


@dataclass
class DPSolution:
    """Greedy DP policy: ``policy`` (N, N) cell actions, ``start_action``, Q(I, .) and V on cells."""

    eta: float
    policy: np.ndarray
    start_action: int
    q_start: np.ndarray  # (A,)
    v: np.ndarray  # (N, N)
    sweeps: int


def value_iteration_dp(
    grid: DPGrid,
    kernel: Kernel,
    step_cost: float,
    goal_reward: float,
    eta: float,
    v0: np.ndarray | None = None,
    tol: float = 1e-9,
    max_sweeps: int = 100_000,
) -> DPSolution:
    """Value iteration of the discretised Lagrangian problem (eq. 9); v0 warm-starts it."""
    safe, goal = grid.kind == CELL_SAFE, grid.kind == CELL_GOAL
    terminal_w = np.where(goal, goal_reward, -eta)
    v = np.zeros(grid.kind.shape) if v0 is None else v0.copy()
    sweep = 0
    for sweep in range(1, max_sweeps + 1):  # noqa: B007 (reported below)
        w = np.where(safe, v, terminal_w)
        q = _backup(kernel, w, -eta, -step_cost)
        v_new = np.where(safe, q.max(axis=0), 0.0)
        delta = np.max(np.abs(v_new - v))
        v = v_new
        if delta < tol:
            break
    else:
        raise RuntimeError(f"DP value iteration did not converge in {max_sweeps} sweeps (eta = {eta})")
    w = np.where(safe, v, terminal_w)
    q = _backup(kernel, w, -eta, -step_cost)
    best = q.max(axis=0, keepdims=True)
    policy = np.argmax(q >= best - 1e-9 * np.maximum(1.0, np.abs(best)), axis=0)
    q_start = _start_backup(kernel, w, -eta, -step_cost)
    start_action = int(np.argmax(q_start >= q_start.max() - 1e-9 * max(1.0, abs(q_start.max()))))
    return DPSolution(float(eta), policy, start_action, q_start, v, sweep)


def evaluate_dp(
    grid: DPGrid,
    kernel: Kernel,
    sol: DPSolution,
    tol: float = 1e-12,
    max_steps: int = 1_000_000,
    horizon: int | None = None,
) -> dict[str, float]:
    """P_fail, P_goal and expected steps of the DP policy from I in the discretised model.

    Propagates the distribution over cells forward from I (one array, 2 matrix products per
    action and step) until the probability still running is below ``tol``; mass left then is
    reported as ``p_running_dp`` (a policy that parks in the safe set keeps it forever).
    With ``horizon`` H, the same pass also gives the values within H steps (the Monte Carlo
    event): ``p_fail_dp_capped``, ``p_goal_dp_capped``, ``steps_dp_capped`` (E[min(T, H)])
    and ``p_timeout_dp_capped`` (still running after H steps).
    """
    safe = grid.kind == CELL_SAFE
    # Only the actions the policy takes in some safe cell (an unused one adds nothing: skipping
    # it changes no sum), so K headings cost what the few used ones do.
    pick = [(a, p) for a in range(kernel.mx.shape[0]) if (p := (sol.policy == a) & safe).any()]
    a0 = sol.start_action

    def push(d: np.ndarray, p_fail: float) -> tuple[np.ndarray, float]:
        nxt = np.zeros_like(d)
        for a, p in pick:
            da = np.where(p, d, 0.0)
            if not da.any():
                continue
            p_fail += float(np.sum(da * kernel.out[a]))
            nxt += kernel.mx[a].T @ da @ kernel.my[a]
        return nxt, p_fail

    first = np.outer(kernel.sx[a0], kernel.sy[a0])  # distribution after the first step
    return propagate(grid, first, float(kernel.s_out[a0]), push, tol, max_steps, horizon)


def propagate(
    grid: DPGrid,
    d: np.ndarray,
    p_fail: float,
    push,
    tol: float = 1e-12,
    max_steps: int = 1_000_000,
    horizon: int | None = None,
) -> dict[str, float]:
    """``evaluate_dp``'s pass for any policy: ``d`` the distribution over cells after the first
    step (``p_fail`` its mass out of the box), ``push(d, p_fail) -> (d', p_fail')`` one step of
    the policy from the safe cells' mass ``d`` (adding what leaves the box to p_fail); the mass
    reaching unsafe / goal cells is counted, the safe cells' pushed on until less than ``tol``
    is still running (or ``max_steps`` steps). Keys as ``evaluate_dp``'s."""
    safe, goal, unsafe = grid.kind == CELL_SAFE, grid.kind == CELL_GOAL, grid.kind == CELL_UNSAFE
    p_goal, steps = 0.0, 1.0
    running = 1.0
    capped = None
    for t in range(max_steps):
        p_fail += float(d[unsafe].sum())
        p_goal += float(d[goal].sum())
        d = np.where(safe, d, 0.0)
        running = float(d.sum())
        if t + 1 == horizon:  # d is the distribution after step t + 1 = H
            capped = (p_fail, p_goal, steps, running)
        if running < tol:
            break
        steps += running
        d, p_fail = push(d, p_fail)
    out = {"p_fail_dp": p_fail, "p_goal_dp": p_goal, "steps_dp": steps, "p_running_dp": running}
    if horizon is not None:  # not reached: every episode ended before H (or H > max_steps)
        names = ("p_fail_dp_capped", "p_goal_dp_capped", "steps_dp_capped", "p_timeout_dp_capped")
        out |= dict(zip(names, capped or (p_fail, p_goal, steps, running), strict=True))
    return out


# --------------------------------------------------------------------------------------------
# Monte Carlo of a cell policy in the true continuous dynamics


@jit_parallel
def _mc_cell_policy(model, policy, start_action, rewards, episodes, max_steps, rng, counts, totals):
    """Roll out the cell policy: run r of R does ``episodes`` episodes with stream rng[r].

    policy: (N, N) int64 actions of the box's cells; start_action: I's action.
    rewards: RewardSpec. counts: (R, 3) OUTCOME_GOAL / OUTCOME_FAIL / OUTCOME_TIMEOUT.
    totals: (R, 3) steps, sum and sum of squares of the travel return.
    """
    box, obstacles, goals, segment = model.box, model.obstacles, model.goals, model.segment
    beta, sigma = model.moves, model.noise_std
    step_cost = rewards.step_cost
    goal_reward = rewards.goal_reward
    n = policy.shape[0]
    hx = (box[2] - box[0]) / n
    hy = (box[3] - box[1]) / n
    for r in prange(rng.shape[0]):
        state = rng[r]
        for _ in range(episodes):
            x = model.start[0]
            y = model.start[1]
            a = start_action
            t = 0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                n1, n2 = rngmod.normal_pair(state)
                x2, y2 = move(beta, sigma, x, y, a, n1, n2)
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                if kind != CELL_SAFE:
                    outcome = OUTCOME_FAIL if kind == CELL_UNSAFE else OUTCOME_GOAL
                    break
                x, y = x2, y2
                i = min(max(int(math.floor((x - box[0]) / hx)), 0), n - 1)
                j = min(max(int(math.floor((y - box[1]) / hy)), 0), n - 1)
                a = policy[i, j]
            travel = -step_cost * t + (goal_reward if outcome == OUTCOME_GOAL else 0.0)
            counts[r, outcome] += 1
            totals[r, 0] += t
            totals[r, 1] += travel
            totals[r, 2] += travel * travel


def mc_cell_policy(
    model: ContinuousModel,
    sol: DPSolution,
    rewards: RewardSpec,
    episodes: int,
    max_steps: int,
    master_seed: int,
    chunks: int = 8,
    confidence: float = 0.95,
) -> dict[str, float]:
    """Monte Carlo P_fail (Wilson interval), P_goal, steps and travel return of a DP policy.

    ``episodes`` are split over ``chunks`` streams (seed indices 0..chunks-1 of the validation
    phase of ``master_seed``), so the result does not depend on the thread count.
    """
    per = -(-int(episodes) // chunks)
    rng = rngmod.stream_states(master_seed, np.arange(chunks), rngmod.PHASE_VALIDATE).copy()
    counts = np.zeros((chunks, 3), dtype=np.int64)
    totals = np.zeros((chunks, 3))
    _mc_cell_policy(
        model,
        np.ascontiguousarray(sol.policy, dtype=np.int64),
        np.int64(sol.start_action),
        rewards.typed(),
        per,
        int(max_steps),
        rng,
        counts,
        totals,
    )
    c, tot = counts.sum(axis=0), totals.sum(axis=0)
    n = int(c.sum())
    low, high = wilson_interval(c[OUTCOME_FAIL], n, confidence)
    return {
        "p_fail": c[OUTCOME_FAIL] / n,
        "p_fail_low": float(low),
        "p_fail_high": float(high),
        "p_goal": c[OUTCOME_GOAL] / n,
        "p_timeout": c[OUTCOME_TIMEOUT] / n,
        "steps": tot[0] / n,
        "travel_return": tot[1] / n,
        "travel_return_se": math.sqrt(max(tot[2] / n - (tot[1] / n) ** 2, 0.0) / n),
        "mc_episodes": n,
    }


# --------------------------------------------------------------------------------------------
# The reference: a discretised world and its solutions


@dataclass
class ContinuousReference:
    """The DP model of a continuous world at one resolution (cells and Gaussian step kernel)."""

    grid: DPGrid
    kernel: Kernel

    @classmethod
    def build(cls, model: ContinuousModel, resolution: int | None = None) -> ContinuousReference:
        grid = build_dp_grid(model, resolution or DEFAULT_RESOLUTION)
        return cls(grid, gaussian_kernel(grid))

    def solve(
        self, step_cost: float, goal_reward: float, eta: float, v0: np.ndarray | None = None
    ) -> DPSolution:
        return value_iteration_dp(self.grid, self.kernel, step_cost, goal_reward, eta, v0)

    def evaluate(self, sol: DPSolution) -> dict[str, float]:
        return evaluate_dp(self.grid, self.kernel, sol)


def sweep_etas(eta_max: float, n: int = DEFAULT_SWEEP) -> np.ndarray:
    return np.linspace(0.0, float(eta_max), n)


@dataclass
class Segment:
    """One interval [eta_low, eta_high] of the approximate step function, with a policy solved
    inside it and its DP-model values from I (``evaluate_dp``)."""

    eta_low: float
    eta_high: float
    solution: DPSolution
    values: dict[str, float]


def reference_breakpoints(
    ref: ContinuousReference,
    step_cost: float,
    goal_reward: float,
    eta_max: float,
    n_eta: int = DEFAULT_SWEEP,
    progress: Callable[[str], None] = lambda _: None,
    route_tol: float = 1e-3,
    p_tol: float = 1e-9,
    value_tol: float = 1e-7,
) -> list[Segment]:
    """Approximate breakpoints of the DP reference: an eta sweep refined by bisection.

    Value iteration (warm-started) at ``n_eta`` equally spaced etas on [0, eta_max]. Two solved
    etas "agree" when their start actions (routes) are equal and their DP P_fail differ by at
    most ``p_tol``. Every sweep interval whose ends disagree is split recursively (each part
    whose ends disagree again) until the brackets are at most ``route_tol`` wide; a boundary is
    placed at the middle of each final bracket. The split point is the eta where the two ends'
    values travel - eta * P_fail cross if that lies inside the bracket (then, if the DP optimum
    there beats neither by more than ``value_tol``, that crossing is the boundary, exactly), else
    the middle. The midpoint of every sweep interval whose ends agree is solved too, and split
    the same way if it disagrees. Each segment is one interval between boundaries with a policy
    solved inside it (the DP model's values from I, no Monte Carlo, at the resolution of
    ``ref``; ``riskrl solve`` uses at most ``SWEEP_RESOLUTION`` cells per axis for the sweep, to
    stay within a minute).

    Why this finds the routes: V(eta) = max over policies of travel - eta * P_fail is convex, so
    the optimal policy's P_fail is non-increasing in eta; where it is equal at two etas it is
    constant in between, and every optimal policy in between has the same (P_fail, travel).
    Limitations: that holds for the exact optimum of the DP model, and value iteration stops at
    a tolerance; a policy optimal only on an eta interval narrower than ``route_tol`` (two changes
    inside one final bracket are reported as one), or one that beats its neighbours by at most
    ``value_tol`` at their crossing, is not reported. The values are those of the discretised
    model, not of the continuous world.
    """

    def point(eta: float, v0) -> tuple[float, DPSolution, dict[str, float]]:
        sol = ref.solve(step_cost, goal_reward, float(eta), v0)
        return float(eta), sol, ref.evaluate(sol)

    def agree(a, b) -> bool:
        return a[1].start_action == b[1].start_action and abs(a[2]["p_fail_dp"] - b[2]["p_fail_dp"]) <= p_tol

    def travel(p) -> float:
        return -step_cost * p[2]["steps_dp"] + goal_reward * p[2]["p_goal_dp"]

    def refine(lo, hi, out: list) -> None:
        """Append (boundary, point right of it) for each change between lo and hi, in order."""
        todo = [(lo, hi)]  # a stack, left part on top: no recursion depth limit
        while todo:
            lo, hi = todo.pop()
            if agree(lo, hi):
                continue
            if hi[0] - lo[0] <= route_tol:
                out.append((0.5 * (lo[0] + hi[0]), hi))
                continue
            # Split where the two policies' values travel - eta * P_fail cross (the breakpoint
            # if no third policy is better there), else (no crossing well inside) in the middle.
            split = 0.5 * (lo[0] + hi[0])
            dp_ = lo[2]["p_fail_dp"] - hi[2]["p_fail_dp"]
            cross = (travel(lo) - travel(hi)) / dp_ if dp_ > p_tol else math.nan
            margin = 0.25 * route_tol
            crossing = lo[0] + margin < cross < hi[0] - margin
            if crossing:
                split = cross
            mid = point(split, lo[1].v)
            if crossing and mid[1].q_start.max() <= travel(lo) - split * lo[2]["p_fail_dp"] + value_tol:
                out.append((split, hi))  # nothing beats lo and hi at their crossing
                continue
            todo.append((mid, hi))
            todo.append((lo, mid))

    pts = []
    v = None
    for eta in sweep_etas(eta_max, n_eta):
        pts.append(point(float(eta), v))
        v = pts[-1][1].v
    changes: list = []
    for lo, hi in zip(pts[:-1], pts[1:], strict=True):
        if agree(lo, hi):
            mid = point(0.5 * (lo[0] + hi[0]), lo[1].v)
            if agree(lo, mid) and agree(mid, hi):
                continue
            refine(lo, mid, changes)
            refine(mid, hi, changes)
        else:
            refine(lo, hi, changes)
    progress(
        f"solve: DP eta sweep, {n_eta} etas on [0, {eta_max:g}] at resolution {ref.grid.n}, "
        f"{len(changes)} changes located to {route_tol:g}"
    )
    bounds = [(0.0, pts[0])] + changes
    return [
        Segment(low, float(eta_max) if k == len(bounds) - 1 else bounds[k + 1][0], sol, dp)
        for k, (low, (_, sol, dp)) in enumerate(bounds)
    ]
