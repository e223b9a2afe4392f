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
from riskrl.base.config import ConfigError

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
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override a config key: --set risk.episodes=2000 (dotted key, YAML value).",
    ),
]
ThreadsOpt = Annotated[
    int | None, typer.Option("--threads", metavar="N", help="Numba threads (default: all cores).", min=1)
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
    from riskrl.base.config import load_experiment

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
    for note in io.write_risk(run, exp, res, time.perf_counter() - t0):
        _say(note)
    _say(f"wrote {run / io.RISK_SUMMARY_CSV}")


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
    run_dir: Annotated[
        Path, typer.Argument(metavar="RUN_DIR", help="Run directory written by `riskrl train`.")
    ],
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
    Methods not rerun keep their earlier results unless a setting they depend on changed.
    """
    _set_threads(threads)
    do_estimate_risk(run_dir, method, set_ or [])


@app.command()
@handle_errors
def run(
    experiment: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="Experiment YAML file.")],
    out: Annotated[Path | None, typer.Option(help="Run directory [default: results/<name>].")] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run directory.")] = False,
    threads: ThreadsOpt = None,
) -> None:
    """Train, then estimate risk by every method that applies (train + estimate-risk)."""
    _set_threads(threads)
    path = do_train(experiment, out, set_ or [], force)
    try:
        do_estimate_risk(path, None, [])
    except KeyboardInterrupt:
        _err(f"interrupted during risk estimation; training is complete in {path}: "
             f"finish with `riskrl estimate-risk {path}`")  # fmt: skip
        raise typer.Exit(130) from None


def do_solve(
    experiment: Path,
    deltas: list[float],
    eta_max: float | None,
    out: Path | None,
    resolution: int | None,
    overrides: list[str],
    force: bool,
) -> Path:
    from riskrl import io
    from riskrl.base.config import load_experiment
    from riskrl.exact.solve import solve
    from riskrl.report.exact_plots import write_solve_figures

    exp = load_experiment(experiment, overrides)
    for d in deltas:
        if not 0.0 <= d <= 1.0:
            raise BadInput(f"--delta {d}: must be a probability in [0, 1]")
    if eta_max is not None and not eta_max > 0:
        raise BadInput(f"--eta-max {eta_max}: must be > 0")
    if resolution is not None and exp.env.type == "grid":
        raise BadInput("--resolution: applies to continuous experiments only (grids are solved exactly)")
    if deltas and exp.env.type != "grid":
        raise BadInput("--delta: the exact constrained LP is for grid worlds; read breakpoints.csv instead")
    out = out or default_out(f"{exp.name}-solve")
    with io.staged_dir(out, force) as tmp:
        res = solve(exp, deltas, eta_max, resolution, progress=_say)
        io.write_tables(tmp, exp, res.tables)
        kind = "exact" if exp.env.type == "grid" else "DP reference"
        write_solve_figures(tmp, res.tables, exp.rewards.eta, kind)
    for line in res.summary():
        _say(line)
    _say(f"wrote {out}")
    return out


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
    resolution: Annotated[
        int | None, typer.Option(metavar="N", help="Continuous worlds: DP cells per axis of the box.", min=4)
    ] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output directory.")] = False,
) -> None:
    """Exact references: optimal policies, the eta -> P_fail step function, Problem 1's optimum.

    Grids (exact): optimal.csv, optimal_policy.csv, breakpoints.csv and, with --delta,
    constrained.csv / constrained_policy.csv (occupancy-measure LP), eta_step.png,
    exact_frontier.png. Continuous worlds: value iteration on a fine grid with the Gaussian
    kernel, its policy checked by Monte Carlo in the true dynamics.
    """
    do_solve(experiment, _extra_deltas(ctx, delta), eta_max, out, resolution, set_ or [], force)


def do_frontier(experiment: Path, eta: str, out: Path | None, overrides: list[str], force: bool) -> Path:
    from riskrl import io
    from riskrl.base.config import load_experiment
    from riskrl.frontier import FRONTIER_CSV, parse_etas, run_frontier
    from riskrl.report.exact_plots import write_frontier_figure

    try:
        etas = parse_etas(eta)
    except ValueError as e:
        raise BadInput(str(e)) from None
    exp = load_experiment(experiment, [*overrides, f"rewards.eta=[{', '.join(repr(e) for e in etas)}]"])
    out = out or default_out(f"{exp.name}-frontier")
    with io.staged_dir(out, force) as tmp:
        res = run_frontier(exp, progress=_say)
        tables = {FRONTIER_CSV: res.frame}
        if res.reference is not None:
            tables["breakpoints.csv"] = res.reference
        io.write_tables(tmp, exp, tables)
        kind = "exact" if exp.env.type == "grid" else "DP reference"
        write_frontier_figure(tmp, res.frame, res.reference, kind)
    _say(f"wrote {out}")
    return out


@app.command()
@handle_errors
def frontier(
    experiment: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="Experiment YAML file.")],
    eta: Annotated[
        str,
        typer.Option(metavar="SPEC", help="eta values: START:STOP:COUNT (0:200:41) or a list (5,10,20,50)."),
    ],
    out: Annotated[
        Path | None, typer.Option(help="Output directory [default: results/<name>-frontier].")
    ] = None,
    set_: SetOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output directory.")] = False,
    threads: ThreadsOpt = None,
) -> None:
    """Train every eta (all seeds), Monte Carlo each greedy policy, plot travel return vs P_fail.

    Writes frontier.csv (eta, seed, p_fail_mc, p_fail_mc_low, p_fail_mc_high, travel_return_mc,
    steps_mc, ...), the exact (grid) or DP (continuous) reference as breakpoints.csv, and
    frontier.png: the picture for choosing eta.
    """
    _set_threads(threads)
    do_frontier(experiment, eta, out, set_ or [], force)


EXIT_INFEASIBLE = 3


def do_tune(
    experiment: Path,
    settings_kw: dict,
    out: Path | None,
    overrides: list[str],
    force: bool,
) -> Path:
    """Search eta, certify, write the tune directory; exit 3 (trace kept) if infeasible."""
    from riskrl import io
    from riskrl.base.config import load_experiment
    from riskrl.tune import TuneError, TuneSettings, infeasible_line, summary_lines, tune, write_tune

    settings = TuneSettings(**settings_kw)
    try:
        settings.check()
    except TuneError as e:
        raise BadInput(str(e)) from None
    exp = load_experiment(experiment, overrides)
    out = out or default_out(f"{exp.name}-tune-{settings.delta:g}")
    with io.staged_dir(out, force) as tmp:
        try:
            res = tune(exp, settings, progress=_say)
        except TuneError as e:
            raise BadInput(str(e)) from None
        write_tune(tmp, exp, res)
    for line in summary_lines(exp, res):
        _say(line)
    _say(f"wrote {out}")
    if not res.feasible:
        typer.echo(f"riskrl: {infeasible_line(res)}; trace in {out / 'tune.csv'}", err=True)
        raise typer.Exit(EXIT_INFEASIBLE)
    return out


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
) -> None:
    """Find the best learned policy with P_fail <= DELTA, with a statistical certificate.

    Brackets then bisects eta with the experiment's learner (all seeds), certifies every seed's
    policy at the bracketing etas on fresh validation rollouts (risk.mc_episodes each; one-sided
    Clopper-Pearson, Bonferroni over the candidates; timeouts count as failures) and keeps the
    certified one with the best travel return. Writes tune.csv, certificate.json, tune.png and
    policy/ (an ordinary run directory). Infeasible: one line, exit code 3, tune.csv kept.
    """
    _set_threads(threads)
    kw = {"delta": delta, "confidence": confidence, "eta_max": eta_max, "budget": budget, "mixture": mixture}
    do_tune(experiment, kw, out, set_ or [], force)


def do_report(run_dirs: list[Path], out: Path | None, formats: str) -> list[Path]:
    """Figures and summary tables of each run directory; one line per missing phase."""
    from riskrl import io
    from riskrl.report.build import build_report, parse_formats

    try:
        fmts = parse_formats(formats)
    except ValueError as e:
        raise BadInput(str(e)) from None
    for run in run_dirs:
        io.check_run_dir(run)
    outs, failed = [], False
    for run in run_dirs:
        dest = None if out is None else (out if len(run_dirs) == 1 else out / Path(run).resolve().name)
        rep = build_report(run, dest, fmts)
        for line in rep.missing_lines():
            _say(line)
        for name, err in rep.errors.items():
            _err(f"{run}: figure {name} failed: {err}")
        _say(f"wrote {len(rep.written)} files to {rep.out}")
        outs.append(rep.out)
        failed = failed or bool(rep.errors)
    if failed:
        raise typer.Exit(1)
    return outs


@app.command()
@handle_errors
def report(
    run_dirs: Annotated[
        list[Path], typer.Argument(metavar="RUN_DIR", help="Run directories written by `riskrl run`.")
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
    trajectories_noisy, training_outcomes, p_fail_methods), summary.md and summary.csv. A run
    lacking a phase still gets every figure it can, and one line naming the command that makes
    the rest.
    """
    do_report(run_dirs, out, format_)


def _click_exceptions():
    """The click exception classes Typer raises (vendored as typer._click since Typer 0.22)."""
    try:
        from typer._click import exceptions
    except ImportError:  # older Typer depends on click itself
        from click import exceptions
    return exceptions


def entry() -> int:
    """Console script: like ``app()``, but a usage error is one line and exit code 2."""
    exceptions = _click_exceptions()
    try:
        rc = app(prog_name="riskrl", standalone_mode=False)
    except exceptions.NoArgsIsHelpError as e:
        typer.echo(e.ctx.get_help())
        return 0
    except exceptions.UsageError as e:
        where = e.ctx.command_path if e.ctx is not None else "riskrl"
        first = " ".join(e.format_message().split())
        _err(f"{where}: {first} (see {where} --help)")
        return EXIT_BAD_INPUT
    except exceptions.ClickException as e:
        _err(" ".join(e.format_message().split()))
        return e.exit_code
    except (exceptions.Abort, KeyboardInterrupt):
        _err("interrupted")
        return 130
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":
    sys.exit(entry())
