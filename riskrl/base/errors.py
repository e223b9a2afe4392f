"""The one base class of every error meant for the user (bad input, a missing run directory...).

``str(err)`` is a one-line message; the CLI prints ``riskrl: error: <message>`` and exits with
``err.exit_code`` (2: bad input). Anything else that escapes a command is an internal error.
"""

from __future__ import annotations

import atexit
import errno
import signal
import sys
from pathlib import Path


class RiskrlError(Exception):
    """A user-facing error: one-line message, exit code ``exit_code``."""

    exit_code = 2


class BadInput(RiskrlError, ValueError):
    """A bad command-line value or input file (other than the experiment file itself)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread like Ctrl-C's KeyboardInterrupt so every
    cleanup path runs; the CLI exits with ``exit_code`` (128 + the signal number)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = 128 + signum


_signalled: int | None = None


def interrupt_for(signum: int) -> KeyboardInterrupt:
    """The exception a signal is raised as: KeyboardInterrupt for Ctrl-C, else Terminated."""
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


def _on_signal(signum: int, frame) -> None:
    """Ctrl-C, SIGTERM, SIGHUP: raised as a KeyboardInterrupt (``Terminated`` for the last two)
    so every cleanup path runs; a second signal during that cleanup is ignored so it can finish."""
    global _signalled
    if _signalled is not None:
        return
    _signalled = signum
    raise interrupt_for(signum)


def signal_received() -> int | None:
    """The Ctrl-C / SIGTERM / SIGHUP that ended this process's command, if one did."""
    return _signalled


def check_signal() -> None:
    """Raise the interrupt again if a signal arrived but its exception was swallowed (Python
    ignores exceptions raised in a ctypes callback, e.g. Numba loading its cache): called between
    kernel chunks and before finished files are moved into place, so a signalled command never
    goes on to finish as if nothing happened."""
    if _signalled is not None:
        raise interrupt_for(_signalled)


def _unraisable(hook):
    """``sys.unraisablehook`` that stays silent about a signal's interrupt raised inside a
    finalizer (a ``__del__``, e.g. llvmlite freeing compiler objects): Python would print
    "Exception ignored in ..." with a traceback. Nothing is lost: ``check_signal`` raises the
    interrupt again where the command can end cleanly. Anything else goes to ``hook``."""

    def silent(unraisable) -> None:
        if _signalled is not None and isinstance(unraisable.exc_value, KeyboardInterrupt):
            return
        hook(unraisable)

    return silent


def install_signal_handlers() -> None:
    """The command line's: SIGTERM and SIGHUP end a command as Ctrl-C does (exit 143 / 129)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        if signal.getsignal(sig) is not signal.SIG_IGN:  # a job started with Ctrl-C ignored
            signal.signal(sig, _on_signal)
    sys.unraisablehook = _unraisable(sys.__unraisablehook__)
    atexit.unregister(_keep_exit_code)  # once, however often a process runs a command
    atexit.register(_keep_exit_code)


def _keep_exit_code() -> None:
    """At exit after a signal the command handled: clear CPython's "unhandled KeyboardInterrupt"
    flag, so the process exits with the command's code (130 for Ctrl-C) rather than killing
    itself with SIGINT (exit status -2).

    CPython sets the flag when a KeyboardInterrupt leaves code run through its ``PyRun_*``
    functions -- e.g. Ctrl-C landing while Numba's first kernel imports scipy.linalg, whose
    Cython module runs such code -- even though riskrl catches that interrupt further up and
    ends cleanly; ``Py_RunMain`` checks the flag after the atexit handlers. CPython 3.8-3.11
    keep it in the global ``_Py_UnhandledKeyboardInterrupt``; where it is not found (another
    implementation or version), nothing is done.
    """
    if _signalled is None:
        return
    try:
        import ctypes

        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (AttributeError, ValueError, OSError):
        pass


def interrupt_code(e: BaseException) -> int:
    """The exit code of an interrupt: 130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP."""
    return getattr(e, "exit_code", 128 + signal.SIGINT)


def interrupt_name(e: BaseException) -> str:
    signum = getattr(e, "signum", None)
    return "interrupted" if signum is None else f"terminated ({signal.Signals(signum).name})"


class RiskInterrupted(KeyboardInterrupt):
    """An interrupt during `riskrl run`'s risk phase: training is complete in ``path``."""

    def __init__(self, path: Path, exit_code: int = 130, name: str = "interrupted"):
        super().__init__(str(path))
        self.path = path
        self.exit_code = exit_code
        self.name = name


_CAUSES = {
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ENOTDIR: "a path component is a file, not a directory",
    errno.ENOENT: "no such file or directory",
    errno.EISDIR: "is a directory",
    errno.ELOOP: "too many levels of symbolic links",
    errno.ENAMETOOLONG: "file name too long",
    errno.EMFILE: "too many open files",
    errno.EIO: "input/output error",
}


def os_error_line(e: OSError) -> str:
    """One line for an error of the operating system: the path and the cause."""
    cause = _CAUSES.get(e.errno or -1) or (e.strerror or type(e).__name__).lower()
    where = e.filename if e.filename is not None else None
    if where is not None and e.filename2 is not None:
        where = f"{where} -> {e.filename2}"
    return f"{where}: {cause}" if where is not None else f"{cause} ({type(e).__name__}: {e})"
