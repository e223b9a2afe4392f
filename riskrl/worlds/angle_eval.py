"""``riskrl evaluate`` of heading-angle policies: the continuous world with a free heading
(``env.actions: {type: continuous}``).

Policies:

* a Python callable ``module:function`` mapping an (n, 2) float64 array of states to n heading
  angles in radians (0 = east, counter-clockwise): shape (n,), or (n, 1) as a ``Box(-pi, pi,
  (1,))`` agent's ``predict`` returns. Stepped as ``worlds.continuous_eval``'s callables are
  (every live episode together, one call per step, noise from NumPy's SFC64 seeded with the
  seed's Monte Carlo stream), the move ``envs.continuous.move_heading_many``.
* a CSV angle table on a lattice: columns ``x, y, angle`` (radians), the centres of a regular
  lattice of cells, read as the continuous world's action lattices are
  (``continuous_eval.lattice_table``: the cells must cover the box, a missing centre only where
  it is not a safe point); ``eta`` / ``seed`` / ``delta`` columns pick one policy. Evaluated in a
  Numba kernel (``algorithms.mc.mc_lattice_angles``), ``ForeignPolicy.kind`` ``angle_lattice``.

Angles: every angle must be a finite float (an integer array is refused: it is most likely
action indices of a compass or heading world); one outside [-pi, pi) is wrapped into it
(``envs.continuous.wrap_angle``, as the kernels and ``riskrl/Continuous-v0`` do), so 3 pi / 2
and -pi / 2 are the same heading. NaN / inf, text, or a shape other than (n,) / (n, 1) is a
``BadInput`` naming the policy and the first bad state or line. A speed factor (an (n, 2)
output) is refused on a world without one.

A speed factor (``env.actions: {type: continuous, speed: true}``): a callable returns (n, 2)
float64, column 0 the angle, column 1 the speed factor v in [0, 1] scaling the step (the move
``envs.continuous.move_heading``); a lattice CSV has the columns ``x, y, angle, speed``. An (n,)
output on such a world is refused (ambiguous: full speed, or a policy written for the world
without speed?), and so is a speed outside [0, 1], NaN or inf, naming the policy and the first
bad state or line (the dynamics would clip it; a policy that says 1.3 is most likely wrong).
``moves_of`` turns a policy's output at (n, 2) states into (angles, speeds) (speeds all 1 on a
world without a speed factor): the one function every evaluation of such a policy steps by.

Judged by Monte Carlo (Wilson interval) in the true dynamics and (``--method dp``, as the other
continuous worlds) in the DP model, beside the free angle's DP optimum over its
``reference_headings`` K headings at the policy's eta (``worlds.angle_dp``).

``angle_digest``: the SHA-256 of what the policy does, from which its default streams derive: a
lattice's (wrapped) angle table and its geometry, a callable's wrapped angles at the centres of a
``continuous_eval.PROBE`` x ``PROBE`` lattice of the box and at I.
"""

from __future__ import annotations

import functools
import hashlib

import numpy as np

from riskrl.algorithms.common import RewardSpec
from riskrl.algorithms.mc import mc_lattice_angles
from riskrl.base import rng as rngmod
from riskrl.base.errors import BadInput
from riskrl.base.risk_methods import MC
from riskrl.envs.continuous import has_speed, move_heading_many, wrap_angles
from riskrl.worlds.angle_dp import heading_moves, move_dp_values
from riskrl.worlds.base import Progress
from riskrl.worlds.continuous_eval import DP, PROBE, lattice_table, mc_callable
from riskrl.worlds.foreign import (
    ForeignPolicy,
    Selection,
    call_foreign,
    column,
    load_callable,
    plain,
    read_csv,
    returned_array,
    select,
    selected_delta,
    source_of,
    where,
)
from riskrl.worlds.runs import mc_table

ANGLE_LATTICE = "angle_lattice"  # ForeignPolicy.kind of a lattice CSV of angles
ANGLE_METHODS = (MC, DP)  # evaluate's methods for angle policies


def read_angle_policy(world, text: str, sel: Selection) -> ForeignPolicy:
    source = source_of(text, callables=True)
    if isinstance(source, tuple):
        fn = load_callable(*source)
        pol = ForeignPolicy(
            "callable", fn, text, float("nan") if sel.eta is None else float(sel.eta), int(sel.seed or 0)
        )
        moves_of(world, pol, world.model.start[None, :].copy())  # fails early if broken
        return pol
    if source.suffix.lower() != ".csv":
        raise BadInput(
            f"policy {source}: expected a lattice .csv (x, y, angle) or a callable module:function"
        )
    frame, eta, seed = select(read_csv(source), sel, source)
    what = f"policy {source}"
    speed = has_speed(world.model)
    need = ("x", "y", "angle", "speed") if speed else ("x", "y", "angle")
    if not set(need) <= set(frame.columns):
        hint = " (this world's actions are heading angles, not action names)" if "action" in frame else ""
        raise BadInput(
            f"{what}: columns {list(frame.columns)}; expected {', '.join(need)} (radians"
            f"{', speed factors in [0, 1]' if speed else ''}, on a lattice of cell centres){hint}"
        )
    if not speed and "speed" in frame.columns:
        raise BadInput(
            f"{what}: has a speed column, but this world has no speed factor (env.actions: "
            "{type: continuous, speed: true}); drop the column or evaluate on a speed world"
        )
    # column: a missing cell (a truncated file), text, NaN or inf is refused naming its line
    x, y, angles = (column(frame, c, what) for c in ("x", "y", "angle"))
    table, lattice = lattice_table(world, x, y, wrap_angles(np.asarray(angles, dtype=np.float64)), what)
    if speed:
        speeds = column(frame, "speed", what)
        bad = (speeds < 0.0) | (speeds > 1.0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise BadInput(f"{what}: {where(frame, i)}: speed {plain(speeds[i])} is outside [0, 1]")
        table = np.stack([table, lattice_table(world, x, y, speeds, what)[0]], axis=-1)  # (NX, NY, 2)
    return ForeignPolicy(ANGLE_LATTICE, (table, lattice), str(source), eta, seed, delta=selected_delta(frame))


def moves_of(world, pol: ForeignPolicy, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angles, speeds) of the policy at (n, 2) states: (n,) float64 angles in [-pi, pi) and
    (n,) speed factors in [0, 1] (all 1 on a world without a speed factor); BadInput if a
    callable raises or returns something else (module docstring)."""
    if not has_speed(world.model):
        return angles_of(pol, states), np.ones(states.shape[0])
    if pol.kind == ANGLE_LATTICE:
        cells = _lattice_cells(pol, states)  # (n, 2): a speed world's lattice holds both
        return np.ascontiguousarray(cells[:, 0]), np.ascontiguousarray(cells[:, 1])
    n, what = states.shape[0], f"policy {pol.name}"
    out = _call(pol, states)
    return call_foreign(
        what,
        lambda: policy_speed_moves(out, n, what),
        lambda e: f"returned something that is not {n} (angle, speed) rows ({e})",
    )


def _lattice_cells(pol: ForeignPolicy, states: np.ndarray) -> np.ndarray:
    table, lat = pol.data
    i = np.clip(np.floor((states[:, 0] - lat[0]) / lat[2]).astype(np.int64), 0, table.shape[0] - 1)
    j = np.clip(np.floor((states[:, 1] - lat[1]) / lat[3]).astype(np.int64), 0, table.shape[1] - 1)
    return table[i, j]


def _call(pol: ForeignPolicy, states: np.ndarray) -> object:
    n, call = states.shape[0], states.copy()
    return call_foreign(
        f"policy {pol.name}",
        lambda: pol.data(call),
        lambda e: f"raised {e} (called with {n} states of shape ({n}, 2))",
    )


def angles_of(pol: ForeignPolicy, states: np.ndarray) -> np.ndarray:
    """(n,) float64 angles in [-pi, pi) of the policy at (n, 2) states of a world without a
    speed factor (``moves_of`` for any world); BadInput if a callable raises or returns
    something else than n finite angles."""
    if pol.kind == ANGLE_LATTICE:
        cells = _lattice_cells(pol, states)
        return cells if cells.ndim == 1 else np.ascontiguousarray(cells[:, 0])
    n, what = states.shape[0], f"policy {pol.name}"
    out = _call(pol, states)
    return call_foreign(
        what,
        lambda: policy_angles(out, n, what),
        lambda e: f"returned something that is not {n} angles ({e})",
    )


def policy_speed_moves(out: object, n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(angles wrapped to [-pi, pi), speeds) from what a policy of a speed world returned for n
    states: (n, 2) finite floats, speeds in [0, 1] (module docstring); BadInput else."""
    a = returned_array(out, what, ((n, 2),), "actions", f"{n} (angle, speed) rows")
    if a.shape in ((n,), (n, 1)):
        raise BadInput(
            f"{what}: returned shape {a.shape} for {n} states; this world's action is (angle, speed): "
            f"return ({n}, 2), column 1 the speed factor in [0, 1] (angles alone are ambiguous)"
        )
    if a.shape != (n, 2):
        raise BadInput(
            f"{what}: returned shape {a.shape} for {n} states; expected ({n}, 2) (angle in radians, "
            "speed factor in [0, 1])"
        )
    if a.dtype.kind != "f":
        raise BadInput(f"{what}: returned dtype {a.dtype}; expected ({n}, 2) floats (angle, speed)")
    a = a.astype(np.float64)
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BadInput(
            f"{what}: returned (angle, speed) ({plain(a[i, 0])}, {plain(a[i, 1])}) for state {i}; "
            "expected finite numbers"
        )
    bad = (a[:, 1] < 0.0) | (a[:, 1] > 1.0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BadInput(f"{what}: returned speed {plain(a[i, 1])} for state {i}; expected a factor in [0, 1]")
    return wrap_angles(np.ascontiguousarray(a[:, 0])), np.ascontiguousarray(a[:, 1])


def policy_angles(out: object, n: int, what: str) -> np.ndarray:
    """(n,) float64 angles wrapped to [-pi, pi) from what a policy returned for n states
    (module docstring); BadInput if it is not n finite angles."""
    a = returned_array(out, what, ((n,), (n, 1)), "angles", f"{n} angles")
    if a.shape == (n, 2):
        raise BadInput(
            f"{what}: returned shape ({n}, 2) (angle, speed?) for {n} states; this world's action is "
            f"the heading angle alone: return ({n},) angles in radians"
        )
    if a.shape == (n, 1):
        a = a[:, 0]
    if a.shape != (n,):
        raise BadInput(f"{what}: returned shape {a.shape} for {n} states; expected ({n},) angles in radians")
    if a.dtype.kind in "iub":  # action indices of another world, most likely: not taken as radians
        raise BadInput(
            f"{what}: returned dtype {a.dtype} (action indices?); this world's actions are heading "
            f"angles: return ({n},) floats in radians"
        )
    if a.dtype.kind != "f":
        raise BadInput(f"{what}: returned dtype {a.dtype}; expected ({n},) angles in radians (floats)")
    a = a.astype(np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BadInput(f"{what}: returned angle {plain(a[i])} for state {i}; expected finite radians")
    return wrap_angles(a)


def evaluate_angles(world, pol: ForeignPolicy, methods: list[str], progress: Progress) -> dict[str, object]:
    """One evaluation.csv row: Monte Carlo (Wilson interval), the DP model's values and optimum;
    start_action the angle at I (radians; with a speed factor ``ANGLE@SPEED``, e.g.
    ``1.5708@0.5``)."""
    exp, m = world.exp, world.model
    theta, v = moves_of(world, pol, m.start[None, :].copy())
    start = f"{theta[0]:.6g}@{v[0]:.6g}" if has_speed(m) else f"{theta[0]:.6g}"
    row: dict[str, object] = {"start_action": start}
    if MC in methods and exp.risk.mc_episodes > 0:
        progress(
            f"evaluate: Monte Carlo of a heading-angle {pol.kind} policy, {exp.risk.mc_episodes:,} episodes"
        )
        mc = mc_angles(world, pol, exp.train.seed, pol.seed, rngmod.PHASE_MC, exp.risk.mc_episodes)
        row |= {k: np.asarray(v).ravel()[0] for k, v in mc_table(mc).items()}
    if DP in methods:
        row |= move_dp_values(world, functools.partial(step_moves, world, pol), pol.eta, progress)
    return row


def mc_angles(world, pol: ForeignPolicy, master: int, seed: int, phase: int, episodes: int):
    """``episodes`` Monte Carlo rollouts (MCCounts) of a heading-angle policy in the true
    dynamics from seed index ``seed``'s stream of ``phase`` under master seed ``master``: a
    lattice in the kernel (``mc_lattice_angles``) from its SFC64 state, a callable stepped by
    ``move_heading_many`` from NumPy's SFC64 of the same SeedSequence (as
    ``continuous_eval.mc_of``)."""
    m = world.model
    if pol.kind == ANGLE_LATTICE:
        table, lattice = pol.data
        streams = rngmod.stream_states(master, np.array([seed]), phase)
        rewards, cap = RewardSpec.from_config(world.exp.rewards), world.exp.risk.max_steps
        return mc_lattice_angles(m, table[None], lattice, rewards, episodes, cap, streams)

    def step(xs, ys, n1, n2):
        theta, speeds = moves_of(world, pol, np.column_stack([xs, ys]))
        return move_heading_many(m.step, m.noise_std, xs, ys, theta, speeds, n1, n2)

    return mc_callable(world, pol, rngmod.seed_sequence(master, seed, phase), step, episodes)


def check_angle_callable(world, pol: ForeignPolicy, what: str) -> None:
    """A callable's output at the start, checked as every step's is (BadInput naming ``what``)."""
    try:
        moves_of(world, pol, world.model.start[None, :].astype(np.float64))
    except BadInput as e:
        raise BadInput(f"{what}: {e}") from None


def step_moves(world, pol: ForeignPolicy, states: np.ndarray) -> np.ndarray:
    """(n, 2) the policy's steps at (n, 2) states before the noise, v (beta1 cos theta, beta2 sin
    theta) (v = 1 without a speed factor): what the DP model of the policy moves by."""
    theta, speeds = moves_of(world, pol, states)
    return heading_moves(world.model.step, theta) * speeds[:, None]


def angle_digest(world, pol: ForeignPolicy) -> bytes:
    """SHA-256 of the policy (module docstring)."""
    if pol.kind == ANGLE_LATTICE:
        table, lattice = pol.data
        what = "angle lattice"
        parts = [
            np.ascontiguousarray(table, dtype=np.float64),
            np.ascontiguousarray(lattice, dtype=np.float64),
        ]
    else:
        box = world.model.box
        cx = box[0] + (np.arange(PROBE) + 0.5) * (box[2] - box[0]) / PROBE
        cy = box[1] + (np.arange(PROBE) + 0.5) * (box[3] - box[1]) / PROBE
        gx, gy = np.meshgrid(cx, cy, indexing="ij")
        probe = np.vstack([np.column_stack([gx.ravel(), gy.ravel()]), world.model.start[None, :]])
        what = f"angles at {PROBE} x {PROBE} cell centres and I"
        theta, speeds = moves_of(world, pol, probe)
        parts = [np.ascontiguousarray(theta, dtype=np.float64)]
        if has_speed(world.model):  # a world without speed: the digest as before
            what = f"angles and speeds at {PROBE} x {PROBE} cell centres and I"
            parts.append(np.ascontiguousarray(speeds, dtype=np.float64))
    h = hashlib.sha256(f"{what}\n".encode())
    for a in parts:
        h.update(f"{a.dtype.str} {a.shape}\n".encode() + a.tobytes())
    return h.digest()


__all__ = [
    "ANGLE_LATTICE",
    "ANGLE_METHODS",
    "angle_digest",
    "angles_of",
    "check_angle_callable",
    "mc_angles",
    "step_moves",
    "evaluate_angles",
    "moves_of",
    "read_angle_policy",
]
