"""Checks made before a command writes anything: the output path, and signals held off while
finished files are moved into place. Used by ``io.atomic``."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

from riskrl.base.errors import RiskrlError, check_signal


class RunDirError(RiskrlError, ValueError):
    """Missing, incomplete, foreign or busy directory; ``str(err)`` is a one-line message."""


# --------------------------------------------------------------------------------------------
# Paths checked before any work


def check_out_path(out: Path) -> Path:
    """The directory a command will create or replace, checked before any computation: a symlink
    is followed (a dangling one refused), a path below a file or in a directory this process
    cannot write is refused in one line."""
    out = Path(out)
    if out.is_symlink():
        target = Path(os.path.realpath(out))
        if not target.exists():
            raise RunDirError(f"{out}: a symbolic link to {os.readlink(out)}, which does not exist")
        out = target
    if out.exists() and not out.is_dir():
        raise RunDirError(f"{out}: exists and is not a directory; choose another --out")
    parent = out.parent
    while not parent.exists():
        if parent.is_symlink():
            raise RunDirError(f"{out}: {parent} is a dangling symbolic link")
        parent = parent.parent
    if not parent.is_dir():
        raise RunDirError(f"{out}: {parent} is a file, not a directory; choose another --out")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunDirError(f"{out}: {parent} is not writable (permission denied)")
    return out


def check_writable(d: Path) -> None:
    """An existing directory a command will write into: one line if it cannot."""
    if not os.access(d, os.W_OK | os.X_OK):
        raise RunDirError(f"{d}: not writable (permission denied or read-only); nothing was changed")


# --------------------------------------------------------------------------------------------
# Signals


@contextlib.contextmanager
def critical() -> Iterator[None]:
    """Hold off Ctrl-C, SIGTERM and SIGHUP while finished files are moved into place: an
    interrupt then arrives after the move, never in the middle of it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    check_signal()  # never move results into place after a signal (its exception swallowed)
    held = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
