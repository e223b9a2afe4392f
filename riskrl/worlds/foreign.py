"""Policies riskrl did not learn, for ``riskrl evaluate``: reading them and the shared checks.

A policy is named by a file (``.csv`` / ``.npy``) or, in worlds that take one, a Python callable
``module:function`` (``module`` importable from the current directory, or a ``path/file.py``).
A file with several policies (``eta`` / ``seed`` / ``delta`` columns, like a run's
``policy.csv`` or ``riskrl solve``'s ``constrained_policy.csv``) is narrowed by a ``Selection``.
Every problem is a ``BadInput`` naming the policy and what is wrong (the CLI: one line, exit 2).

Foreign code is contained: whatever importing or calling a user's callable raises -- any
exception, ``SystemExit`` (``sys.exit(0)`` would end riskrl with "success" and nothing written),
a ``KeyboardInterrupt`` it raises itself -- and whatever it returns that is not n actions is a
``BadInput`` naming the policy (``call_foreign``). A real interrupt is not the policy's: a Ctrl-C
(or SIGTERM / SIGHUP, where riskrl handles them) that arrives during the call ends riskrl as an
interrupt does anywhere else. The two are told apart by watching the signals during the call,
not by the exception's type, since a policy can raise ``KeyboardInterrupt`` too.

CSV cells are checked one by one (``column``): a missing cell (a truncated file), text where a
number belongs, a fractional row / col or seed are refused naming the line of the file.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import re
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from riskrl.base.errors import BadInput
from riskrl.envs.grid import ACTIONS

if TYPE_CHECKING:
    import pandas as pd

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
    a ``.py`` file); the import runs the user's code and is contained as a call is."""
    spec = f"{module}:{name}"
    if module.endswith(".py") or "/" in module:
        if not Path(module).is_file():
            raise BadInput(f"policy {spec}: no such file {module}")

    def load() -> object:
        if module.endswith(".py") or "/" in module:
            path = Path(module)
            loader = importlib.util.spec_from_file_location(path.stem, path)
            mod = importlib.util.module_from_spec(loader)
            loader.loader.exec_module(mod)
        else:
            if "" not in sys.path and str(Path.cwd()) not in sys.path:
                sys.path.insert(0, str(Path.cwd()))
            mod = importlib.import_module(module)
        return getattr(mod, name, None)

    fn = call_foreign(f"policy {spec}", load, lambda e: f"importing {module} failed: {e}")
    if not callable(fn):
        raise BadInput(f"policy {spec}: {module} has no function {name}")
    return fn


WATCHED_SIGNALS = tuple(getattr(signal, s) for s in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, s))


@contextlib.contextmanager
def _signals_watched() -> Iterator[list[int]]:
    """Yield a list that records the signals (Ctrl-C, and SIGTERM / SIGHUP where a Python
    handler is installed) that arrive inside the block; each is still handled by its handler.

    Only the main thread runs signal handlers, so elsewhere nothing can arrive (and nothing is
    installed)."""
    arrived: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield arrived
        return
    previous = {}
    for sig in WATCHED_SIGNALS:
        handler = signal.getsignal(sig)
        if callable(handler):  # SIG_DFL / SIG_IGN are not Python code: they raise nothing

            def note(signum, frame, handler=handler):
                arrived.append(signum)
                return handler(signum, frame)

            previous[sig] = handler
            signal.signal(sig, note)
    try:
        yield arrived
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def describe_exception(e: BaseException, limit: int = 300) -> str:
    """``ValueError: no idea``, ``SystemExit(3)``: an exception in one line (of at most about
    ``limit`` characters; an exception that cannot even be printed is named by its type)."""
    try:
        msg = repr(e.code) if isinstance(e, SystemExit) else " ".join(str(e).split())
    except Exception:
        msg = "(its message cannot be printed)"
    if len(msg) > limit:
        msg = msg[:limit] + "..."
    if isinstance(e, SystemExit):
        return f"SystemExit({msg})"
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def call_foreign(what: str, fn: Callable[[], Any], raised: Callable[[str], str]) -> Any:
    """``fn()``, running the user's code, contained: whatever it raises (any exception,
    ``SystemExit``, a ``KeyboardInterrupt`` of its own) becomes ``BadInput("<what>:
    <raised(description)>")``. What a signal's handler raises during the call (a real Ctrl-C) is
    an interrupt and goes on as it came; so does a ``BadInput`` (``fn`` may check what the user's
    code returned)."""
    with foreign_calls() as call:
        return call(what, fn, raised)


@contextlib.contextmanager
def foreign_calls() -> Iterator[Callable[[str, Callable[[], Any], Callable[[str], str]], Any]]:
    """A ``call(what, fn, raised)`` that is ``call_foreign`` for many calls in the block (a batch
    of env steps): the signal handlers are watched once for the block, not installed and
    restored around every call (~10 us a call, as much as a cheap env's step)."""
    with _signals_watched() as arrived:

        def call(what: str, fn: Callable[[], Any], raised: Callable[[str], str]) -> Any:
            before = len(arrived)
            try:
                return fn()
            except BadInput:
                raise
            except BaseException as e:
                if len(arrived) > before:
                    raise
                if isinstance(e, KeyboardInterrupt):
                    detail = "KeyboardInterrupt (not a Ctrl-C: none arrived)"
                else:
                    detail = describe_exception(e)
                raise BadInput(f"{what}: {raised(detail)}") from None

        yield call


def returned_array(out: object, what: str, shapes: tuple, short: str, noun: str) -> np.ndarray:
    """What a policy callable returned, as an array. A 2-tuple whose first item has one of
    ``shapes``, as Stable-Baselines3's ``model.predict`` returns (actions, state), is refused
    with the fix (``short``: what to return instead, e.g. "actions"), not unpacked: riskrl does
    not guess what a tuple means; something NumPy cannot make an array of is refused naming
    ``noun`` (e.g. "30 actions")."""
    if isinstance(out, tuple) and len(out) == 2 and np.shape(out[0]) in shapes:
        raise BadInput(
            f"{what}: returned a tuple ({short}, {type(out[1]).__name__}), as Stable-Baselines3's "
            f"model.predict does; return only the {short}, e.g. model.predict(states)[0]"
        )
    try:
        return np.asarray(out)
    except Exception as e:  # a ragged sequence, an object whose __array__ raises
        raise BadInput(
            f"{what}: returned a {type(out).__name__} that is not an array of {noun} "
            f"({describe_exception(e)})"
        ) from None


def plain(value: Any) -> str:
    """A value as a message shows it: ``1.0``, ``'X'`` (not ``np.float64(1.0)``)."""
    if isinstance(value, np.generic):
        value = value.item()
    return repr(value) if isinstance(value, (str, bytes)) else str(value)


def read_csv(path: Path) -> pd.DataFrame:
    """The table of a policy CSV, indexed by the line number of each row in the file (index
    name ``line``; ``row`` counting data rows from 1 where quoted line breaks hide the lines)."""
    import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

    try:
        frame = pd.read_csv(path)
        text = path.read_bytes().decode("utf-8", errors="replace")
    except (OSError, UnicodeDecodeError, ValueError, pd.errors.EmptyDataError) as e:
        raise BadInput(f"policy {path}: not a readable CSV ({type(e).__name__})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    # pandas skips blank (empty or whitespace-only) lines; the header is the first other one.
    lines = [i + 1 for i, line in enumerate(re.split(r"\r\n|\r|\n", text)) if line.strip(" \t")]
    if len(lines) == len(frame) + 1:
        frame.index = pd.Index(lines[1:], name="line")
    else:
        frame.index = pd.Index(np.arange(1, len(frame) + 1), name="row")
    return frame


def where(frame: pd.DataFrame, i: int) -> str:
    """Where the i-th row of ``frame`` is: ``line 7`` of its file (``read_csv``), ``state 3``."""
    return f"{frame.index.name or 'row'} {plain(frame.index[i])}"


def column(frame: pd.DataFrame, col: str, what: str, integer: bool = False) -> np.ndarray:
    """The cells of a column as finite float64 numbers (int64 with ``integer``); BadInput naming
    the line of the first missing cell (a truncated file), text, non-finite or fractional value."""
    import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

    values = frame[col]
    missing = values.isna().to_numpy()
    if missing.any():
        i = int(np.flatnonzero(missing)[0])
        raise BadInput(f"{what}: {where(frame, i)} has no {col} value (is the file truncated?)")
    if values.dtype.kind == "b":
        raise BadInput(f"{what}: {where(frame, 0)}: {col} {plain(values.iloc[0])} is not a number")
    nums = pd.to_numeric(values, errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(nums)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        kind = "a finite number" if not np.isnan(nums[i]) else "a number"
        raise BadInput(f"{what}: {where(frame, i)}: {col} {plain(values.iloc[i])} is not {kind}")
    if not integer:
        return nums
    bad = (nums != np.round(nums)) | (np.abs(nums) > 2.0**53)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BadInput(f"{what}: {where(frame, i)}: {col} {plain(values.iloc[i])} is not an integer")
    return nums.astype(np.int64)


def select(frame: pd.DataFrame, sel: Selection, path: Path) -> tuple[pd.DataFrame, float, int]:
    """The rows of one policy; returns (rows, eta, seed) -- NaN / ``sel.seed or 0`` where the
    file has no such column (``selected_delta(rows)`` gives their Delta)."""
    chosen = {"eta": sel.eta, "seed": sel.seed, "delta": sel.delta}
    for col in SELECT_COLUMNS:
        value = chosen[col]
        if col not in frame:
            continue
        numbers = column(frame, col, f"policy {path}", integer=col == "seed")
        frame = frame.assign(**{col: numbers})
        present = np.unique(numbers)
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


def action_indices(
    values: np.ndarray, what: str, lines: pd.Index | None = None, names: tuple[str, ...] = ACTIONS
) -> np.ndarray:
    """Action letters N/W/S/E (or indices 0..3, also as whole floats: pandas reads a column with
    one ``2.0`` as floats) -> int64 indices; BadInput naming the first bad one (and its line:
    ``lines``, the index of the rows read by ``read_csv``)."""
    values = np.asarray(values)

    def at(bad: np.ndarray) -> str:
        if lines is None:
            return what
        return f"{what}: {lines.name or 'row'} {plain(lines[int(np.flatnonzero(bad)[0])])}"

    if values.dtype.kind == "f" and np.all(values == np.round(values)):
        values = values.astype(np.int64)  # whole numbers (a CSV column pandas read as floats)
    if values.dtype.kind in "iuf":
        bad = (values < 0) | (values >= len(names)) | (values != np.round(values))
        if bad.any():
            top, listed = len(names) - 1, _listed(names)
            raise BadInput(f"{at(bad)}: action {plain(values[bad][0])} is not one of 0..{top} ({listed})")
        return values.astype(np.int64)
    upper = names == ACTIONS  # the grid's letters are read in either case
    text = np.char.strip(values.astype(str))
    text = np.char.upper(text) if upper else text
    lookup = {a: i for i, a in enumerate(names)} | {str(i): i for i in range(len(names))}
    bad = ~np.isin(text, list(lookup))
    if bad.any():
        raise BadInput(f"{at(bad)}: action {plain(values[bad][0])} is not one of {_listed(names)}")
    return np.array([lookup[t] for t in text], dtype=np.int64)


def _listed(names: tuple[str, ...]) -> str:
    return ", ".join(names) if len(names) <= 12 else f"{', '.join(names[:12])}, ..."


def probabilities(frame: pd.DataFrame, what: str, names: tuple[str, ...] = ACTIONS) -> np.ndarray:
    """(n, A) the p_<action> columns (p_N .. p_E on a grid), checked: numbers, >= 0, each row
    summing to 1 (1e-6)."""
    p = (
        np.column_stack([column(frame, f"p_{a}", what) for a in names])
        if len(frame)
        else np.zeros((0, len(names)))
    )
    if (p < 0).any():
        i = int(np.flatnonzero((p < 0).any(axis=1))[0])
        raise BadInput(f"{what}: action probabilities must be >= 0 ({where(frame, i)})")
    sums = p.sum(axis=1)
    bad = np.abs(sums - 1.0) > 1e-6
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BadInput(f"{what}: action probabilities of {where(frame, i)} sum to {sums[i]:g}, not 1")
    return p / sums[:, None]


def start_text(probs: np.ndarray, names: tuple[str, ...] = ACTIONS) -> str:
    """The start action as risk_summary.csv writes it; a randomised one as ``N 0.25 / E 0.75``."""
    probs = np.asarray(probs, dtype=float)
    nz = np.flatnonzero(probs > 0)
    if nz.size == 1:
        return names[int(nz[0])]
    return " / ".join(f"{names[i]} {probs[i]:.6g}" for i in nz)
