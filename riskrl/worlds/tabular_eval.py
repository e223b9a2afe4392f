"""``riskrl evaluate`` on a tabular world: reading a policy file and its exact and estimated risk.

Policy files (one policy; a file with several is narrowed by ``foreign.Selection``). The state
columns are the world's (``TabularWorld.state_columns``: ``row, col`` on a grid, ``state`` on a
finite model or racetrack), the actions its ``action_names`` (N/W/S/E on a grid) or indices:

* a CSV with the state columns and ``action`` -- the ``policy.csv`` of a riskrl run, its
  ``eta`` / ``seed`` columns picking one run -- or with ``p_<action>`` action probabilities
  (``riskrl solve``'s ``constrained_policy.csv``, ``delta`` picking one). Every safe
  (non-terminal) state must appear exactly once; rows of terminal states are ignored.
* a ``.npy``: one action per state, shape (S,) or the world's state shape (a grid's
  (n_rows, n_cols)), or action probabilities (S, A) / (*state shape, A). Entries of terminal
  states are not read.

A probability table that puts all mass on one action in every safe cell is the deterministic
policy it describes (so TD(0) applies to it).

``policy_digest``: the SHA-256 of the table as read (kind, dtype, shape, bytes; the entries of
terminal states are fixed by the reader), so one policy has one digest whatever its file: a CSV
or a ``.npy``, rows in any order. ``riskrl evaluate`` derives its default streams from it.

The exact values (``TabularWorld.exact_values``) are named as in risk_summary.csv: no suffix
means within the cap ``risk.max_steps`` (the event Monte Carlo measures: ``p_fail_exact``,
``p_timeout_exact``, ``travel_return_exact``, ``steps_exact``), ``_uncapped`` without a cap
(``p_fail_exact_uncapped``, ``travel_return_exact_uncapped``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from riskrl.algorithms.common import RewardSpec
from riskrl.algorithms.mc import mc_grid_stochastic
from riskrl.base import rng as rngmod
from riskrl.base.errors import BadInput
from riskrl.base.risk_methods import EXACT, MC, TD
from riskrl.envs.grid import CELL_SAFE
from riskrl.worlds.base import Progress
from riskrl.worlds.foreign import (
    ForeignPolicy,
    Selection,
    action_indices,
    probabilities,
    read_csv,
    select,
    selected_delta,
    source_of,
    start_text,
    where,
)
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.runs import Runs, mc_table


def read_tabular_policy(world, text: str, sel: Selection) -> ForeignPolicy:
    """The policy of a file (see the module docstring); BadInput naming what is wrong."""
    path = source_of(text, callables=False)
    assert isinstance(path, Path)
    if path.suffix.lower() == ".npy":
        if sel.delta is not None:
            raise BadInput(f"policy {path}: --delta picks rows of a CSV; a .npy holds one policy")
        table, kind = _from_npy(world, path)
        eta, seed = float("nan") if sel.eta is None else float(sel.eta), int(sel.seed or 0)
        delta = float("nan")
    elif path.suffix.lower() == ".csv":
        frame, eta, seed = select(read_csv(path), sel, path)
        table, kind = _from_csv(world, frame, path)
        delta = selected_delta(frame)
    else:
        raise BadInput(f"policy {path}: expected a .csv or .npy file")
    if kind == "stochastic":
        safe = world.model.kind == CELL_SAFE
        if np.all(np.isclose(table[safe].max(axis=1), 1.0, rtol=0, atol=1e-12)):
            table, kind = np.argmax(table, axis=1).astype(np.int64), "deterministic"
    return ForeignPolicy(kind, table, str(path), eta, seed, delta=delta)


def _from_npy(world, path: Path) -> tuple[np.ndarray, str]:
    try:
        arr = np.load(path, allow_pickle=False)
    except Exception as e:  # numpy's parsers raise OSError, ValueError, EOFError, BadZipFile, TokenError...
        raise BadInput(f"policy {path}: not a readable .npy array ({type(e).__name__})") from None
    if not isinstance(arr, np.ndarray):  # np.load reads an .npz archive whatever the name
        names = ", ".join(getattr(arr, "files", []))
        if hasattr(arr, "close"):
            arr.close()
        raise BadInput(
            f"policy {path}: is an .npz archive (arrays {names or 'none'}), not a .npy array; "
            "save one array with numpy.save"
        )
    names = world.action_names
    n_actions = len(names)
    listed = ", ".join(names) if n_actions <= 12 else f"{n_actions} actions"
    if arr.dtype.kind not in "biuf":
        raise BadInput(
            f"policy {path}: dtype {arr.dtype}; expected real numbers "
            f"(actions 0..{n_actions - 1} or probabilities)"
        )
    n_states = world.n_states
    grid = world.state_shape
    safe = world.model.kind == CELL_SAFE
    shapes = {(n_states,): "deterministic", grid: "deterministic"}
    shapes |= {(n_states, n_actions): "stochastic", (*grid, n_actions): "stochastic"}
    kind = shapes.get(arr.shape)
    if kind is None:
        alt = "" if len(grid) == 1 else f" or {grid}"
        alt_p = "" if len(grid) == 1 else f" / {(*grid, n_actions)}"
        raise BadInput(
            f"policy {path}: shape {arr.shape}; expected one action per state ({n_states},){alt}, "
            f"or action probabilities ({n_states}, {n_actions}){alt_p}"
        )
    if kind == "deterministic":
        flat = arr.reshape(n_states)
        if (
            flat.dtype.kind == "f"
            and np.all(np.isfinite(flat[safe]))
            and np.all(flat[safe] == np.round(flat[safe]))
        ):
            flat = flat.astype(np.int64)
        if flat.dtype.kind not in "iu":
            raise BadInput(
                f"policy {path}: actions must be integers 0..{n_actions - 1} ({listed}), "
                f"got dtype {arr.dtype}"
            )
        actions = np.zeros(n_states, dtype=np.int64)
        actions[safe] = action_indices(flat[safe], f"policy {path}", names=names)
        return actions, kind
    flat = arr.reshape(n_states, n_actions).astype(float)
    probs = np.tile(np.eye(n_actions)[0], (n_states, 1))
    import pandas as pd  # a frame only to share the checks with the CSV reader

    cols = {f"p_{a}": flat[safe, i] for i, a in enumerate(names)}
    index = pd.Index(np.flatnonzero(safe), name="state")
    probs[safe] = probabilities(pd.DataFrame(cols, index=index), f"policy {path}", names)
    return probs, kind


def _from_csv(world, frame, path: Path) -> tuple[np.ndarray, str]:
    what = f"policy {path}"
    names = world.action_names
    n_states = world.n_states
    prob_cols = [f"p_{a}" for a in names]
    has_probs = all(c in frame for c in prob_cols)
    key = list(world.state_columns(np.zeros(0, dtype=np.int64)))[: len(world.state_shape)]
    missing = [c for c in key if c not in frame]
    if missing or ("action" not in frame and not has_probs):
        if len(names) <= 12:
            acts, probs = f"action ({'/'.join(names)})", ", ".join(prob_cols)
        else:
            acts, probs = f"action (0..{len(names) - 1})", f"p_{names[0]} .. p_{names[-1]}"
        raise BadInput(
            f"{what}: columns {list(frame.columns)}; expected {', '.join(key)} and {acts} or "
            f"{', '.join(key)} and {probs}"
        )
    states = world.states_of(frame, what)
    uniq, counts = np.unique(states, return_counts=True)
    if (counts > 1).any():
        s = int(uniq[counts > 1][0])
        raise BadInput(f"{what}: {world.state_text(s)} appears {int(counts[counts > 1][0])} times")
    safe = world.model.kind == CELL_SAFE
    absent = np.flatnonzero(safe & ~np.isin(np.arange(n_states), states))
    if absent.size:
        cells = ", ".join(world.state_text(int(s)).removeprefix(world.state_word + " ") for s in absent[:5])
        more = f" and {absent.size - 5} more" if absent.size > 5 else ""
        raise BadInput(f"{what}: no action for safe {world.state_word}(s) {cells}{more}")
    keep = safe[states]
    if "action" in frame:
        used = frame[keep]
        missing = used["action"].isna().to_numpy()
        if missing.any():
            i = int(np.flatnonzero(missing)[0])
            raise BadInput(f"{what}: {where(used, i)} has no action value (is the file truncated?)")
        actions = np.zeros(n_states, dtype=np.int64)
        actions[states[keep]] = action_indices(used["action"].to_numpy(), what, used.index, names=names)
        return actions, "deterministic"
    probs = np.tile(np.eye(len(names))[0], (n_states, 1))
    probs[states[keep]] = probabilities(frame[keep], what, names)
    return probs, "stochastic"


def evaluate_tabular(world, pol: ForeignPolicy, methods: list[str], progress: Progress) -> dict[str, object]:
    """One evaluation.csv row: exact values (capped and uncapped P_fail, P_timeout, travel
    return), Monte Carlo with its Wilson interval, TD(0); the random streams of ``pol.seed``
    (so a run's own policy gets the numbers ``estimate-risk`` wrote for that seed)."""
    if TD in methods and pol.kind != "deterministic":
        raise BadInput("--method td: TD(0) here evaluates deterministic policies; use exact or mc")
    exp, model = world.exp, world.model
    runs = Runs(np.array([pol.eta]), np.array([pol.seed]))
    policy = pol.data[None]
    start = model.start
    names = world.action_names
    probs = np.eye(len(names))[policy[0, start]] if pol.kind == "deterministic" else policy[0, start]
    row: dict[str, object] = {"start_action": start_text(probs, names)}
    estimated = [m for m in methods if m in (TD, MC)]
    if pol.kind == "deterministic" and estimated:
        res = estimate_risk(world, runs, policy, estimated, progress=progress)
        if res.p_fail_td is not None:
            row["p_fail_td"] = float(res.p_fail_td[0])
        if res.mc is not None:
            row |= {k: np.asarray(v).ravel()[0] for k, v in res.mc_table().items()}
    elif MC in methods and exp.risk.mc_episodes > 0:
        progress(f"evaluate: Monte Carlo of a randomised policy, {exp.risk.mc_episodes:,} episodes")
        rewards = RewardSpec.from_config(exp.rewards)
        streams = runs.streams(exp.train.seed, rngmod.PHASE_MC)
        mc = mc_grid_stochastic(model, policy, rewards, exp.risk.mc_episodes, exp.risk.max_steps, streams)
        row |= {k: np.asarray(v).ravel()[0] for k, v in mc_table(mc).items()}
    if EXACT in methods:
        ex = world.exact_values(policy, travel=True)
        row |= {name: float(ex[k][0]) for k, name in EXACT_COLUMNS.items()}
    return row


# evaluation.csv's name of each exact value (``TabularWorld.exact_values``' names): no suffix
# within the cap, as the Monte Carlo columns beside them; _uncapped without a cap.
EXACT_COLUMNS = {
    "p_fail_exact": "p_fail_exact",
    "p_timeout_exact": "p_timeout_exact",
    "p_fail_exact_uncapped": "p_fail_exact_uncapped",
    "travel_return_exact_capped": "travel_return_exact",
    "steps_exact_capped": "steps_exact",
    "travel_return_exact": "travel_return_exact_uncapped",
}


def policy_digest(pol: ForeignPolicy) -> bytes:
    """SHA-256 of the policy's table (module docstring)."""
    data = pol.data
    if not isinstance(data, np.ndarray) or data.dtype.kind not in "iuf":
        raise BadInput(
            f"policy {pol.name}: riskrl cannot derive random streams from a {pol.kind} policy; "
            "give them with --seed"
        )
    data = np.ascontiguousarray(data, dtype=np.float64 if data.dtype.kind == "f" else np.int64)
    head = f"{pol.kind} {data.dtype.str} {data.shape}\n".encode()
    return hashlib.sha256(head + data.tobytes()).digest()
