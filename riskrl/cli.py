"""The ``riskrl`` command line (Typer only): parse options, call one pipeline, map errors.

Each command calls one function of ``riskrl.pipelines``. A ``RiskrlError`` (bad input: config,
override, path, option) prints one line ``riskrl: error: ...`` and exits with its code (2); an
error of the operating system (permissions, read-only or full disk, a path below a file) prints
the path and the cause and exits with 2; Ctrl-C exits with 130, SIGTERM with 143 and SIGHUP with
129 (each after the same cleanup); any other exception is a bug: one line ``riskrl: internal
error: ...`` and exit code 1 (``--debug`` or ``RISKRL_DEBUG=1`` shows the traceback).
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

import riskrl
from riskrl.base import files, progress
from riskrl.base.errors import (
    BadInput,
    RiskInterrupted,
    RiskrlError,
    install_signal_handlers,
    interrupt_code,
    interrupt_for,
    interrupt_name,
    os_error_line,
    signal_received,
)
from riskrl.cli_commands import COMMANDS
from riskrl.cli_options import ThreadsOpt
from riskrl.cli_options import say as _say
from riskrl.cli_options import set_threads as _set_threads

# Pipelines are imported inside each command: they pull in numba, scipy, pandas and matplotlib
# (~1.2 s), while `riskrl --help`, `--version` and usage errors answer in ~0.2 s without them.

app = typer.Typer(
    name="riskrl",
    help="Chance-constrained motion planning with reinforcement learning "
    "(Lagrangian Q-learning / SARSA, TD(0) and Monte Carlo risk, exact solvers).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 1
EXIT_INFEASIBLE = 3
EXIT_INTERRUPTED = 130  # Ctrl-C; SIGTERM 143, SIGHUP 129 (128 + the signal)
EXIT_OS_ERROR = 2  # permissions, read-only or full disk, a path below a file: the path and cause


def _err(msg: str) -> None:
    typer.echo(f"riskrl: error: {msg}", err=True)


def _err_internal(e: BaseException) -> None:
    message = " ".join(str(e).split())
    typer.echo(
        f"riskrl: internal error: {type(e).__name__}: {message}; rerun with --debug for the traceback",
        err=True,
    )


def _debug() -> bool:
    return os.environ.get("RISKRL_DEBUG", "") not in ("", "0")


_reported: list[BaseException] = []  # interrupts a command has already said one line about


def handle_errors(fn):
    """One-line messages: RiskrlError -> its exit code (2), Ctrl-C -> 130, a bug -> 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except RiskrlError as e:
            _err(str(e))
            raise typer.Exit(e.exit_code) from None
        except RiskInterrupted as e:
            _reported.append(e)
            _err(
                f"{e.name} during risk estimation; training is complete in {e.path}: "
                f"finish with `riskrl estimate-risk {e.path}`"
            )
            raise typer.Exit(e.exit_code) from None
        except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM / SIGHUP (Terminated)
            _reported.append(e)
            _err(f"{interrupt_name(e)}; nothing was left half-written")
            raise typer.Exit(interrupt_code(e)) from None
        except OSError as e:
            if _debug():
                raise
            _err(os_error_line(e))
            raise typer.Exit(EXIT_OS_ERROR) from None
        except Exception as e:
            if _debug():
                raise
            _err_internal(e)
            raise typer.Exit(EXIT_INTERNAL) from None

    return wrapper


def _version(value: bool) -> None:
    if value:
        typer.echo(f"riskrl {riskrl.__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
    debug: Annotated[
        bool,
        typer.Option("--debug", help="Show the traceback of an internal error (also: RISKRL_DEBUG=1)."),
    ] = False,
    quiet: Annotated[
        bool,
        typer.Option(
            "--quiet", "-q", help="No progress display (a bar on a terminal, else a line every 5 s)."
        ),
    ] = False,
) -> None:
    """riskrl: learn policies whose failure probability stays below a threshold."""
    if debug:
        os.environ["RISKRL_DEBUG"] = "1"
    progress.configure(enabled=not quiet, chunked=True)  # chunked: signals handled within ~2 s


SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override a config key: --set risk.episodes=2000 (dotted key, YAML value).",
    ),
]
MemoryOpt = Annotated[
    bool,
    typer.Option(
        "--no-memory-check",
        help="Run even if the arrays are estimated not to fit in the available memory.",
    ),
]


@app.command()
@handle_errors
def train(
    experiment: Annotated[
        Path, typer.Argument(metavar="EXPERIMENT", help="Experiment YAML file (see experiments/).")
    ],
    out: Annotated[Path | None, typer.Option(help="Run directory [default: results/<name>].")] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run directory.")] = False,
    threads: ThreadsOpt = None,
    no_memory_check: MemoryOpt = False,
) -> None:
    """Train every (eta, seed) run of EXPERIMENT and write a run directory.

    Writes config.yaml (resolved), manifest.json, train.csv, policy.csv, q.npz (finite worlds)
    or weights.npz (continuous); with a constraint: section (eta learned online against each
    Delta) multiplier.csv / multiplier_summary.csv too. Then `riskrl estimate-risk RUN_DIR`.
    """
    from riskrl.pipelines import train as train_pipeline

    _set_threads(threads)
    train_pipeline.train(experiment, out, set_ or [], force, progress=_say, memory_check=not no_memory_check)


@app.command("estimate-risk")
@handle_errors
def estimate_risk(
    run_dir: Annotated[
        Path, typer.Argument(metavar="RUN_DIR", help="Run directory written by `riskrl train`.")
    ],
    method: Annotated[
        str | None,
        typer.Option(help="Comma-separated: td, mc, exact (exact: grids only) [default: all that apply]."),
    ] = None,
    set_: SetOpt = None,
    threads: ThreadsOpt = None,
    no_memory_check: MemoryOpt = False,
) -> None:
    """Estimate P_fail of every learned greedy policy in RUN_DIR.

    td: modified TD(0) (Algorithms 2/4); mc: Monte Carlo with 95% Wilson intervals;
    exact: absorbing-Markov-chain solve (grids). Writes risk.csv and risk_summary.csv.
    With risk.timeout=fail an episode capped at risk.max_steps counts as a failure in TD.
    Methods not rerun keep their earlier results unless a setting they depend on changed.
    """
    from riskrl.pipelines import train as train_pipeline

    _set_threads(threads)
    train_pipeline.estimate_risk(run_dir, method, set_ or [], progress=_say, memory_check=not no_memory_check)


@app.command()
@handle_errors
def run(
    experiment: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="Experiment YAML file.")],
    out: Annotated[Path | None, typer.Option(help="Run directory [default: results/<name>].")] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run directory.")] = False,
    threads: ThreadsOpt = None,
    no_memory_check: MemoryOpt = False,
) -> None:
    """Train, then estimate risk by every method that applies (train + estimate-risk)."""
    from riskrl.pipelines import train as train_pipeline

    _set_threads(threads)
    train_pipeline.run(experiment, out, set_ or [], force, progress=_say, memory_check=not no_memory_check)


def _extra_deltas(ctx: typer.Context, delta: list[float] | None) -> list[float]:
    """``--delta 0.34 0.4 0.46``: values after the first ``--delta`` arrive as extra arguments."""
    extra = list(ctx.args)
    if extra and not delta:
        raise BadInput(f"unexpected argument {extra[0]!r}")
    values = list(delta or [])
    for item in extra:
        try:
            values.append(float(item))
        except ValueError:
            raise BadInput(f"--delta {item}: not a number") from None
    return values


RESOLUTION_HELP = "Continuous worlds: DP cells per axis of the box."
ROBUST_SOLVE_HELP = (
    "Finite worlds: each eta's robust-optimal policy (intended move's probability in [LO, HI])."
)
ROBUST_HELP = "Finite worlds: also the worst / best P_fail with the intended move's probability in [LO, HI]."
PICK_DELTA = "Pick the policy of this Delta (solve's constrained_policy.csv, a constrained run's policy.csv)."


@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
@handle_errors
def solve(
    ctx: typer.Context,
    experiment: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="Experiment YAML file.")],
    delta: Annotated[
        list[float] | None,
        typer.Option(
            metavar="D [D ...]",
            help="Risk threshold(s) of Problem 1: --delta 0.34 0.4 0.46 (exact LP optimum).",
        ),
    ] = None,
    eta_max: Annotated[
        float | None,
        typer.Option(help="Trace eta -> optimal policy on [0, X] [default: max(100, 2 max eta)]."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Output directory [default: results/<name>-solve].")
    ] = None,
    resolution: Annotated[int | None, typer.Option(metavar="N", help=RESOLUTION_HELP, min=4)] = None,
    robust: Annotated[str | None, typer.Option(metavar="success_prob=LO:HI", help=ROBUST_SOLVE_HELP)] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output directory.")] = False,
) -> None:
    """Exact references: optimal policies, the eta -> P_fail step function, Problem 1's optimum.

    Grids, finite models, racetracks (exact): optimal.csv, optimal_policy.csv,
    breakpoints.csv and, with --delta, constrained.csv / constrained_policy.csv
    (occupancy-measure LP), eta_step.png, exact_frontier.png. Continuous worlds: value
    iteration on a fine grid with the Gaussian kernel, its policy checked by Monte Carlo in the
    true dynamics.
    """
    from riskrl.pipelines import solve as solve_pipeline

    deltas = _extra_deltas(ctx, delta)
    solve_pipeline.solve(experiment, deltas, eta_max, out, resolution, set_ or [], force, _say, robust)


@app.command()
@handle_errors
def frontier(
    experiment: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="Experiment YAML file.")],
    eta: Annotated[
        str | None,
        typer.Option(
            metavar="SPEC",
            help="Fixed eta values: START:STOP:COUNT (0:200:41) or a list (5,10,20,50); drops any "
            "constraint section.",
        ),
    ] = None,
    delta: Annotated[
        str | None,
        typer.Option(
            metavar="SPEC",
            help="Delta values instead (0.3,0.4,0.5 or 0.3:0.5:5): eta learned online against each, "
            "with the experiment's constraint section or its defaults (--set constraint.method=pid).",
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Output directory [default: results/<name>-frontier].")
    ] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output directory.")] = False,
    threads: ThreadsOpt = None,
    no_memory_check: MemoryOpt = False,
) -> None:
    """Train every eta (or Delta; all seeds), Monte Carlo each greedy policy, plot travel return
    vs P_fail.

    Give --eta (the paper's fixed prices) or --delta (eta learned online by dual ascent / PID).
    Writes frontier.csv (eta or delta, seed, p_fail_mc, p_fail_mc_low, p_fail_mc_high,
    travel_return_mc, steps_mc, ...; with --delta also the eta each policy was last trained
    at), the exact (finite worlds) or DP (continuous) reference as breakpoints.csv, and frontier.png: the
    picture for choosing eta, or for seeing where each Delta's learned policies land against
    the optimum.
    """
    from riskrl.pipelines import frontier as frontier_pipeline

    _set_threads(threads)
    frontier_pipeline.frontier(
        experiment, eta, out, set_ or [], force, progress=_say, memory_check=not no_memory_check, delta=delta
    )


@app.command("tune-eta")
@handle_errors
def tune_eta(
    experiment: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="Experiment YAML file.")],
    delta: Annotated[float, typer.Option(help="Failure threshold Delta of Problem 1, in (0, 1).")],
    confidence: Annotated[float, typer.Option(help="Confidence of the certificate, in (0, 1).")] = 0.95,
    eta_max: Annotated[float, typer.Option(help="Largest eta the search tries.")] = 1000.0,
    budget: Annotated[
        int | None, typer.Option(help="Total episodes (training + rollouts) [default: unlimited].")
    ] = None,
    mixture: Annotated[
        bool, typer.Option("--mixture", help="Also certify the best per-episode mix of two policies.")
    ] = False,
    out: Annotated[
        Path | None, typer.Option(help="Output directory [default: results/<name>-tune-<delta>].")
    ] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output directory.")] = False,
    threads: ThreadsOpt = None,
    no_memory_check: MemoryOpt = False,
) -> None:
    """Find the best learned policy with P_fail <= DELTA, with a statistical certificate.

    Brackets then bisects eta with the experiment's learner (all seeds), certifies every seed's
    policy at the bracketing etas on fresh validation rollouts (risk.mc_episodes each; one-sided
    Clopper-Pearson, Bonferroni over the candidates; timeouts count as failures) and keeps the
    certified one with the best travel return. Writes tune.csv, certificate.json, tune.png and
    policy/ (an ordinary run directory). Infeasible: one line, exit code 3, tune.csv kept.
    """
    from riskrl.pipelines.tune import TuneSettings, infeasible_line, tune_eta

    _set_threads(threads)
    settings = TuneSettings(
        delta=delta, confidence=confidence, eta_max=eta_max, budget=budget, mixture=mixture
    )
    path, res = tune_eta(
        experiment, settings, out, set_ or [], force, progress=_say, memory_check=not no_memory_check
    )
    if not res.feasible:
        typer.echo(f"riskrl: {infeasible_line(res)}; trace in {path / files.TUNE_CSV}", err=True)
        raise typer.Exit(EXIT_INFEASIBLE)


@app.command()
@handle_errors
def evaluate(
    experiment: Annotated[
        Path,
        typer.Argument(
            metavar="EXPERIMENT", help="Experiment YAML file, or a run directory (its config.yaml)."
        ),
    ],
    policy: Annotated[
        str,
        typer.Argument(
            metavar="POLICY",
            help="Grids: policy.csv (row, col, action), a CSV of p_N..p_E, or a .npy of one action "
            "per state. Continuous: module:function (states (n, 2) -> n actions) or a lattice CSV "
            "(x, y, action).",
        ),
    ],
    method: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated: exact, mc, td (grids); mc, dp (continuous) [default: exact,mc / mc,dp]."
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Output directory [default: results/<name>-evaluate].")
    ] = None,
    set_: SetOpt = None,
    eta: Annotated[
        float | None, typer.Option(help="The policy of this eta from a file (eta column); a callable's eta.")
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            help="Pick the policy of this seed index (seed column); also the random streams: seed index "
            "J's of train.seed, as estimate-risk's [default: the policy's own, from the SHA-256 of its "
            "actions: one policy, one output; other policies, independent draws]."
        ),
    ] = None,
    delta: Annotated[float | None, typer.Option(help=PICK_DELTA)] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output directory.")] = False,
    threads: ThreadsOpt = None,
    robust: Annotated[str | None, typer.Option(metavar="success_prob=LO:HI", help=ROBUST_HELP)] = None,
) -> None:
    """Judge a policy riskrl did not learn: P_fail with intervals, in the world of EXPERIMENT.

    Grids, finite models, racetracks: exact values (absorbing chain), Monte Carlo with 95%
    Wilson intervals, TD(0) with --method td. Continuous: Monte Carlo and the DP model. Writes
    evaluation.csv and config.yaml: a column without a suffix is for episodes capped at
    risk.max_steps, as Monte Carlo measures them; _uncapped, without a cap (docs/evaluate.md)."""
    from riskrl.pipelines import evaluate as evaluate_pipeline
    from riskrl.worlds.foreign import Selection

    _set_threads(threads)
    sel = Selection(eta, seed, delta)
    evaluate_pipeline.evaluate(experiment, policy, method, out, set_ or [], sel, force, _say, robust)


@app.command()
@handle_errors
def report(
    run_dirs: Annotated[
        list[Path], typer.Argument(metavar="RUN_DIR", help="Run, sweep or benchmark directories.")
    ],
    out: Annotated[
        Path | None,
        typer.Option(help="Output directory [default: each RUN_DIR; several runs go to DIR/<run name>]."),
    ] = None,
    format_: Annotated[
        str, typer.Option("--format", metavar="FORMATS", help="Comma-separated: png, svg, pdf.")
    ] = "png",
) -> None:
    """Draw every figure of the paper and the summary tables of each RUN_DIR.

    Writes figures/*.png (world, q_convergence, policy, paths_noise_free, p_fail_td,
    trajectories_noisy, training_outcomes, p_fail_methods; runs with eta learned online also
    multiplier_eta and multiplier_p_fail), summary.md, summary.csv; a benchmark: leaderboard.md and
    figures/profiles.png. A run lacking a phase gets what it can, and a line naming what is missing.
    """
    from riskrl.pipelines import report as report_pipeline

    outcome = report_pipeline.report(run_dirs, out, format_, progress=_say, error=_err)
    if not outcome.ok:
        raise typer.Exit(EXIT_INTERNAL)


@app.command()
@handle_errors
def sweep(
    sweep_file: Annotated[
        Path, typer.Argument(metavar="SWEEP", help="Sweep YAML file (see experiments/sweep-noise.yaml).")
    ],
    workers: Annotated[
        int | None,
        typer.Option(metavar="N", help="Run the tasks on a local dask cluster of N worker processes."),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(metavar="ADDRESS", help="Run the tasks on an existing dask cluster (tcp://host:8786)."),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="Sweep directory [default: results/<name>].")] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Finish an interrupted sweep (rerunning does the same).")
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Start over when the directory holds another sweep.")
    ] = False,
) -> None:
    """Run every cell of a sweep (overrides of one experiment) as idempotent tasks, then merge.

    Without --workers / --scheduler the tasks run in this process (no dask needed). Finished
    tasks are skipped on rerun; failed ones are listed with their error in sweep_status.csv
    and the exit code is 4. Writes cells/cNNN/ (one run directory per cell, byte-identical to
    `riskrl run` of the cell), cells.csv, sweep.csv (the swept keys beside every column of each
    cell's risk_summary.csv / frontier.csv / tune.csv) and sweep_status.csv; `riskrl report
    SWEEP_DIR` draws P_fail and travel return against each swept key.
    """
    from riskrl.pipelines import sweep as sweep_pipeline

    outcome = sweep_pipeline.sweep(sweep_file, out, workers, scheduler, resume, force, progress=_say)
    n = len(outcome.statuses)
    _say(f"{n - len(outcome.failed)} of {n} tasks run now succeeded, {outcome.skipped} were done before")
    _say(f"wrote {outcome.out}")
    if outcome.failed:
        _err(
            f"{len(outcome.failed)} tasks failed (first: {outcome.failed[0]['task']}: "
            f"{outcome.failed[0]['error']}); see {outcome.out / files.STATUS_CSV}"
        )
        raise typer.Exit(sweep_pipeline.EXIT_SOME_FAILED)


def _base(cls: type, name: str) -> type:
    """The class ``name`` among the bases of a public Typer exception (Typer vendors click, so
    click's classes are reached through Typer's public ones, never its private modules)."""
    return next(c for c in cls.__mro__ if c.__name__ == name)


UsageError = _base(typer.BadParameter, "UsageError")
ClickException = _base(typer.BadParameter, "ClickException")
for _name, _command in COMMANDS.items():  # their options: riskrl/cli_<name>.py
    app.command(_name)(handle_errors(_command))


def entry() -> int:
    """Console script: like ``app()``, but a usage error is one line and exit code 2, and an
    unexpected exception one line and exit code 1 (``--debug``: the traceback)."""
    install_signal_handlers()
    try:
        rc = app(prog_name="riskrl", standalone_mode=False)
    except UsageError as e:
        if type(e).__name__ == "NoArgsIsHelpError":
            typer.echo(e.ctx.get_help())
            return 0
        where = e.ctx.command_path if e.ctx is not None else "riskrl"
        first = " ".join(e.format_message().split())
        _err(f"{where}: {first} (see {where} --help)")
        return EXIT_BAD_INPUT
    except ClickException as e:
        _err(" ".join(e.format_message().split()))
        return e.exit_code
    except (typer.Abort, KeyboardInterrupt) as e:
        cause = e.__cause__ or e.__context__ if isinstance(e, typer.Abort) else e  # click wraps it
        cause = cause if isinstance(cause, KeyboardInterrupt) else e
        _err(interrupt_name(cause))
        return interrupt_code(cause)
    except Exception as e:  # raised outside a command (option parsing, the callback)
        if _debug():
            raise
        _err_internal(e)
        return EXIT_INTERNAL
    sig = signal_received()
    if sig is not None and rc == EXIT_INTERRUPTED and not _reported:  # Typer's silent Exit(130)
        _err(interrupt_name(interrupt_for(sig)))
        return 128 + sig
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":
    sys.exit(entry())
