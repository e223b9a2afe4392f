"""What every pipeline shares: the progress callback type and default output directories."""

from __future__ import annotations

from pathlib import Path

from riskrl.base.errors import BadInput
from riskrl.base.resources import check_memory
from riskrl.worlds import World
from riskrl.worlds.base import Progress, memory_needs, quiet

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
        check_memory(memory_needs(world, train, risk, n_etas), keys)


ROBUST_KEYS = ("success_prob",)


def parse_robust(text: str | None) -> tuple[float, float] | None:
    """``success_prob=0.85:0.95`` -> (0.85, 0.95); BadInput naming what is wrong."""
    if text is None:
        return None
    key, sep, value = text.partition("=")
    lo, sep2, hi = value.partition(":")
    if not sep or key.strip() not in ROBUST_KEYS or not sep2:
        raise BadInput(
            f"--robust {text}: expected {'|'.join(ROBUST_KEYS)}=LO:HI, e.g. success_prob=0.85:0.95"
        )
    try:
        low, high = float(lo), float(hi)
    except ValueError:
        raise BadInput(f"--robust {text}: LO and HI must be numbers") from None
    if not 0.0 <= low <= high <= 1.0:
        raise BadInput(f"--robust {text}: need 0 <= LO <= HI <= 1")
    return low, high
