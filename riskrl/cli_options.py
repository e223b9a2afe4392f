"""Options shared by ``riskrl.cli`` and the command modules beside it (``cli_NAME.py``)."""

from __future__ import annotations

from typing import Annotated

import typer

from riskrl.base.errors import BadInput

ThreadsOpt = Annotated[
    int | None, typer.Option("--threads", metavar="N", help="Numba threads (default: all cores).", min=1)
]


def say(msg: str) -> None:
    """A progress or status line on stderr, as every riskrl command writes them."""
    typer.echo(f"riskrl: {msg}", err=True)


def set_threads(threads: int | None) -> None:
    if threads is None:
        return
    import numba  # here, not at the top: numba costs ~0.3 s of CLI start-up (--help)

    limit = numba.config.NUMBA_NUM_THREADS
    if threads > limit:
        raise BadInput(f"--threads {threads}: at most {limit} on this machine")
    numba.set_num_threads(threads)
