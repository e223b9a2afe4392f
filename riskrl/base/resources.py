"""Resource guard: refuse, before allocating, a command whose arrays cannot fit in memory.

``check_memory(needs, ...)`` compares an estimate of the bytes a command will hold at once (its
parts named: Q tables or weights, the training log, the CSV frames...) with the memory the
system reports available (``MemAvailable`` of ``/proc/meminfo``), and raises ``ResourceError``
(one line naming the size, the memory available and the keys that reduce it) when the estimate
exceeds ``FRACTION`` of it. The estimate counts the arrays riskrl allocates (with the copies its
wrappers make), not the interpreter's own ~0.3 GB.
"""

from __future__ import annotations

import os

from riskrl.base.errors import RiskrlError

FRACTION = 0.8  # of the available memory, the most a command may plan to use


class ResourceError(RiskrlError):
    """A command that would not fit in memory (exit code 2)."""


def available_memory() -> int | None:
    """Bytes available for new allocations, or None if the system does not say."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 / 10 else f"{n / 2**20:.0f} MiB"


def check_memory(
    needs: dict[str, int], reduce: list[str], flag: str = "--no-memory-check", available: int | None = None
) -> None:
    """Raise ResourceError if ``sum(needs)`` exceeds ``FRACTION`` of the available memory.

    needs: what -> bytes (the largest parts are named in the message). reduce: the config keys
    that make it smaller. ``available`` defaults to ``available_memory()``.
    """
    total = sum(needs.values())
    available = available_memory() if available is None else available
    if available is None or total <= FRACTION * available:
        return
    parts = ", ".join(f"{k} {gib(v)}" for k, v in sorted(needs.items(), key=lambda kv: -kv[1])[:3])
    raise ResourceError(
        f"needs about {gib(total)} of memory ({parts}) but {gib(available)} is available; "
        f"reduce {', '.join(reduce)}, or pass {flag} to run anyway"
    )
