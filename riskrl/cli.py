"""The ``riskrl`` command line. Commands are thin: parse, then call runner / io / report.

Bad input (config, override, path) prints one line ``riskrl: error: ...`` and exits with 2.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

import riskrl
from riskrl.config import ConfigError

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


class BadInput(Exception):
    pass


def _err(msg: str) -> None:
    typer.echo(f"riskrl: error: {msg}", err=True)


def _say(msg: str) -> None:
    typer.echo(f"riskrl: {msg}", err=True)


def handle_errors(fn):
    """One-line messages and exit code 2 for bad input; 130 on Ctrl-C."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from riskrl.io import RunDirError

        try:
            return fn(*args, **kwargs)
        except (ConfigError, RunDirError, BadInput) as e:
            _err(str(e))
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except KeyboardInterrupt:
            _err("interrupted; nothing was left half-written")
            raise typer.Exit(130) from None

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
) -> None:
    """riskrl: learn policies whose failure probability stays below a threshold."""


SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a config key: --set risk.episodes=2000 (dotted key, YAML value)."),
]
ThreadsOpt = Annotated[
    int | None, typer.Option("--threads", help="Numba threads (default: all cores).", min=1)
]


def _set_threads(threads: int | None) -> None:
    if threads is None:
        return
    import numba

    limit = numba.config.NUMBA_NUM_THREADS
    if threads > limit:
        raise BadInput(f"--threads {threads}: at most {limit} on this machine")
    numba.set_num_threads(threads)


def _parse_methods(method: str | None, applicable: tuple[str, ...]) -> list[str]:
    if method is None:
        return list(applicable)
    methods = [m.strip() for m in method.split(",") if m.strip()]
    for m in methods:
        if m not in ("td", "mc", "exact"):
            raise BadInput(f"--method {m}: unknown method; choose from td, mc, exact")
        if m not in applicable:
            raise BadInput(
                f"--method {m}: does not apply to this world (applicable: {', '.join(applicable)})"
            )
    if not methods:
        raise BadInput("--method: give at least one of td, mc, exact")
    return methods


def default_out(name: str) -> Path:
    return Path("results") / name


def do_train(experiment: Path, out: Path | None, overrides: list[str], force: bool) -> Path:
    """Load, train, write a run directory; returns its path."""
    from riskrl import io, runner
    from riskrl.config import load_experiment

    exp = load_experiment(experiment, overrides)
    out = out or default_out(exp.name)
    with io.staged_dir(out, force) as tmp:
        t0 = time.perf_counter()
        result = runner.train(exp, progress=_say)
        io.write_train(tmp, exp, result, time.perf_counter() - t0)
    _say(f"wrote {out}")
    return out


def do_estimate_risk(run: Path, methods: str | None, overrides: list[str]) -> None:
    from riskrl import io, runner

    for item in overrides:
        if not item.startswith("risk."):
            raise BadInput(f"--set {item}: estimate-risk only overrides risk.* keys")
    exp = io.read_config(run, overrides)
    chosen = _parse_methods(methods, runner.applicable_methods(exp))
    io.read_manifest(run)
    runs = io.read_runs(run, exp)
    policy = io.read_grid_policy(run, exp, runs) if exp.env.type == "grid" else io.read_params(run, exp)
    t0 = time.perf_counter()
    res = runner.estimate_risk(exp, runs, policy, chosen, progress=_say)
    io.write_risk(run, exp, res, time.perf_counter() - t0)
    _say(f"wrote {run / io.RISK_SUMMARY_CSV}")


@app.command()
@handle_errors
def train(
    experiment: Annotated[Path, typer.Argument(help="Experiment YAML file (see experiments/).")],
    out: Annotated[Path | None, typer.Option(help="Run directory [default: results/<name>].")] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run directory.")] = False,
    threads: ThreadsOpt = None,
) -> None:
    """Train every (eta, seed) run of EXPERIMENT and write a run directory.

    Writes config.yaml (fully resolved), manifest.json, train.csv, policy.csv and q.npz
    (grid) or weights.npz (continuous). Follow with `riskrl estimate-risk RUN_DIR`.
    """
    _set_threads(threads)
    do_train(experiment, out, set_ or [], force)


@app.command("estimate-risk")
@handle_errors
def estimate_risk(
    run_dir: Annotated[Path, typer.Argument(help="Run directory written by `riskrl train`.")],
    method: Annotated[
        str | None,
        typer.Option(help="Comma-separated: td, mc, exact (exact: grids only) [default: all that apply]."),
    ] = None,
    set_: SetOpt = None,
    threads: ThreadsOpt = None,
) -> None:
    """Estimate P_fail of every learned greedy policy in RUN_DIR.

    td: modified TD(0) (Algorithms 2/4); mc: Monte Carlo with 95% Wilson intervals;
    exact: absorbing-Markov-chain solve (grids). Writes risk.csv and risk_summary.csv.
    With risk.timeout=fail an episode capped at risk.max_steps counts as a failure in TD.
    """
    _set_threads(threads)
    do_estimate_risk(run_dir, method, set_ or [])


@app.command()
@handle_errors
def run(
    experiment: Annotated[Path, typer.Argument(help="Experiment YAML file.")],
    out: Annotated[Path | None, typer.Option(help="Run directory [default: results/<name>].")] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run directory.")] = False,
    threads: ThreadsOpt = None,
) -> None:
    """Train, then estimate risk by every method that applies (train + estimate-risk)."""
    _set_threads(threads)
    path = do_train(experiment, out, set_ or [], force)
    do_estimate_risk(path, None, [])


def entry() -> None:  # console script
    app(prog_name="riskrl")


if __name__ == "__main__":
    sys.exit(entry())
