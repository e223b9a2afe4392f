"""The ``riskrl benchmark`` command (Typer only), registered by ``riskrl.cli`` through
``cli_commands.COMMANDS``: in process (``pipelines.benchmark``), or its cells through the sweep
engine with ``--workers`` / ``--scheduler`` / ``--resume`` (``pipelines.benchmark_cells``).
Errors are handled by ``cli.handle_errors`` around it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from riskrl.cli_options import ThreadsOpt, set_threads
from riskrl.cli_options import say as _say


def benchmark(
    suite_file: Annotated[
        Path,
        typer.Argument(
            metavar="SUITE",
            help="Benchmark file (experiments/benchmark-grids.yaml, benchmark-v1.yaml) or a suite "
            "directory (experiments/suites/riskrl-bench-v1: its worlds, Deltas, optima; default settings).",
        ),
    ],
    out: Annotated[Path | None, typer.Option(help="Output directory [default: results/<name>].")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output directory.")] = False,
    threads: ThreadsOpt = None,
    workers: Annotated[
        int | None,
        typer.Option(metavar="N", help="Run the cells (world, seed) on a local dask cluster of N workers."),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(metavar="ADDRESS", help="Run the cells on an existing dask cluster (tcp://host:8786)."),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Finish an interrupted cell-wise run (finished cells are kept).")
    ] = False,
) -> None:
    """Every Delta-targeting method of SUITE on every world and Delta, against the optimum.

    For each (world, Delta, method, seed): the policy's travel return and P_fail (exact on
    grids; Monte Carlo with a 95% Wilson interval in continuous worlds), regret J*(Delta) - J(pi)
    (grids: the LP optimum, as `riskrl solve --delta`; continuous: the best mixture of the DP
    reference's policies; a suite's: its stored optima), violation, feasible, the episodes and env
    steps used. Methods: fixed-eta, tune-eta, tune-eta-mixture, dual, pid (the last two also as
    their snapshot mixture). Writes benchmark.csv (docs/benchmark-suites.md lists its columns),
    benchmark_timings.csv, benchmark.json (suite version, package versions, machine, settings),
    benchmark.md, regret_violation.png and regret_steps.png. With --workers / --scheduler /
    --resume every (world, seed) is a task (tasks/KEY.json; rerunning skips finished ones) and
    benchmark.csv is byte-identical to an in-process run.
    """
    set_threads(threads)
    if workers is None and scheduler is None and not resume:
        from riskrl.pipelines import benchmark as benchmark_pipeline

        benchmark_pipeline.benchmark(suite_file, out, force, progress=_say)
        return
    from riskrl.pipelines import benchmark_cells

    benchmark_cells.benchmark_tasks(suite_file, out, workers, scheduler, resume, force, progress=_say)
