"""`riskrl report`: figures and summary tables of run directories."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from riskrl import io
from riskrl.base.errors import BadInput
from riskrl.pipelines.common import Progress, quiet
from riskrl.report.build import build_report, parse_formats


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
    for run in run_dirs:
        io.check_run_dir(run)
    outcome = ReportOutcome()
    for run in run_dirs:
        dest = None if out is None else (out if len(run_dirs) == 1 else out / Path(run).resolve().name)
        with io.locked(run, "run report"):
            rep = build_report(run, dest, fmts)
        for line in rep.missing_lines():
            progress(line)
        for name, err in rep.errors.items():
            outcome.errors.append(f"{run}: figure {name} failed: {err}")
            error(outcome.errors[-1])
        progress(f"wrote {len(rep.written)} files to {rep.out}")
        outcome.outs.append(rep.out)
    return outcome
