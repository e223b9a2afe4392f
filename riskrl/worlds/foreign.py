"""Policies riskrl did not learn, for ``riskrl evaluate``: reading them and the shared checks.

A policy is named by a file (``.csv`` / ``.npy``) or, in worlds that take one, a Python callable
``module:function`` (``module`` importable from the current directory, or a ``path/file.py``).
A file with several policies (``eta`` / ``seed`` / ``delta`` columns, like a run's
``policy.csv`` or ``riskrl solve``'s ``constrained_policy.csv``) is narrowed by a ``Selection``.
Every problem is a ``BadInput`` naming the policy and what is wrong (the CLI: one line, exit 2).
"""

from __future__ import annotations

import importlib
import importlib.util
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from riskrl.base.errors import BadInput
from riskrl.envs.grid import ACTIONS

CALLABLE = re.compile(r"^(?P<module>[\w./-]+?):(?P<name>[A-Za-z_]\w*)$")
SELECT_COLUMNS = ("eta", "seed", "delta")


@dataclass(frozen=True)
class Selection:
    """Which policy of a file with several: values of its eta / seed / delta columns (None: the
    file must hold one value of that column). ``seed`` also picks the random streams (default 0)."""

    eta: float | None = None
    seed: int | None = None
    delta: float | None = None


@dataclass
class ForeignPolicy:
    """A policy to evaluate.

    kind: ``deterministic`` / ``stochastic`` (grids), ``callable`` / ``lattice`` (continuous);
    data: what the world's evaluation reads (see the world); name: how to report it;
    eta, seed, delta: the chosen (or the file's) values, NaN / 0 / NaN when not given.
    """

    kind: str
    data: Any
    name: str
    eta: float = float("nan")
    seed: int = 0
    delta: float = float("nan")  # the Delta of the rows chosen (constrained tables), NaN if none


def source_of(text: str, callables: bool) -> Path | tuple[str, str]:
    """A policy argument: an existing file, or (module, function) of ``module:function``."""
    path = Path(text)
    if path.is_file():
        return path
    m = CALLABLE.match(text)
    if callables and m and not path.exists():
        return m.group("module"), m.group("name")
    if path.exists():
        raise BadInput(f"policy {text}: not a file")
    hint = "; or give a callable module:function" if callables else ""
    raise BadInput(f"policy {text}: no such file{hint}")


def load_callable(module: str, name: str) -> Callable:
    """Import ``module:function`` (a dotted module from the current directory or sys.path, or
    a ``.py`` file)."""
    spec = f"{module}:{name}"
    try:
        if module.endswith(".py") or "/" in module:
            path = Path(module)
            if not path.is_file():
                raise BadInput(f"policy {spec}: no such file {module}")
            loader = importlib.util.spec_from_file_location(path.stem, path)
            mod = importlib.util.module_from_spec(loader)
            loader.loader.exec_module(mod)
        else:
            if "" not in sys.path and str(Path.cwd()) not in sys.path:
                sys.path.insert(0, str(Path.cwd()))
            mod = importlib.import_module(module)
    except BadInput:
        raise
    except Exception as e:  # the user's module: any error is theirs, said in one line
        raise BadInput(f"policy {spec}: importing {module} failed: {type(e).__name__}: {e}") from None
    fn = getattr(mod, name, None)
    if not callable(fn):
        raise BadInput(f"policy {spec}: {module} has no function {name}")
    return fn


def read_csv(path: Path) -> pd.DataFrame:
    try:
        frame = pd.read_csv(path)
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise BadInput(f"policy {path}: not a readable CSV ({type(e).__name__})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    return frame


def select(frame: pd.DataFrame, sel: Selection, path: Path) -> tuple[pd.DataFrame, float, int]:
    """The rows of one policy; returns (rows, eta, seed) -- NaN / ``sel.seed or 0`` where the
    file has no such column (``selected_delta(rows)`` gives their Delta)."""
    chosen = {"eta": sel.eta, "seed": sel.seed, "delta": sel.delta}
    for col in SELECT_COLUMNS:
        value = chosen[col]
        if col not in frame:
            continue
        present = np.unique(frame[col].to_numpy())
        if value is None:
            if len(present) > 1:
                shown = ", ".join(f"{v:g}" for v in present[:8]) + (", ..." if len(present) > 8 else "")
                raise BadInput(
                    f"policy {path}: holds several policies ({col} {shown}); choose one with --{col}"
                )
            continue
        keep = np.isclose(frame[col].to_numpy(dtype=float), float(value), rtol=0, atol=1e-12)
        if not keep.any():
            shown = ", ".join(f"{v:g}" for v in present[:8])
            raise BadInput(f"policy {path}: no rows with {col} = {value:g} (it has {shown})")
        frame = frame[keep]
    for col, value in chosen.items():
        if value is not None and col not in frame:
            raise BadInput(f"policy {path}: --{col} given but the file has no {col} column")
    eta = float(frame["eta"].iloc[0]) if "eta" in frame and len(frame) else float("nan")
    seed = int(frame["seed"].iloc[0]) if "seed" in frame and len(frame) else int(sel.seed or 0)
    return frame, eta, seed


def selected_delta(frame: pd.DataFrame) -> float:
    """The Delta of a policy's rows (a constrained table: solve's or a run's with eta learned
    online), NaN for a table without one."""
    return float(frame["delta"].iloc[0]) if "delta" in frame and len(frame) else float("nan")


def action_indices(values: np.ndarray, what: str) -> np.ndarray:
    """Action letters N/W/S/E (or indices 0..3) -> int64 indices; BadInput naming the first bad one."""
    values = np.asarray(values)
    if values.dtype.kind in "iu":
        bad = (values < 0) | (values >= len(ACTIONS))
        if bad.any():
            raise BadInput(f"{what}: action {values[bad][0]} is not one of 0..3 (N, W, S, E)")
        return values.astype(np.int64)
    text = np.char.upper(np.char.strip(values.astype(str)))
    lookup = {a: i for i, a in enumerate(ACTIONS)} | {str(i): i for i in range(len(ACTIONS))}
    bad = ~np.isin(text, list(lookup))
    if bad.any():
        raise BadInput(f"{what}: action {values[bad][0]!r} is not one of N, W, S, E")
    return np.array([lookup[t] for t in text], dtype=np.int64)


def probabilities(frame: pd.DataFrame, what: str) -> np.ndarray:
    """(n, 4) the p_N .. p_E columns, checked: numbers, >= 0, each row summing to 1 (1e-6)."""
    cols = [f"p_{a}" for a in ACTIONS]
    try:
        p = frame[cols].to_numpy(dtype=float)
    except ValueError:
        raise BadInput(f"{what}: p_N, p_W, p_S, p_E must be numbers") from None
    if not np.isfinite(p).all() or (p < 0).any():
        raise BadInput(f"{what}: action probabilities must be finite and >= 0")
    sums = p.sum(axis=1)
    bad = np.abs(sums - 1.0) > 1e-6
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BadInput(f"{what}: action probabilities of row {i} sum to {sums[i]:g}, not 1")
    return p / sums[:, None]


def start_text(probs: np.ndarray) -> str:
    """The start action as risk_summary.csv writes it; a randomised one as ``N 0.25 / E 0.75``."""
    probs = np.asarray(probs, dtype=float)
    nz = np.flatnonzero(probs > 0)
    if nz.size == 1:
        return ACTIONS[int(nz[0])]
    return " / ".join(f"{ACTIONS[i]} {probs[i]:.6g}" for i in nz)
