"""What every pipeline shares: the progress callback type and default output directories."""

from __future__ import annotations

from pathlib import Path

from riskrl.base.resources import check_memory
from riskrl.worlds import World
from riskrl.worlds.base import Progress, quiet

__all__ = ["Progress", "default_out", "guard_memory", "quiet"]


def default_out(name: str) -> Path:
    """``results/<name>``: where a command writes unless given ``--out``."""
    return Path("results") / name


TRAIN_KEYS = [
    "train.seeds",
    "the number of rewards.eta (or constraint.delta) values",
    "train.episodes / train.log_every",
]
RISK_KEYS = ["train.seeds", "risk.episodes / risk.log_every"]


def guard_memory(
    world: World, train: bool, risk: bool, check: bool = True, n_etas: int | None = None
) -> None:
    """Refuse (ResourceError, exit 2) a command whose arrays would not fit; ``check=False``
    (``--no-memory-check``) skips it."""
    if check:
        keys = (TRAIN_KEYS if train else []) + [k for k in (RISK_KEYS if risk else []) if k not in TRAIN_KEYS]
        check_memory(world.memory_needs(train, risk, n_etas), keys)
