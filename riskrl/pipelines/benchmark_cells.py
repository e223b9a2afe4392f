"""`riskrl benchmark FILE --workers N / --scheduler ADDRESS / --resume`: the benchmark's cells
through the sweep engine (``pipelines.sweep``: in-process, a dask LocalCluster or a scheduler).

A task is one cell, a (world, master seed): every method and Delta of that world for that
seed (``benchmark.run_cell`` with one seed). A seed's outcomes do not depend on the seeds beside
it (fixed-eta and tune-eta train each replica alone; the online multipliers' kernel runs every
(Delta, seed) row as its own stream and multiplier: ``tests/test_benchmark_cells.py`` checks
split == joined), so the cells merge into the same benchmark.csv, byte for byte, as an
in-process run. Its timings (benchmark_timings.csv, benchmark.md's seconds column) and the
header (benchmark.json: the machine, the command line, the engine) are not reproducible and are
not part of that identity.

Each task is keyed by a hash of the benchmark's settings, the world's resolved experiment and
the seed, and writes its outcomes atomically to ``tasks/KEY.json`` in the output directory, so
a rerun or ``--resume`` of an interrupted benchmark skips the finished cells. The references
(J*) are solved (or, for a suite, read) in this process; the outputs are written at the end
through a staging directory (``io.staged_files`` / ``io.commit``).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from riskrl import io
from riskrl.base.config import dump_yaml
from riskrl.base.errors import BadInput, RiskrlError
from riskrl.base.files import BENCHMARK_TASK_JSON, SUITE_YAML
from riskrl.pipelines import sweep as sweep_engine
from riskrl.pipelines.benchmark import (
    BenchmarkResult,
    CellOutcomes,
    load_suite,
    load_world,
    plan,
    results,
    run_cell,
    suite_text,
    world_experiment,
    world_reference,
    write_outputs,
)
from riskrl.pipelines.benchmark_external import suite_methods
from riskrl.pipelines.benchmark_methods import Outcome
from riskrl.pipelines.common import Progress, default_out, quiet

TASKS = "tasks"
# What a benchmark run on the sweep engine writes in its directory besides its outputs
TASK_FILES = [SUITE_YAML, f"{TASKS}/", f"{TASKS}/{BENCHMARK_TASK_JSON.format(key='?' * 16)}"]


@dataclass(frozen=True)
class CellTask:
    key: str
    cell: int  # the cell's index (world-major, then seed)
    world: str
    seed: int  # the master seed
    benchmark: str  # the benchmark file (or suite directory)
    out: str  # the output directory

    @property
    def label(self) -> str:
        return f"{self.world} seed {self.seed}"

    def result_path(self) -> Path:
        return Path(self.out) / TASKS / BENCHMARK_TASK_JSON.format(key=self.key)

    def done(self) -> bool:
        return _read_task(self) is not None


def _key(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def tasks_of(suite, suite_path: Path, stored, out: Path) -> list[CellTask]:
    """One task per (world, master seed), keyed by what its result depends on: the settings
    (not the name or the number of seeds), the world's entry and resolved experiment, the seed."""
    settings = suite.model_dump(mode="json", exclude={"name", "seeds", "worlds", "suite"})
    tasks = []
    for w in stored.worlds:
        config = dump_yaml(world_experiment(suite_path, w))
        for s in range(suite.seeds):
            key = _key(settings, w.model_dump(mode="json"), config, s)
            tasks.append(CellTask(key, len(tasks), w.name, s, str(Path(suite_path).resolve()), str(out)))
    return tasks


def _encode(outcomes: CellOutcomes) -> list:
    return [[d, method, name, s, b, asdict(o)] for (d, method, name, s, b), o in outcomes.items()]


def _decode(items: list) -> CellOutcomes:
    return {(float(d), method, name, int(s), int(b)): Outcome(**o) for d, method, name, s, b, o in items}


def _read_task(task: CellTask) -> CellOutcomes | None:
    """The task's stored outcomes, or None (missing, cut short, another task's)."""
    try:
        data = json.loads(task.result_path().read_text())
        if data.get("key") != task.key:
            return None
        return _decode(data["outcomes"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _run_cell_task(task: CellTask) -> None:
    suite = load_suite(Path(task.benchmark))
    stored = plan(suite, Path(task.benchmark))
    w = next(w for w in stored.worlds if w.name == task.world)
    world = load_world(Path(task.benchmark), w)
    methods = suite_methods(suite, Path(task.benchmark))  # its external ones too
    outcomes = run_cell(world, suite, w, [task.seed], methods=methods)
    text = json.dumps({"key": task.key, "outcomes": _encode(outcomes)})  # floats: repr, exact
    # A temporary beside it, renamed into place (a killed worker's is removed by io.remove_stale)
    io.write_file(task.result_path(), lambda tmp: tmp.write_text(text))


def run_cell_task(task: CellTask) -> dict[str, Any]:
    """One cell, on this process or a dask worker: its status (never raises for a failing cell)."""
    return sweep_engine.guarded(task, _run_cell_task)


def benchmark_tasks(
    suite_path: Path,
    out: Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: Progress = quiet,
) -> tuple[Path, BenchmarkResult]:
    """The benchmark's cells as tasks (module docstring), then its outputs from all of them."""
    if workers is not None and scheduler is not None:
        raise BadInput("--workers and --scheduler: give one of them")
    if workers is not None and workers < 1:
        raise BadInput(f"--workers {workers}: must be >= 1")
    suite_path = Path(suite_path)
    suite = load_suite(suite_path)
    stored = plan(suite, suite_path)  # a changed suite is refused before anything is written
    out = io.check_out_path(Path(out or default_out(suite.name)))
    tasks = tasks_of(suite, suite_path, stored, out)
    text = suite_text(suite, suite_path)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with io.locked(out, "run the benchmark"):  # one benchmark per directory
        io.check_writable(out)
        try:
            sweep_engine.claim_dir(out, text, resume, force, progress, SUITE_YAML, TASK_FILES, "benchmark")
        except io.RunDirError:
            if created:
                io.remove_owned(out)
            raise
        io.write_file(out / SUITE_YAML, lambda p: p.write_text(text))
        (out / TASKS).mkdir(exist_ok=True)
        io.record(out, TASK_FILES)
        io.remove_stale(out / TASKS, ours=True)  # a killed worker's temporary file
        todo = [t for t in tasks if not t.done()]
        engine = f"{workers} workers" if workers else scheduler if scheduler else "in-process"
        progress(
            f"benchmark: {len(tasks)} cells ((world, seed)); {len(tasks) - len(todo)} already done, "
            f"{len(todo)} to run {'on ' + engine if workers or scheduler else 'in-process'}"
        )
        statuses = sweep_engine.execute(todo, run_cell_task, workers, scheduler, progress, "benchmark")
        failed = [s for s in statuses if s["status"] == "failed"]
        if failed:
            raise RiskrlError(
                f"{out}: {len(failed)} of {len(tasks)} cells failed (first: {failed[0]['task']}: "
                f"{failed[0]['error']}); fix it and rerun with --resume"
            )
        outcomes: dict[str, CellOutcomes] = {w.name: {} for w in stored.worlds}
        for t in tasks:
            got = _read_task(t)
            if got is None:
                raise RiskrlError(f"{t.result_path()}: the cell {t.label} has no result; rerun with --resume")
            outcomes[t.world].update(got)
        refs = {}
        for w in stored.worlds:  # J*: solved here (a suite's: read), once per world
            refs[w.name] = world_reference(load_world(suite_path, w), suite, w, stored, progress)
        res = results(suite, stored, refs, outcomes)
        with io.staged_files(out) as staging:
            names = write_outputs(staging, suite, suite_path, res, engine)
            io.commit(out, staging, names)
    progress(f"benchmark: {len(res.frame)} rows in {time.perf_counter() - t0:.1f} s")
    progress(f"wrote {out}")
    return out, res
