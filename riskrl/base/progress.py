"""Progress of long kernels: a bar on a terminal, a plain line every few seconds otherwise.

The kernels run their episodes in chunks asked of a ``Ticker`` (``algorithms.common.Chunker``);
the results never depend on the chunking. A ticker sizes the chunks from the measured speed to
about ``TARGET`` seconds each (the first one is a short probe), so a run of a few seconds is at
most two kernel calls and the chunking costs well under 1% at the paper's sizes (``make
bench``). Off unless ``configure`` turned it on (the CLI does, ``--quiet`` turns it off), so
library calls and tests print nothing. The CLI chunks even when quiet (``chunked``): a signal
(Ctrl-C, SIGTERM) is handled between two chunks, within ~2 s, not at the end of a long kernel.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from riskrl.base.errors import check_signal

TARGET = 1.0  # seconds per chunk
PROBE = 50  # the first chunk is 1/PROBE of the episodes
LINE_EVERY = 5.0  # seconds between plain lines (no terminal)

_enabled = False
_chunked = False  # chunk the kernels even with the display off (the CLI: signals are handled)
_stream: TextIO | None = None  # None: whatever sys.stderr is when a kernel starts


def configure(enabled: bool, stream: TextIO | None = None, chunked: bool = False) -> None:
    """Turn progress display on (the CLI) or off (``--quiet``, the default for library use);
    ``chunked``: run the kernels in ~1 s chunks even with the display off."""
    global _enabled, _stream, _chunked
    _enabled = bool(enabled)
    _stream = stream
    _chunked = bool(chunked)


def ticker(label: str, runs: int) -> Ticker | None:
    """A ticker for a kernel of ``runs`` parallel runs, or None when progress and chunking
    are off."""
    stream = _stream or sys.stderr
    if not _enabled or getattr(stream, "closed", False):
        return Ticker(label, runs, None) if _chunked else None
    return Ticker(label, runs, stream)


class Ticker:
    """Chunk sizes from the measured speed, and the display (see the module docstring)."""

    def __init__(self, label: str, runs: int, stream: TextIO | None):
        """``stream`` None: chunk sizes only, nothing shown."""
        self.label, self.runs, self.stream = label, runs, stream
        try:
            self.tty = bool(stream.isatty())
        except (AttributeError, ValueError, OSError):
            self.tty = False
        self.t0 = time.perf_counter()
        self.last_line = self.t0
        self.bar = None

    def next(self, done: int, total: int) -> int:
        check_signal()  # a signal whose exception was swallowed ends the kernel here
        now = time.perf_counter()
        elapsed = now - self.t0
        if done >= total:
            self._finish(total, elapsed)
            return 0
        if done == 0:
            return max(1, total // PROBE)
        rate = done / max(elapsed, 1e-9)  # episodes per second (every run advances together)
        remaining = total - done
        self._show(done, total, rate, remaining / rate, now)
        if remaining / rate < 2 * TARGET:
            return remaining
        return max(1, int(rate * TARGET))

    def _text(self, done: int, total: int, rate: float, eta: float) -> str:
        return (
            f"riskrl: {self.label}: {done:,}/{total:,} episodes ({100 * done / total:.0f}%) x "
            f"{self.runs} runs, {rate * self.runs:,.0f} episodes/s, ETA {eta:.0f} s"
        )

    def _show(self, done: int, total: int, rate: float, eta: float, now: float) -> None:
        if self.stream is None:
            return
        if self.tty:
            if self.bar is None:
                # Imported here: rich (Typer's dependency) costs ~40 ms and only a terminal needs it.
                from rich.console import Console
                from rich.progress import (
                    BarColumn,
                    Progress,
                    TaskProgressColumn,
                    TextColumn,
                    TimeRemainingColumn,
                )

                self.bar = Progress(
                    TextColumn(f"riskrl: {self.label}"),
                    BarColumn(),
                    TaskProgressColumn(),
                    TextColumn(f"of {total:,} episodes x {self.runs} runs"),
                    TimeRemainingColumn(),
                    console=Console(file=self.stream),
                    transient=True,
                )
                self.bar.start()
                self.task = self.bar.add_task(self.label, total=total)
            self.bar.update(self.task, completed=done)
        elif now - self.last_line >= LINE_EVERY:
            self.last_line = now
            print(self._text(done, total, rate, eta), file=self.stream, flush=True)

    def _finish(self, total: int, elapsed: float) -> None:
        if self.bar is not None:
            self.bar.update(self.task, completed=total)
            self.bar.stop()
            self.bar = None
