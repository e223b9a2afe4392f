"""The one base class of every error meant for the user (bad input, a missing run directory...).

``str(err)`` is a one-line message; the CLI prints ``riskrl: error: <message>`` and exits with
``err.exit_code`` (2: bad input). Anything else that escapes a command is an internal error.
"""

from __future__ import annotations

from pathlib import Path


class RiskrlError(Exception):
    """A user-facing error: one-line message, exit code ``exit_code``."""

    exit_code = 2


class BadInput(RiskrlError, ValueError):
    """A bad command-line value or input file (other than the experiment file itself)."""


class RiskInterrupted(KeyboardInterrupt):
    """Ctrl-C during `riskrl run`'s risk phase: training is complete in ``path``."""

    def __init__(self, path: Path):
        super().__init__(str(path))
        self.path = path
