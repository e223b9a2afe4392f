"""`riskrl sweep`: a Cartesian product of overrides of one experiment, as idempotent tasks.

A sweep file names a base experiment, the command of every cell (``run``, ``frontier`` or
``tune-eta``), a product of overrides (``grid``: any ``--set`` key with a list of values;
``zip``: groups of keys whose lists advance together) and ``seeds_per_task``. A ``run`` cell is
split into tasks of ``seeds_per_task`` seeds: seed i's results do not depend on which seeds run
beside it, so the blocks merge back into a run directory byte-identical to a plain
``riskrl run`` of the cell. ``frontier`` and ``tune-eta`` cells are one task each (their search
decisions see all seeds).

Tasks are keyed by a hash of their resolved config, command, options and seed block; each
writes its result atomically (``tasks/KEY.npz``, or the cell directory), so rerunning the sweep
(or ``--resume``) skips finished tasks. A task that fails (bad input, a bug) is recorded with its
one-line error in ``sweep_status.csv`` and the others go on. Engines: in-process (the default,
no dask import at all), a ``dask.distributed`` ``LocalCluster`` of ``workers`` processes with
one Numba thread each, or an existing cluster at ``scheduler`` (``riskrl[dist]``); a killed
worker's task is recomputed by dask. The same sweep gives the same bytes on all three.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pandas as pd
import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

from riskrl import io
from riskrl.base.config import ConfigError, Int, dump_yaml, load_experiment, load_model
from riskrl.base.errors import BadInput, RiskrlError, os_error_line
from riskrl.base.files import CELLS_CSV, STATUS_CSV, SWEEP_CSV, SWEEP_YAML, TASK_NPZ
from riskrl.pipelines.common import Progress, default_out, quiet
from riskrl.pipelines.sweep_commands import CELL_COMMANDS
from riskrl.worlds import RunResults, world_of
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import runs_of, train

TASKS = "tasks"
CELLS = "cells"
EXIT_SOME_FAILED = 4


class SweepSpec(BaseModel):
    """The sweep file (keys: see the module docstring and ``experiments/sweep-noise.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")]
    experiment: str
    command: Literal[tuple(CELL_COMMANDS)] = "run"  # type: ignore[valid-type]
    grid: dict[str, list[Any]] = {}
    zip: list[dict[str, list[Any]]] = []
    set: list[str] = []
    seeds_per_task: Annotated[Int, Field(gt=0)] | None = None
    options: dict[str, Any] = {}

    @model_validator(mode="after")
    def _check(self) -> SweepSpec:
        for key, values in self.grid.items():
            if not values:
                raise ValueError(f"grid.{key}: give at least one value")
        for i, group in enumerate(self.zip):
            lengths = {len(v) for v in group.values()}
            if len(lengths) > 1:
                raise ValueError(f"zip[{i}]: the lists of one group must have equal lengths")
            if not group or lengths == {0}:
                raise ValueError(f"zip[{i}]: give at least one key with values")
        keys = self.keys
        if len(set(keys)) != len(keys):
            raise ValueError("grid / zip: a key is swept twice")
        set_keys = [item.partition("=")[0].strip() for item in self.set]
        CELL_COMMANDS[self.command].check_options(self.options, [*keys, *set_keys])
        return self

    @property
    def keys(self) -> list[str]:
        return list(self.grid) + [k for g in self.zip for k in g]


@dataclass(frozen=True)
class Cell:
    index: int
    values: dict[str, Any]  # swept key -> value

    @property
    def name(self) -> str:
        return f"c{self.index:03d}"

    def overrides(self, spec: SweepSpec) -> list[str]:
        return [*spec.set, *(f"{k}={json.dumps(v)}" for k, v in self.values.items())]


@dataclass(frozen=True)
class Task:
    key: str
    cell: int
    experiment: str
    overrides: tuple[str, ...]
    command: str
    options: tuple[tuple[str, Any], ...]
    seeds: tuple[int, int] | None  # [first, last) seed indices, or None: the whole cell
    out: str  # the sweep directory

    @property
    def label(self) -> str:
        where = f"seeds {self.seeds[0]}-{self.seeds[1] - 1}" if self.seeds else "all seeds"
        return f"c{self.cell:03d} {where}"

    def result_path(self) -> Path:
        if self.seeds is None:
            return Path(self.out) / CELLS / f"c{self.cell:03d}"
        return Path(self.out) / TASKS / TASK_NPZ.format(key=self.key)

    def done(self) -> bool:
        path = self.result_path()
        if self.seeds is not None:
            return io.checked_npz_problem(path) is None
        stamp = path / ".sweep-task"
        try:
            return stamp.is_file() and stamp.read_text().strip() == self.key
        except (OSError, UnicodeDecodeError):
            return False


def load_spec(path: Path) -> SweepSpec:
    return load_model(path, SweepSpec, "sweep")


def cells_of(spec: SweepSpec) -> list[Cell]:
    """The product of the grid values and of each zip group's rows, in file order."""
    dims: list[list[dict[str, Any]]] = [[{k: v} for v in vals] for k, vals in spec.grid.items()]
    for group in spec.zip:
        n = len(next(iter(group.values())))
        dims.append([{k: vals[i] for k, vals in group.items()} for i in range(n)])
    cells = []
    for i, combo in enumerate(itertools.product(*dims) if dims else [()]):
        values: dict[str, Any] = {}
        for part in combo:
            values.update(part)
        cells.append(Cell(i, values))
    return cells


def _key(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def plan(spec: SweepSpec, spec_path: Path, out: Path) -> tuple[list[Cell], list[Task]]:
    """Cells and their tasks; every cell's experiment is loaded and validated here (ConfigError
    names the sweep file and the cell)."""
    base = (Path(spec_path).parent / spec.experiment).resolve()
    cells, tasks = cells_of(spec), []
    options = tuple(sorted(spec.options.items()))
    command = CELL_COMMANDS[spec.command]
    for cell in cells:
        checked = cell.overrides(spec)
        try:  # as the command will load it (a frontier: --eta or --delta applied)
            exp = command.load(base, checked, dict(spec.options))
        except (ConfigError, BadInput) as e:
            raise ConfigError(f"{spec_path}: cell {cell.name} {cell.values}: {e}") from None
        config = dump_yaml(exp)
        n = exp.train.seeds
        if command.splits and spec.seeds_per_task:
            blocks = [(a, min(a + spec.seeds_per_task, n)) for a in range(0, n, spec.seeds_per_task)]
        else:
            blocks = [None]
        for block in blocks:
            key = _key(config, spec.command, options, block)
            over = tuple(cell.overrides(spec))
            tasks.append(Task(key, cell.index, str(base), over, spec.command, options, block, str(out)))
    return cells, tasks


# --------------------------------------------------------------------------------------------
# One task (runs in this process or on a dask worker)


def run_task(task: Task) -> dict[str, Any]:
    """Do one task and store its result atomically; never raises for a failing task: returns
    its status (ok, the one-line error) so the sweep goes on."""
    return guarded(task, _run_block if task.seeds is not None else _run_cell)


def guarded(task: Any, work) -> dict[str, Any]:
    """``work(task)`` (a sweep's or a benchmark's task: its ``key``, ``cell``, ``label``) as a
    status: done, or failed with the one-line error (bad input, a full disk, a bug), and its
    seconds."""
    t0 = time.perf_counter()
    status: dict[str, Any] = {"key": task.key, "cell": task.cell, "task": task.label, "status": "done"}
    try:
        work(task)
    except RiskrlError as e:
        status.update(status="failed", error=str(e))
    except OSError as e:  # a full disk, permissions: the path and the cause
        status.update(status="failed", error=os_error_line(e))
    except Exception as e:  # a bug: recorded in one line, the other tasks go on
        last = traceback.extract_tb(e.__traceback__)[-1]
        where = f" ({Path(last.filename).name}:{last.lineno})"
        status.update(status="failed", error=f"internal error: {type(e).__name__}: {e}{where}")
    status["seconds"] = round(time.perf_counter() - t0, 3)
    return status


def _run_block(task: Task) -> None:
    exp = load_experiment(task.experiment, list(task.overrides))
    world = world_of(exp)
    trained = train(world, runs_of(world.exp, np.arange(*task.seeds)))
    risk = estimate_risk(world, trained.runs, trained.policy)
    io.save_checked_npz(task.result_path(), RunResults(trained, risk).arrays())


def _run_cell(task: Task) -> None:
    out = task.result_path()
    CELL_COMMANDS[task.command].run_cell(Path(task.experiment), list(task.overrides), dict(task.options), out)
    (out / ".sweep-task").write_text(task.key + "\n")
    io.record(out, [".sweep-task"])


# --------------------------------------------------------------------------------------------
# Merging the seed blocks of a run cell


def merge_cell(tasks: list[Task], out: Path) -> Path:
    """The run directory of one cell from its seed blocks (``io.write_train`` + ``write_risk``)."""
    first = tasks[0]
    exp = load_experiment(first.experiment, list(first.overrides))
    world = world_of(exp)
    blocks = [io.load_checked_npz(t.result_path()) for t in sorted(tasks, key=lambda t: t.seeds[0])]
    res = RunResults.joined(world, blocks)
    cell_dir = out / CELLS / f"c{first.cell:03d}"
    with io.staged_dir(cell_dir, force=True) as tmp:
        io.write_train(tmp, world, res.train, 0.0)
        io.write_risk(tmp, world, res.risk, 0.0)
    return cell_dir


# --------------------------------------------------------------------------------------------
# The sweep


@dataclass
class SweepOutcome:
    out: Path
    statuses: list[dict[str, Any]] = field(default_factory=list)
    skipped: int = 0

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [s for s in self.statuses if s["status"] == "failed"]


def _engine(workers: int | None, scheduler: str | None, fn=run_task):
    """(map function, closer): in-process, or a dask client mapping ``fn`` (a module-level
    function of a task returning its status: ``run_task``, a benchmark's) with retries."""
    if workers is None and scheduler is None:

        def local(tasks, on_done):
            for t in tasks:
                on_done(fn(t))

        return local, lambda: None
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise BadInput("--workers / --scheduler need dask.distributed: pip install 'riskrl[dist]'") from None
    if scheduler is not None:
        client = Client(scheduler)
        closers = [client.close]
    else:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            env={"NUMBA_NUM_THREADS": "1"},  # one Numba thread per worker process
        )
        client = Client(cluster)
        closers = [client.close, cluster.close]

    def distributed(tasks, on_done):
        futures = client.map(fn, tasks, key=[f"riskrl-{t.key}" for t in tasks], retries=2, pure=False)
        for fut in as_completed(futures):
            on_done(fut.result())

    def close():
        for c in closers:
            c()

    return distributed, close


def sweep(
    spec_path: Path,
    out: Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: Progress = quiet,
) -> SweepOutcome:
    """Plan, run the missing tasks, merge every finished cell, write sweep.csv and the status."""
    if workers is not None and scheduler is not None:
        raise BadInput("--workers and --scheduler: give one of them")
    if workers is not None and workers < 1:
        raise BadInput(f"--workers {workers}: must be >= 1")
    spec = load_spec(spec_path)
    out = io.check_out_path(Path(out or default_out(spec.name)))
    text = yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)
    cells, tasks = plan(spec, Path(spec_path), out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    with io.locked(out, "run the sweep"):  # one sweep per directory
        io.check_writable(out)
        try:
            claim_dir(out, text, resume, force, progress)
        except io.RunDirError:
            if created:
                io.remove_owned(out)
            raise
        return _run(out, spec, text, cells, tasks, workers, scheduler, progress)


# What a sweep writes in its directory (the cells are run directories with their own markers).
SWEEP_FILES = [
    SWEEP_YAML,
    CELLS_CSV,
    STATUS_CSV,
    SWEEP_CSV,
    f"{TASKS}/",
    f"{TASKS}/{TASK_NPZ.format(key='?' * 16)}",
    f"{CELLS}/",
]


def claim_dir(
    out: Path, text: str, resume: bool, force: bool, progress: Progress,
    spec_file: str = SWEEP_YAML, files: list[str] = SWEEP_FILES, what: str = "sweep",
) -> None:  # fmt: skip
    """Make ``out`` this sweep's directory (``what``: or a benchmark's, whose copy of its file
    is ``spec_file`` and whose names are ``files``): a new or empty one, the same sweep's
    (resumed), or, with ``force``, another sweep's, of which only what riskrl wrote is removed."""
    previous = out / spec_file
    if not previous.exists():
        foreign = io.foreign_entries(out)
        if foreign:
            raise io.RunDirError(
                f"{out}: exists and is not a {what} directory (holds {foreign[0]}); choose another --out"
            )
        if resume:
            raise io.RunDirError(f"{out}: no {what} to resume")
    elif io.read_marker(out) is None:  # a sweep of an older version: its names are riskrl's
        io.record(out, files)
    try:
        same = previous.exists() and previous.read_text() == text
    except (OSError, UnicodeDecodeError):
        same = False
    if previous.exists():  # a killed worker's temporary task file (tasks/ has no marker of its own)
        io.remove_stale(out / TASKS, ours=True)
    if previous.exists() and not same:
        if not force:
            raise io.RunDirError(f"{out}: holds another {what}; pass --force to start over or --out DIR")
        kept = io.remove_owned(out, keep_dir=True)
        if kept:
            shown = ", ".join(kept[:3]) + (f" and {len(kept) - 3} more" if len(kept) > 3 else "")
            progress(f"{what}: --force removed the previous {what}; kept what riskrl did not write: {shown}")
    io.record(out, files)


def _run(out, spec, text, cells, tasks, workers, scheduler, progress) -> SweepOutcome:
    io.write_file(out / SWEEP_YAML, lambda p: p.write_text(text))
    io.record(out, [SWEEP_YAML])
    _write_frame(out, CELLS_CSV, pd.DataFrame([{"cell": c.name, **c.values} for c in cells]))
    for t in tasks:  # a corrupt or partial result is recomputed, said in one line
        if t.seeds is not None and t.result_path().exists():
            problem = io.checked_npz_problem(t.result_path())
            if problem is not None:
                progress(f"sweep: {t.result_path()}: {problem}; recomputing task {t.label}")
                t.result_path().unlink()
    todo = [t for t in tasks if not t.done()]
    outcome = SweepOutcome(out, skipped=len(tasks) - len(todo))
    progress(
        f"sweep: {len(cells)} cells, {len(tasks)} tasks; {outcome.skipped} already done, {len(todo)} to run"
        + (f" on {workers} workers" if workers else f" on {scheduler}" if scheduler else " in-process")
    )
    outcome.statuses = execute(todo, run_task, workers, scheduler, progress)
    failed_cells = {s["cell"] for s in outcome.failed}
    for cell in cells:
        mine = [t for t in tasks if t.cell == cell.index]
        if cell.index in failed_cells or not all(t.done() for t in mine):
            continue
        if mine[0].seeds is not None:
            merge_cell(mine, out)
    _write_status(out, tasks, outcome)
    _write_sweep_csv(out, spec, cells, failed_cells)
    return outcome


def execute(
    todo: list, fn, workers: int | None, scheduler: str | None, progress: Progress, what: str = "sweep"
):
    """Run the tasks ``todo`` through ``fn`` on the engine (``_engine``), with a progress line
    per finished task and the time left; returns their statuses in the order they finished."""
    statuses: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def on_done(status: dict[str, Any]) -> None:
        statuses.append(status)
        k, n = len(statuses), len(todo)
        rate = k / max(time.perf_counter() - t0, 1e-9)
        eta = (n - k) / rate if rate > 0 else float("nan")
        done = "done" if status["status"] == "done" else f"FAILED: {status['error']}"
        progress(f"{what}: [{k}/{n}] {status['task']} {done} ({status['seconds']:.1f} s); ETA {eta:.0f} s")

    run_all, close = _engine(workers, scheduler, fn)
    try:
        run_all(todo, on_done)
    finally:
        close()
    return statuses


def _write_status(out: Path, tasks: list[Task], outcome: SweepOutcome) -> None:
    by_key = {s["key"]: s for s in outcome.statuses}
    try:
        old = io.read_csv(out, STATUS_CSV, ("key",))
    except io.RunDirError:  # unreadable: the task files decide, as they always do
        old = None
    old_by_key = {} if old is None else {r["key"]: r for r in old.to_dict("records")}
    rows = []
    for t in tasks:
        s = by_key.get(t.key) or old_by_key.get(t.key) or {}
        done = t.done()  # the task's stored result decides, whatever was reported
        rows.append(
            {
                "key": t.key,
                "cell": f"c{t.cell:03d}",
                "seeds": "all" if t.seeds is None else f"{t.seeds[0]}-{t.seeds[1] - 1}",
                "status": "done" if done else s.get("status", "missing"),
                "error": "" if done else s.get("error", ""),
            }
        )
    _write_frame(out, STATUS_CSV, pd.DataFrame(rows))


def _write_sweep_csv(out: Path, spec: SweepSpec, cells: list[Cell], failed: set[int]) -> None:
    """sweep.csv: the swept keys as columns beside every column of each cell's main table."""
    frames = []
    for cell in cells:
        table = io.read_csv(out / CELLS / cell.name, CELL_COMMANDS[spec.command].table)
        if table is None or cell.index in failed:
            continue
        swept = {
            "cell": cell.name,
            **{k: json.dumps(v) if isinstance(v, list) else v for k, v in cell.values.items()},
        }
        frames.append(table.assign(**swept)[[*swept, *table.columns]])
    if frames:
        _write_frame(out, SWEEP_CSV, pd.concat(frames, ignore_index=True))


def _write_frame(out: Path, name: str, frame: pd.DataFrame) -> None:
    io.write_file(out / name, lambda p: frame.to_csv(p, index=False))
    io.record(out, [name])


def is_sweep_dir(path: Path) -> bool:
    return (Path(path) / SWEEP_YAML).exists()
