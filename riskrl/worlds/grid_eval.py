"""``riskrl evaluate`` on a grid world: reading a policy file and its exact and estimated risk.

Policy files (one policy; a file with several is narrowed by ``foreign.Selection``):

* a CSV with ``row, col, action`` (N/W/S/E or 0..3) -- the ``policy.csv`` of a riskrl run, its
  ``eta`` / ``seed`` columns picking one run -- or with ``row, col, p_N, p_W, p_S, p_E`` action
  probabilities (``riskrl solve``'s ``constrained_policy.csv``, ``delta`` picking one). Every
  safe (non-terminal) cell must appear exactly once; rows of terminal cells are ignored.
* a ``.npy``: one action per state, shape (S,) or (n_rows, n_cols), or action probabilities
  (S, 4) / (n_rows, n_cols, 4). Entries of terminal cells are not read.

A probability table that puts all mass on one action in every safe cell is the deterministic
policy it describes (so TD(0) applies to it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from riskrl.algorithms.common import RewardSpec
from riskrl.algorithms.mc import mc_grid_stochastic
from riskrl.base import rng as rngmod
from riskrl.base.errors import BadInput
from riskrl.envs.grid import ACTIONS, CELL_SAFE, N_ACTIONS
from riskrl.worlds.base import Progress
from riskrl.worlds.foreign import (
    ForeignPolicy,
    Selection,
    action_indices,
    column,
    probabilities,
    read_csv,
    select,
    selected_delta,
    source_of,
    start_text,
    where,
)
from riskrl.worlds.runs import Runs, mc_table


def read_grid_policy(world, text: str, sel: Selection) -> ForeignPolicy:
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
    if arr.dtype.kind not in "biuf":
        raise BadInput(
            f"policy {path}: dtype {arr.dtype}; expected real numbers (actions 0..3 or probabilities)"
        )
    n_rows, n_cols = world.shape
    n_states = n_rows * n_cols
    safe = world.model.kind == CELL_SAFE
    shapes = {(n_states,): "deterministic", (n_rows, n_cols): "deterministic"}
    shapes |= {(n_states, N_ACTIONS): "stochastic", (n_rows, n_cols, N_ACTIONS): "stochastic"}
    kind = shapes.get(arr.shape)
    if kind is None:
        raise BadInput(
            f"policy {path}: shape {arr.shape}; expected one action per state ({n_states},) or "
            f"({n_rows}, {n_cols}), or action probabilities ({n_states}, 4) / ({n_rows}, {n_cols}, 4)"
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
                f"policy {path}: actions must be integers 0..3 (N, W, S, E), got dtype {arr.dtype}"
            )
        actions = np.zeros(n_states, dtype=np.int64)
        actions[safe] = action_indices(flat[safe], f"policy {path}")
        return actions, kind
    flat = arr.reshape(n_states, N_ACTIONS).astype(float)
    probs = np.tile(np.eye(N_ACTIONS)[0], (n_states, 1))
    import pandas as pd  # a frame only to share the checks with the CSV reader

    cols = {f"p_{a}": flat[safe, i] for i, a in enumerate(ACTIONS)}
    index = pd.Index(np.flatnonzero(safe), name="state")
    probs[safe] = probabilities(pd.DataFrame(cols, index=index), f"policy {path}")
    return probs, kind


def _from_csv(world, frame, path: Path) -> tuple[np.ndarray, str]:
    n_rows, n_cols = world.shape
    what = f"policy {path}"
    missing = [c for c in ("row", "col") if c not in frame]
    prob_cols = [f"p_{a}" for a in ACTIONS]
    has_probs = all(c in frame for c in prob_cols)
    if missing or ("action" not in frame and not has_probs):
        raise BadInput(
            f"{what}: columns {list(frame.columns)}; expected row, col and action (N/W/S/E) or "
            "row, col and p_N, p_W, p_S, p_E"
        )
    rows = column(frame, "row", what, integer=True)
    cols = column(frame, "col", what, integer=True)
    outside = (rows < 0) | (rows >= n_rows) | (cols < 0) | (cols >= n_cols)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise BadInput(
            f"{what}: {where(frame, i)}: cell ({rows[i]}, {cols[i]}) is outside the {n_rows}x{n_cols} map"
        )
    states = rows * n_cols + cols
    uniq, counts = np.unique(states, return_counts=True)
    if (counts > 1).any():
        s = int(uniq[counts > 1][0])
        raise BadInput(
            f"{what}: cell ({s // n_cols}, {s % n_cols}) appears {int(counts[counts > 1][0])} times"
        )
    safe = world.model.kind == CELL_SAFE
    absent = np.flatnonzero(safe & ~np.isin(np.arange(n_rows * n_cols), states))
    if absent.size:
        cells = ", ".join(f"({s // n_cols}, {s % n_cols})" for s in absent[:5])
        more = f" and {absent.size - 5} more" if absent.size > 5 else ""
        raise BadInput(f"{what}: no action for safe cell(s) {cells}{more}")
    keep = safe[states]
    if "action" in frame:
        used = frame[keep]
        missing = used["action"].isna().to_numpy()
        if missing.any():
            i = int(np.flatnonzero(missing)[0])
            raise BadInput(f"{what}: {where(used, i)} has no action value (is the file truncated?)")
        actions = np.zeros(n_rows * n_cols, dtype=np.int64)
        actions[states[keep]] = action_indices(used["action"].to_numpy(), what, used.index)
        return actions, "deterministic"
    probs = np.tile(np.eye(N_ACTIONS)[0], (n_rows * n_cols, 1))
    probs[states[keep]] = probabilities(frame[keep], what)
    return probs, "stochastic"


def evaluate_grid(world, pol: ForeignPolicy, methods: list[str], progress: Progress) -> dict[str, object]:
    """One evaluation.csv row: exact values (capped and uncapped P_fail, P_timeout, travel
    return), Monte Carlo with its Wilson interval, TD(0); the random streams of ``pol.seed``
    (so a run's own policy gets the numbers ``estimate-risk`` wrote for that seed)."""
    if "td" in methods and pol.kind != "deterministic":
        raise BadInput("--method td: TD(0) here evaluates deterministic policies; use exact or mc")
    exp, model = world.exp, world.model
    runs = Runs(np.array([pol.eta]), np.array([pol.seed]))
    policy = pol.data[None]
    start = model.start
    probs = np.eye(N_ACTIONS)[policy[0, start]] if pol.kind == "deterministic" else policy[0, start]
    row: dict[str, object] = {"start_action": start_text(probs)}
    estimated = [m for m in methods if m in ("td", "mc")]
    if pol.kind == "deterministic" and estimated:
        res = world.estimate_risk(runs, policy, estimated, progress=progress)
        if res.p_fail_td is not None:
            row["p_fail_td"] = float(res.p_fail_td[0])
        if res.mc is not None:
            row |= {k: np.asarray(v).ravel()[0] for k, v in res.mc_table().items()}
    elif "mc" in methods and exp.risk.mc_episodes > 0:
        progress(f"evaluate: Monte Carlo of a randomised policy, {exp.risk.mc_episodes:,} episodes")
        rewards = RewardSpec.from_config(exp.rewards)
        streams = runs.streams(exp.train.seed, rngmod.PHASE_MC)
        mc = mc_grid_stochastic(model, policy, rewards, exp.risk.mc_episodes, exp.risk.max_steps, streams)
        row |= {k: np.asarray(v).ravel()[0] for k, v in mc_table(mc).items()}
    if "exact" in methods:
        row |= {k: float(v[0]) for k, v in world.exact_values(policy, travel=True).items()}
    return row
