"""What every pipeline shares: the progress callback type and default output directories."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

Progress = Callable[[str], None]


def quiet(_: str) -> None:
    pass


def default_out(name: str) -> Path:
    """``results/<name>``: where a command writes unless given ``--out``."""
    return Path("results") / name
