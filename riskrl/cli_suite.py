"""The ``riskrl suite`` command (Typer only), registered by ``riskrl.cli`` through
``cli_commands.COMMANDS``: build a benchmark suite with its optima, or check that one reproduces
(``pipelines.suite``). Errors are handled by ``cli.handle_errors`` around it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from riskrl.cli_options import say as _say

EXIT_NOT_REPRODUCED = 1


def suite(
    action: Annotated[
        str, typer.Argument(metavar="ACTION", help="build (SPEC -> suite directory) or check.")
    ],
    path: Annotated[
        Path, typer.Argument(metavar="PATH", help="build: the suite spec (YAML); check: a suite directory.")
    ],
    out: Annotated[
        Path | None, typer.Option(help="build: the suite directory [default: SPEC without .yaml].")
    ] = None,
    force: Annotated[bool, typer.Option(help="build: replace a suite directory riskrl wrote.")] = False,
) -> None:
    """A benchmark suite with known optima: its worlds (generated maps stored, experiments by hash),
    its (world, Delta) cells and each cell's exact or DP-reference optimum (docs/benchmark-suites.md).

    build writes optima.csv and suite.json (its version: the SHA-256 of every world file and of
    the optima); check re-derives the version and re-solves every optimum, exit 1 if either differs.
    """
    from riskrl.base.errors import BadInput
    from riskrl.pipelines import suite as suite_pipeline

    if action == "build":
        suite_pipeline.build(path, out or path.with_suffix(""), force, progress=_say)
    elif action == "check":
        problems = suite_pipeline.check(path, progress=_say)
        for p in problems:
            _say(f"not reproduced: {p}")
        if problems:
            raise typer.Exit(EXIT_NOT_REPRODUCED)
        _say(f"{path}: reproduces")
    else:
        raise BadInput(f"riskrl suite: ACTION is build or check, got {action!r}")
