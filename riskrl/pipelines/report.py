"""`riskrl report`: figures and summary tables of run directories."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path

from riskrl import io
from riskrl.base.config import load_raw
from riskrl.base.errors import BadInput
from riskrl.base.files import BENCHMARK_CSV, LEADERBOARD_MD, PROFILES_PNG, SUITE_YAML, SWEEP_PNG
from riskrl.pipelines.common import Progress, quiet
from riskrl.pipelines.sweep import SWEEP_CSV, SWEEP_YAML, is_sweep_dir
from riskrl.report.build import Report, build_report, parse_formats
from riskrl.report.leaderboard import leaderboard_markdown, write_profiles
from riskrl.report.sweep_plots import write_sweep_figure


@dataclass
class ReportOutcome:
    outs: list[Path] = field(default_factory=list)  # where each run's report went
    errors: list[str] = field(default_factory=list)  # one line per figure that failed (a bug)

    @property
    def ok(self) -> bool:
        return not self.errors


def report(
    run_dirs: list[Path],
    out: Path | None = None,
    formats: str = "png",
    progress: Progress = quiet,
    error: Progress = quiet,
) -> ReportOutcome:
    """Figures and summary tables of each run directory; one line per missing phase.

    Several runs with ``out`` go to ``out/<run name>``. A figure that fails is reported in
    ``errors`` (and through ``error`` as it happens) and the others are still drawn.
    """
    try:
        fmts = parse_formats(formats)
    except ValueError as e:
        raise BadInput(str(e)) from None
    sweeps = [run for run in run_dirs if is_sweep_dir(run)]
    benches = [run for run in run_dirs if is_benchmark_dir(run)]
    for run in run_dirs:
        if run not in sweeps and run not in benches:
            io.check_run_dir(run)
    outcome = ReportOutcome()
    for run in sweeps:
        outcome.outs.append(_sweep_report(Path(run), progress))
    for run in benches:
        outcome.outs.append(_benchmark_report(Path(run), progress))
    for run in (r for r in run_dirs if r not in sweeps and r not in benches):
        dest = None if out is None else (out if len(run_dirs) == 1 else out / Path(run).resolve().name)
        rep = report_run(Path(run), dest, fmts, progress)
        for line in rep.missing_lines():
            progress(line)
        for name, err in rep.errors.items():
            outcome.errors.append(f"{run}: figure {name} failed: {err}")
            error(outcome.errors[-1])
        progress(f"wrote {len(rep.written)} files to {rep.out}")
        outcome.outs.append(rep.out)
    return outcome


def _place(dest: Path, staging: Path, written: list[Path]) -> list[Path]:
    """Move the report's files from ``staging`` into ``dest`` (recorded as riskrl's); a file of
    the same name that riskrl did not write is never overwritten."""
    names = [p.relative_to(staging).as_posix() for p in written]
    clash = io.foreign_among(dest, names)
    if clash:
        raise io.RunDirError(
            f"{dest}: {clash[0]} exists and is not as riskrl wrote it (added or edited since); not "
            "overwritten, move it or choose another --out"
        )
    io.commit(dest, staging, names)
    return [dest / n for n in names]


def report_run(
    run: Path, dest: Path | None = None, fmts: tuple[str, ...] = ("png",), progress: Progress = quiet
) -> Report:
    """The figures and tables of one run into ``dest`` (default: the run directory), drawn in a
    staging directory and moved into place complete. The destination is locked for writing, a
    separate run directory for reading (it may be read-only)."""
    dest = run if dest is None else io.check_out_path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    same = dest.resolve() == run.resolve()
    reading = contextlib.nullcontext() if same else io.locked(run, "run report", shared=True)
    with io.locked(dest, "run report"), reading, io.staged_files(dest) as staging:
        io.check_writable(dest)
        rep = build_report(run, staging, fmts, progress=progress)
        rep.written = _place(dest, staging, rep.written)
        rep.out = dest
    return rep


def is_benchmark_dir(path: Path) -> bool:
    """A directory `riskrl benchmark` wrote (its benchmark.csv beside the suite file's copy)."""
    return (Path(path) / BENCHMARK_CSV).is_file() and (Path(path) / SUITE_YAML).is_file()


def _benchmark_report(path: Path, progress: Progress) -> Path:
    """leaderboard.md and figures/profiles.png of a benchmark directory (report.leaderboard)."""
    with io.locked(path, "run report"), io.staged_files(path) as staging:
        io.check_writable(path)
        frame = io.read_csv(path, BENCHMARK_CSV, ("world", "delta", "method", "seed", "regret", "feasible"))
        if frame is None:
            raise io.RunDirError(f"{path}: no {BENCHMARK_CSV}")
        (staging / "figures").mkdir()
        try:
            md = staging / LEADERBOARD_MD
            md.write_text(leaderboard_markdown(frame))
            png = write_profiles(frame, staging / "figures" / PROFILES_PNG)
        except ValueError as e:
            raise BadInput(f"{path / BENCHMARK_CSV}: {e}") from None
        written = _place(path, staging, [md, png])
    progress(f"wrote {written[0]} and {written[1]}")
    return path


def _sweep_report(path: Path, progress: Progress) -> Path:
    """figures/sweep.png of a sweep directory (its cells are ordinary run directories)."""
    with io.locked(path, "run report"), io.staged_files(path) as staging:
        io.check_writable(path)
        table = io.read_csv(path, SWEEP_CSV)
        if table is None:
            raise io.RunDirError(f"{path}: no {SWEEP_CSV}; finish the sweep with `riskrl sweep ... --resume`")
        try:
            spec = load_raw(path / SWEEP_YAML, "sweep")
            keys = list(spec.get("grid", {})) + [k for g in spec.get("zip", []) for k in g]
            name = spec["name"]
        except (AttributeError, KeyError, TypeError):
            raise io.RunDirError(f"{path / SWEEP_YAML}: not a sweep file riskrl wrote") from None
        (staging / "figures").mkdir()
        fig = write_sweep_figure(table, keys, staging / "figures" / SWEEP_PNG, name)
        if fig:
            fig = _place(path, staging, [fig])[0]
    progress(f"wrote {fig}" if fig else f"{path}: no Monte Carlo columns in {SWEEP_CSV}; no figure")
    return path
