"""``riskrl evaluate`` in the continuous world: callables and lattice tables, Monte Carlo in the
true dynamics and the DP model's value of the policy.

Policies:

* a Python callable ``module:function`` mapping an (n, 2) float64 array of states to n actions
  (0..3 = N, W, S, E; with ``env.actions: {type: headings, count: K}`` heading indices 0..K-1
  or their names ``0deg``, ``22.5deg``, ...). The Monte Carlo loop steps every live episode
  together and calls it once per step (numpy, with ``envs.continuous.move_many`` /
  ``classify_many``: the kernels' step, element by element); noise from NumPy's SFC64 seeded
  with the seed's Monte Carlo stream.
* a CSV action table on a lattice: columns ``x, y, action``, the centres of a regular lattice of
  cells (``riskrl solve``'s continuous ``optimal_policy.csv``, ``eta`` / ``seed`` picking one);
  a point acts as the cell it lies in. The cells must cover the box; a centre may be missing only
  where it is not a safe point (in an obstacle, a goal or outside the box: such cells take the
  action of the nearest given centre). Evaluated in a Numba kernel (``algorithms.mc.mc_lattice``).

Beside the Monte Carlo: the policy in the DP model of ``exact.continuous_dp`` (the cell grid
of the DP reference, each cell acting as the policy does at its centre, I as the policy at I):
within the cap ``risk.max_steps`` (``p_fail_dp``, ``p_timeout_dp``, ``p_goal_dp``, ``steps_dp``,
``travel_return_dp``: the event the Monte Carlo measures) and without a cap (the same with
``_uncapped``, and ``p_running_dp_uncapped``), a discretisation.

``policy_digest``: the SHA-256 of what the policy does, from which ``riskrl evaluate`` derives
its default streams: a lattice's action table (after filling the cells without a safe centre)
and its geometry; any other policy (a callable) its actions at the centres of a
``PROBE`` x ``PROBE`` lattice of the box and at I, from one call (a callable that behaves the
same at those points gets the same streams).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT, RewardSpec
from riskrl.algorithms.mc import MCCounts, mc_lattice
from riskrl.base import rng as rngmod
from riskrl.base.errors import BadInput
from riskrl.base.risk_methods import MC
from riskrl.envs.continuous import (
    ACTIONS,
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    classify,
    classify_many,
    move_many,
)
from riskrl.exact.continuous_dp import DEFAULT_RESOLUTION, DPSolution, evaluate_dp
from riskrl.worlds.base import Progress
from riskrl.worlds.foreign import (
    ForeignPolicy,
    Selection,
    action_indices,
    call_foreign,
    column,
    load_callable,
    plain,
    read_csv,
    returned_array,
    select,
    selected_delta,
    source_of,
    start_text,
    where,
)
from riskrl.worlds.runs import Runs, mc_table

DP = "dp"  # evaluate's method name of the DP model's values (``--method dp``)
DP_MAX_STEPS = 20_000  # forward propagation of the DP model: what is still running then is reported
PROBE = 64  # policy_digest of a callable: its actions on PROBE x PROBE cell centres of the box


def read_continuous_policy(world, text: str, sel: Selection) -> ForeignPolicy:
    source = source_of(text, callables=True)
    if isinstance(source, tuple):
        fn = load_callable(*source)
        pol = ForeignPolicy(
            "callable", fn, text, float("nan") if sel.eta is None else float(sel.eta), int(sel.seed or 0)
        )
        actions_of(pol, world.model.start[None, :].copy(), world.action_names)  # fails early if broken
        return pol
    if source.suffix.lower() != ".csv":
        raise BadInput(
            f"policy {source}: expected a lattice .csv (x, y, action) or a callable module:function"
        )
    frame, eta, seed = select(read_csv(source), sel, source)
    table, lattice = _lattice(world, frame, source)
    return ForeignPolicy("lattice", (table, lattice), str(source), eta, seed, delta=selected_delta(frame))


def actions_of(pol: ForeignPolicy, states: np.ndarray, names: tuple[str, ...] = ACTIONS) -> np.ndarray:
    """(n,) int64 actions of the policy at (n, 2) states; BadInput if a callable raises or
    returns something else than n actions 0..A-1 (A = len(names), the world's action names)."""
    if pol.kind == "lattice":
        table, lat = pol.data
        i = np.clip(np.floor((states[:, 0] - lat[0]) / lat[2]).astype(np.int64), 0, table.shape[0] - 1)
        j = np.clip(np.floor((states[:, 1] - lat[1]) / lat[3]).astype(np.int64), 0, table.shape[1] - 1)
        return table[i, j]
    n, what = states.shape[0], f"policy {pol.name}"
    call = states.copy()
    out = call_foreign(
        what, lambda: pol.data(call), lambda e: f"raised {e} (called with {n} states of shape ({n}, 2))"
    )
    # Reading what it returned runs the user's code too (__array__, __len__, __str__...).
    return call_foreign(
        what,
        lambda: policy_actions(out, n, what, names),
        lambda e: f"returned something that is not {n} actions ({e})",
    )


def policy_actions(out: object, n: int, what: str, names: tuple[str, ...] = ACTIONS) -> np.ndarray:
    """(n,) int64 actions 0..A-1 (``names``: the world's, N W S E by default) from what a policy
    returned for n states; BadInput if it is not n actions. A tuple (actions, state), as
    Stable-Baselines3's ``model.predict`` returns, is refused with the fix rather than unpacked:
    riskrl does not guess what a tuple means."""
    top = f"0..{len(names) - 1}"
    # (n,) or (n, 1) first: a tuple of 2 scalar actions is 2 actions, not (actions, state)
    a = returned_array(out, what, ((n,), (n, 1)), "actions", f"{n} actions")
    if a.shape != (n,):
        raise BadInput(f"{what}: returned shape {a.shape} for {n} states; expected ({n},) actions {top}")
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a) | (a != np.round(a))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise BadInput(f"{what}: returned action {plain(a[i])} for state {i}; expected integers {top}")
        a = a.astype(np.int64)
    if a.dtype.kind not in "iuUSO":
        kinds = "(N, W, S, E)" if names == ACTIONS else "(heading indices)"
        raise BadInput(f"{what}: returned dtype {a.dtype}; expected actions {top} {kinds}")
    return action_indices(a, what, names=names)


def _lattice(world, frame, path: Path) -> tuple[np.ndarray, np.ndarray]:
    what = f"policy {path}"
    if not {"x", "y", "action"} <= set(frame.columns):
        raise BadInput(
            f"{what}: columns {list(frame.columns)}; expected x, y, action (a lattice of cell centres)"
        )
    x = column(frame, "x", what)
    y = column(frame, "y", what)
    missing = frame["action"].isna().to_numpy()
    if missing.any():
        i = int(np.flatnonzero(missing)[0])
        raise BadInput(f"{what}: {where(frame, i)} has no action value (is the file truncated?)")
    actions = action_indices(frame["action"].to_numpy(), what, frame.index, world.action_names)
    return lattice_table(world, x, y, actions, what)


def lattice_table(
    world, x: np.ndarray, y: np.ndarray, values: np.ndarray, what: str
) -> tuple[np.ndarray, np.ndarray]:
    """(NX, NY) table of ``values`` at the points (x, y): the centres of a regular lattice of
    cells covering the box (a cell whose centre is not a safe point may be missing: it takes the
    value of the nearest given centre); and the lattice (x_low, y_low, hx, hy). BadInput else."""
    axes = []
    for name, v in (("x", x), ("y", y)):
        u = np.unique(v)
        if u.size < 2:
            raise BadInput(f"{what}: the lattice needs at least 2 distinct {name} values")
        h = float(np.min(np.diff(u)))
        k = (u - u[0]) / h
        if not np.allclose(k, np.round(k), rtol=0, atol=1e-6):
            raise BadInput(f"{what}: the {name} values are not a regular lattice (spacing {h:g})")
        axes.append((u[0], h, int(round(k[-1])) + 1))
    (x0, hx, nx), (y0, hy, ny) = axes
    i = np.round((x - x0) / hx).astype(np.int64)
    j = np.round((y - y0) / hy).astype(np.int64)
    if len(np.unique(i * ny + j)) != len(i):
        raise BadInput(f"{what}: a lattice point appears more than once")
    box = world.model.box
    lo_x, lo_y, hi_x, hi_y = x0 - hx / 2, y0 - hy / 2, x0 + (nx - 0.5) * hx, y0 + (ny - 0.5) * hy
    tol = 1e-9 * max(1.0, float(np.max(np.abs(box))))
    if lo_x > box[0] + tol or lo_y > box[1] + tol or hi_x < box[2] - tol or hi_y < box[3] - tol:
        raise BadInput(
            f"{what}: the lattice cells cover [{lo_x:g}, {hi_x:g}] x [{lo_y:g}, {hi_y:g}], not the box "
            f"[{box[0]:g}, {box[2]:g}] x [{box[1]:g}, {box[3]:g}]"
        )
    table = np.zeros((nx, ny), dtype=values.dtype)
    given = np.zeros((nx, ny), dtype=bool)
    table[i, j] = values
    given[i, j] = True
    missing = np.argwhere(~given)
    if missing.size:
        m = world.model
        for a, b in missing:
            cx, cy = x0 + a * hx, y0 + b * hy
            if classify(m.box, m.obstacles, m.goals, False, cx, cy, cx, cy) == CELL_SAFE:
                raise BadInput(f"{what}: no action at the lattice point ({cx:g}, {cy:g}), a safe point")
        from scipy.ndimage import distance_transform_edt  # only for lattices with gaps

        _, (ii, jj) = distance_transform_edt(~given, return_indices=True)
        table = table[ii, jj]
    return table, np.array([lo_x, lo_y, hx, hy])


def mc_callable(
    world, pol: ForeignPolicy, stream: np.random.SeedSequence, step=None, episodes: int | None = None
) -> MCCounts:
    """Every episode stepped together, one policy call per step (see the module docstring);
    ``episodes`` of them (default ``risk.mc_episodes``). ``step(x, y, n1, n2) -> (x2, y2)``: the
    moves of the live episodes (default: the policy's actions, ``move_many``; a heading-angle
    policy passes its own, ``worlds.angle_eval``)."""
    exp, m = world.exp, world.model
    if step is None:

        def step(xs, ys, n1, n2):
            a = actions_of(pol, np.column_stack([xs, ys]), world.action_names)
            return move_many(m.moves, m.noise_std, xs, ys, a, n1, n2)

    n, cap = exp.risk.mc_episodes if episodes is None else int(episodes), exp.risk.max_steps
    gen = np.random.Generator(np.random.SFC64(stream))
    x = np.full(n, m.start[0])
    y = np.full(n, m.start[1])
    steps = np.zeros(n, dtype=np.int64)
    outcome = np.full(n, OUTCOME_TIMEOUT, dtype=np.int64)
    live = np.arange(n)
    for _ in range(cap):
        if live.size == 0:
            break
        xs, ys = x[live], y[live]
        noise = gen.standard_normal((live.size, 2))
        x2, y2 = step(xs, ys, noise[:, 0], noise[:, 1])
        kinds = classify_many(m.box, m.obstacles, m.goals, m.segment, xs, ys, x2, y2)
        steps[live] += 1
        x[live], y[live] = x2, y2
        outcome[live[kinds == CELL_GOAL]] = OUTCOME_GOAL
        outcome[live[kinds == CELL_UNSAFE]] = OUTCOME_FAIL
        live = live[kinds == CELL_SAFE]
    rw = exp.rewards
    travel = -rw.step_cost * steps + np.where(outcome == OUTCOME_GOAL, rw.goal_reward, 0.0)
    counts = np.bincount(outcome, minlength=3)[None, :].astype(np.int64)
    return MCCounts(counts, np.array([steps.sum()]), np.array([[travel.sum(), (travel * travel).sum()]]))


def mc_of(world, pol: ForeignPolicy, master: int, seed: int, phase: int, episodes: int) -> MCCounts:
    """``episodes`` Monte Carlo rollouts of a lattice or callable policy in the true dynamics from
    seed index ``seed``'s stream of ``phase`` under master seed ``master`` (a lattice in the
    kernel from its SFC64 state, a callable from NumPy's SFC64 of the same SeedSequence)."""
    if pol.kind == "lattice":
        table, lattice = pol.data
        streams = rngmod.stream_states(master, np.array([seed]), phase)
        rewards = RewardSpec.from_config(world.exp.rewards)
        return mc_lattice(
            world.model, table[None], lattice, rewards, episodes, world.exp.risk.max_steps, streams
        )
    return mc_callable(world, pol, rngmod.seed_sequence(master, seed, phase), episodes=episodes)


def check_action_callable(world, pol: ForeignPolicy, what: str) -> None:
    """A callable's output at the start: one of the world's actions (BadInput naming ``what``)."""
    start = world.model.start[None, :].astype(np.float64)
    policy_actions(pol.data(start.copy()), 1, what, world.action_names)


def evaluate_continuous(
    world, pol: ForeignPolicy, methods: list[str], progress: Progress
) -> dict[str, object]:
    """One evaluation.csv row: Monte Carlo (Wilson interval) and the policy in the DP model."""
    exp, m, names = world.exp, world.model, world.action_names
    row: dict[str, object] = {
        "start_action": start_text(
            np.eye(len(names))[actions_of(pol, m.start[None, :].copy(), names)[0]], names
        )
    }
    if MC in methods and exp.risk.mc_episodes > 0:
        progress(f"evaluate: Monte Carlo of a {pol.kind} policy, {exp.risk.mc_episodes:,} episodes")
        runs = Runs(np.array([pol.eta]), np.array([pol.seed]))
        rewards = RewardSpec.from_config(exp.rewards)
        if pol.kind == "lattice":
            table, lattice = pol.data
            streams = runs.streams(exp.train.seed, rngmod.PHASE_MC)
            mc = mc_lattice(
                m, table[None], lattice, rewards, exp.risk.mc_episodes, exp.risk.max_steps, streams
            )
        else:
            mc = mc_callable(world, pol, rngmod.seed_sequence(exp.train.seed, pol.seed, rngmod.PHASE_MC))
        row |= {k: np.asarray(v).ravel()[0] for k, v in mc_table(mc).items()}
    if DP in methods:
        row |= dp_values(world, pol, progress)
    return row


# evaluation.csv's name of each DP value (``exact.continuous_dp.evaluate_dp``'s names): no suffix
# within the cap risk.max_steps, as the Monte Carlo columns beside them; _uncapped without a cap
# (p_running_dp_uncapped: the mass still running when the propagation stopped, DP_MAX_STEPS).
DP_COLUMNS = {
    "p_fail_dp_capped": "p_fail_dp",
    "p_timeout_dp_capped": "p_timeout_dp",
    "p_goal_dp_capped": "p_goal_dp",
    "steps_dp_capped": "steps_dp",
    "p_fail_dp": "p_fail_dp_uncapped",
    "p_goal_dp": "p_goal_dp_uncapped",
    "steps_dp": "steps_dp_uncapped",
    "p_running_dp": "p_running_dp_uncapped",
}


def dp_values(
    world, pol: ForeignPolicy, progress: Progress, resolution: int = DEFAULT_RESOLUTION
) -> dict[str, float]:
    """The policy's values in the DP model (module docstring), within the cap and uncapped."""
    progress(f"evaluate: the policy in the DP model ({resolution} x {resolution} cells)")
    ref = world.dp_reference(resolution)
    cx, cy = ref.grid.centres()
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    names = world.action_names
    cells = actions_of(pol, np.column_stack([gx.ravel(), gy.ravel()]), names).reshape(gx.shape)
    start = int(actions_of(pol, world.model.start[None, :].copy(), names)[0])
    sol = DPSolution(float(pol.eta), cells, start, np.zeros(len(names)), np.zeros(gx.shape), 0)
    cap = world.exp.risk.max_steps
    values = evaluate_dp(ref.grid, ref.kernel, sol, max_steps=max(DP_MAX_STEPS, cap), horizon=cap)
    return dp_columns(world, values) | {"resolution": ref.grid.n}


def dp_columns(world, values: dict[str, float], tag: str = "") -> dict[str, float]:
    """evaluation.csv's DP columns (``DP_COLUMNS``) of ``evaluate_dp``'s values, each horizon's
    group followed by its travel return; ``tag`` goes before the horizon suffix (``_optimal``:
    ``p_fail_dp_optimal``, ``p_fail_dp_optimal_uncapped``)."""
    named = {name: values[k] for k, name in DP_COLUMNS.items()}
    rw, dp = world.exp.rewards, {}
    for suffix in ("", "_uncapped"):  # each group followed by its travel return
        dp |= {k.replace("_dp", "_dp" + tag): v for k, v in named.items() if k.endswith("_dp" + suffix)}
        steps, p_goal = named[f"steps_dp{suffix}"], named[f"p_goal_dp{suffix}"]
        dp[f"travel_return_dp{tag}{suffix}"] = -rw.step_cost * steps + rw.goal_reward * p_goal
    return dp


def policy_digest(world, pol: ForeignPolicy) -> bytes:
    """SHA-256 of the policy (module docstring)."""
    if pol.kind == "lattice":
        table, lattice = pol.data
        what = "lattice"
        parts = [np.ascontiguousarray(table, dtype=np.int64), np.ascontiguousarray(lattice, dtype=np.float64)]
    else:  # what it does at the probe points, whatever it is
        box = world.model.box
        cx = box[0] + (np.arange(PROBE) + 0.5) * (box[2] - box[0]) / PROBE
        cy = box[1] + (np.arange(PROBE) + 0.5) * (box[3] - box[1]) / PROBE
        gx, gy = np.meshgrid(cx, cy, indexing="ij")
        probe = np.vstack([np.column_stack([gx.ravel(), gy.ravel()]), world.model.start[None, :]])
        what = f"actions at {PROBE} x {PROBE} cell centres and I"
        parts = [np.ascontiguousarray(actions_of(pol, probe, world.action_names), dtype=np.int64)]
    h = hashlib.sha256(f"{what}\n".encode())
    for a in parts:
        h.update(f"{a.dtype.str} {a.shape}\n".encode() + a.tobytes())
    return h.digest()
