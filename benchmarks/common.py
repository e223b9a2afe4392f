"""Timing helpers shared by the benchmark sections."""

from __future__ import annotations

import time
from collections.abc import Callable

import numba


def best_of(fn: Callable[[], int], repeat: int = 3) -> tuple[float, int]:
    """Best wall time of ``fn`` over ``repeat`` calls (after one warm-up); fn returns env steps."""
    fn()
    best, steps = float("inf"), 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        steps = fn()
        best = min(best, time.perf_counter() - t0)
    return best, steps


def thread_counts() -> list[int]:
    n = numba.config.NUMBA_NUM_THREADS
    return [1, n] if n > 1 else [1]


class Report:
    """Collects rows ``(name, size, threads, steps, seconds)`` and prints a markdown table."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, str, str, str, str, float]] = []
        self.notes: list[str] = []

    def add(self, name: str, size: str, threads: int | str, steps: int, seconds: float) -> float:
        return self._row(name, size, threads, f"{steps:,}", f"{seconds:.3f}", steps / seconds)

    def add_rate(self, name: str, size: str, threads: int | str, rate: float) -> float:
        """A row known only by its rate (e.g. reported by another program)."""
        return self._row(name, size, threads, "", "", rate)

    def _row(self, name: str, size: str, threads: int | str, steps: str, seconds: str, rate: float) -> float:
        self.rows.append((name, size, str(threads), steps, seconds, rate))
        print(f"  {name:<28} {size:<26} threads={threads!s:<3} {rate / 1e6:9.2f} M steps/s", flush=True)
        return rate

    def note(self, text: str) -> None:
        self.notes.append(text)
        print(f"  {text}", flush=True)

    def markdown(self) -> str:
        lines = [
            "| kernel | size | threads | env steps | seconds | M steps/s |",
            "|---|---|---|---:|---:|---:|",
        ]
        for name, size, threads, steps, seconds, rate in self.rows:
            lines.append(f"| {name} | {size} | {threads} | {steps} | {seconds} | {rate / 1e6:.2f} |")
        return "\n".join(lines + [""] + [f"- {n}" for n in self.notes])
