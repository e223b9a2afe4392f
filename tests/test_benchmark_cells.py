"""`riskrl benchmark` in cells: a seed's outcomes do not depend on the seeds beside it, the
cells run through the sweep engine (in process, a 2-worker LocalCluster, interrupted and
resumed) give benchmark.csv byte for byte as the in-process run, a suite directory's worlds and
stored optima are read (a changed suite refused), and the header and schema are written."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import asdict

import pandas as pd
import pytest
import yaml

from riskrl.base.errors import BadInput
from riskrl.io import RunDirError
from riskrl.pipelines import benchmark as B
from riskrl.pipelines import benchmark_cells as BC
from riskrl.pipelines import suite as suite_pipeline
from riskrl.pipelines.benchmark_header import COLUMNS, columns
from tests.conftest import PAPER_GRID, ROOT

TWO_GOALS = ROOT / "experiments" / "grids" / "two-goals.yaml"
SETTINGS = {  # a tiny budget: every method runs, each cell in about a second
    "seeds": 2,
    "budget": 8000,
    "mc_episodes": 1000,
    "fixed_eta": {"etas": [0, 15, 50]},
    "tune": {"trials": 4},
    "dual": {"update_every": 1000, "snapshots": 3},
    "pid": {"update_every": 1000, "snapshots": 3},
}


def _bench(tmp_path, name="cells", **kw):
    raw = {
        "name": name,
        **SETTINGS,
        "worlds": [
            {"name": "paper", "experiment": str(PAPER_GRID), "deltas": [0.40, 0.45]},
            {"name": "two-goals", "experiment": str(TWO_GOALS), "deltas": [0.1]},
        ],
        **kw,
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _values(outcomes):
    """Everything of each outcome but its wall time."""
    return {k: {f: v for f, v in asdict(o).items() if f != "seconds"} for k, o in outcomes.items()}


def test_a_seeds_outcomes_do_not_depend_on_the_seeds_beside_it(tmp_path):
    """Every method (fixed-eta, tune-eta(-mixture), and dual / pid, whose one kernel call runs
    all (Delta, seed) rows) gives seed s the same values, bit for bit, in a cell of seeds 0 and
    1 as in a cell of seed s alone (paper grid, Deltas 0.40 and 0.45, 8,000 episodes)."""
    path = _bench(tmp_path)
    suite = B.load_suite(path)
    w = suite.worlds[0]
    world = B.load_world(path, w)
    joined = _values(B.run_cell(world, suite, w, [0, 1]))
    split = {}
    for s in (1, 0):  # the other order too
        split |= _values(B.run_cell(B.load_world(path, w), suite, w, [s]))
    assert joined.keys() == split.keys() and len(joined) == 2 * 2 * 7
    assert joined == split  # == on floats: bit equality (no NaN among these values but eta's)


def _bytes(out):
    return (out / "benchmark.csv").read_bytes()


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("inproc")
    path = _bench(tmp)
    out, res = B.benchmark(path, tmp / "out")
    return tmp, path, out, res


def test_cells_in_process_give_the_same_bytes_and_the_schema(in_process, tmp_path):
    tmp, path, out, res = in_process
    assert list(res.frame.columns) == columns(anytime=False)  # the documented schema, in order
    assert set(COLUMNS) - set(columns(anytime=False)) == {"regret_auc", "violation_auc"}
    timings = pd.read_csv(out / "benchmark_timings.csv")
    assert list(timings.columns) == ["world", "delta", "method", "seed", "wall_seconds"]
    assert len(timings) == len(res.frame) == 3 * 7 * 2
    header = json.loads((out / "benchmark.json").read_text())
    assert header["suite"] is None and len(header["benchmark_file_sha256"]) == 64
    assert set(header["packages"]) == {"python", "numpy", "numba", "scipy", "pandas"}
    assert header["machine"]["cpu_count"] >= 1 and header["settings"]["budget"] == 8000
    assert header["columns"] == columns(anytime=False) and header["engine"] == "in-process"
    cells, _ = BC.benchmark_tasks(path, tmp_path / "cells")
    assert _bytes(cells) == _bytes(out)
    assert len(list((cells / "tasks").glob("*.json"))) == 2 * 2  # (world, seed) cells


def test_an_interrupted_benchmark_resumes_with_the_finished_cells_and_ends_identical(
    in_process, tmp_path, monkeypatch
):
    _, path, out, _ = in_process
    ran = []
    real = BC._run_cell_task

    def interrupted(task):
        if len(ran) == 2:
            raise KeyboardInterrupt  # Ctrl-C during the third cell
        ran.append(task.label)
        real(task)

    monkeypatch.setattr(BC, "_run_cell_task", interrupted)
    with pytest.raises(KeyboardInterrupt):
        BC.benchmark_tasks(path, tmp_path / "b")
    assert not (tmp_path / "b" / "benchmark.csv").exists()  # nothing half-written
    assert len(list((tmp_path / "b" / "tasks").glob("*.json"))) == 2
    monkeypatch.setattr(BC, "_run_cell_task", lambda t: (ran.append(t.label), real(t)))
    lines = []
    BC.benchmark_tasks(path, tmp_path / "b", resume=True, progress=lines.append)
    assert len(ran) == 4  # the two finished cells were not run again
    assert any("2 already done, 2 to run" in line for line in lines)
    assert _bytes(tmp_path / "b") == _bytes(out)
    with pytest.raises(RunDirError, match="holds another benchmark"):  # another file, same --out
        BC.benchmark_tasks(_bench(tmp_path, "other"), tmp_path / "b")


def test_a_two_worker_local_cluster_gives_the_same_bytes(in_process, tmp_path):
    pytest.importorskip("distributed")
    _, path, out, _ = in_process
    got, _ = BC.benchmark_tasks(path, tmp_path / "dask", workers=2)
    assert _bytes(got) == _bytes(out)
    assert json.loads((got / "benchmark.json").read_text())["engine"] == "2 workers"


# --------------------------------------------------------------------------------------------
# A suite directory


def _tiny_suite(tmp_path):
    shutil.copy(PAPER_GRID, tmp_path / "paper.yaml")
    spec = {
        "name": "tiny-suite",
        "template": "paper.yaml",
        "rewards": {"step_cost": 1.0, "eta": [15]},
        "generated": [
            {"prefix": "g8", "rows": 8, "cols": 8, "density": 0.2, "success_prob": 0.8, "seeds": [3]}
        ],
        "experiments": [{"name": "paper", "experiment": "paper.yaml", "deltas": [0.40]}],
        "delta_fractions": [0.5],
    }
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(spec))
    return suite_pipeline.build(tmp_path / "tiny.yaml", tmp_path / "suites" / "tiny")


def test_a_benchmark_of_a_suite_uses_its_worlds_and_stored_optima_and_refuses_a_changed_one(tmp_path):
    suite_dir = _tiny_suite(tmp_path)
    raw = {"name": "of-suite", **SETTINGS, "seeds": 1, "methods": ["fixed-eta", "dual"]}
    path = tmp_path / "bench.yaml"
    path.write_text(yaml.safe_dump({**raw, "suite": "suites/tiny"}))
    out, res = B.benchmark(path, tmp_path / "out")
    optima = pd.read_csv(suite_dir / "optima.csv")
    got = res.frame.groupby(["world", "delta"], sort=False)[["j_star", "eta_star"]].first().reset_index()
    assert got[["world", "delta"]].values.tolist() == optima[["world", "delta"]].values.tolist()
    assert (got["j_star"].to_numpy() == optima["j_star"].to_numpy()).all()  # stored, not re-solved
    assert (got["eta_star"].to_numpy() == optima["eta_star"].to_numpy()).all()
    header = json.loads((out / "benchmark.json").read_text())
    version = json.loads((suite_dir / "suite.json").read_text())["version"]
    assert header["suite"]["name"] == "tiny-suite" and header["suite"]["version"] == version
    assert f"version {version}" in (out / "benchmark.md").read_text()
    # The directory itself: its defaults (no run here: the default budget is large)
    direct = B.load_suite(suite_dir)
    assert direct.name == "tiny-suite" and direct.budget == B.Suite.model_fields["budget"].default
    assert [w.name for w in B.plan(direct, suite_dir).worlds] == ["g8-s3", "paper"]
    # A changed world: refused in one line naming suite.json, before anything is written
    world = suite_dir / "worlds" / "g8-s3.yaml"
    world.write_text(world.read_text().replace("success_prob: 0.8", "success_prob: 0.85"))
    with pytest.raises(BadInput, match=r"tiny/suite.json: the suite changed .*worlds/g8-s3.yaml"):
        B.benchmark(path, tmp_path / "out2")
    assert not (tmp_path / "out2").exists()
    cli = subprocess.run(
        [sys.executable, "-m", "riskrl", "benchmark", str(path), "--out", str(tmp_path / "out3")],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert cli.returncode == 2 and len(cli.stderr.strip().splitlines()) == 1, cli.stderr
    assert "suite.json" in cli.stderr


@pytest.mark.parametrize(
    "change, message",
    [
        ({"worlds": []}, "worlds: list the worlds, or give suite"),
        ({"suite": "x"}, "worlds: list the worlds, or give suite"),  # both
    ],
)
def test_worlds_or_a_suite_one_of_them(tmp_path, change, message):
    from riskrl.base.config import ConfigError

    with pytest.raises(ConfigError, match=message):
        B.load_suite(_bench(tmp_path, **change))


def test_benchmark_v1_reads_the_v1_suite_and_its_version():
    path = ROOT / "experiments" / "benchmark-v1.yaml"
    stored = B.plan(B.load_suite(path), path)
    header = json.loads((ROOT / "experiments" / "suites" / "riskrl-bench-v1" / "suite.json").read_text())
    assert stored.suite["version"] == header["version"] and len(stored.worlds) == 14
    assert sum(len(w.deltas) for w in stored.worlds) == header["cells"] == 42


def test_anytime_curves_from_cells_are_the_in_process_ones(tmp_path):
    """With ``anytime:`` the checkpoints run inside each (world, seed) cell: the cell tasks give
    benchmark.csv (with its AUC columns) and anytime.csv byte-identical to an in-process run."""
    path = _bench(
        tmp_path,
        "anytime",
        anytime={"checkpoints": 2, "first": 0.5},
        worlds=[{"name": "paper", "experiment": str(PAPER_GRID), "deltas": [0.45]}],
    )
    out, res = B.benchmark(path, tmp_path / "inproc")
    assert list(res.frame.columns) == columns(anytime=True)
    assert sorted(res.anytime["budget"].unique()) == [4000, 8000]
    cells, _ = BC.benchmark_tasks(path, tmp_path / "cells")
    for name in ("benchmark.csv", "anytime.csv"):
        assert (cells / name).read_bytes() == (out / name).read_bytes(), name


def test_a_benchmark_process_killed_mid_run_keeps_the_users_file_and_resumes_identical(in_process, tmp_path):
    """A real ``riskrl benchmark --resume`` process (the cells in-process on the sweep engine)
    killed with SIGKILL after its first stored cell; a user's file in the output directory and a
    stale cell temporary of a dead process: the file is untouched, the temporary is removed by
    the next run, which finishes the cells left and gives the in-process run's bytes."""
    from tests.faults.helpers import start, temps, wait_for

    _, path, out, _ = in_process
    b = tmp_path / "b"
    BC.benchmark_tasks(path, b)  # a finished cell-wise run: the directory is riskrl's
    (b / "benchmark.csv").unlink()
    (b / "notes.txt").write_text("mine")  # the user's, not in riskrl's marker
    for task in sorted((b / "tasks").glob("*.json"))[:3]:
        task.unlink()  # three cells to run again
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = b / "tasks" / f".{'0' * 16}.json.tmp-{dead.pid}"  # what a killed worker leaves
    stale.write_text("cut sh")
    proc = start("benchmark", path, "--out", b, "--resume")
    before = len(list((b / "tasks").glob("*.json")))
    t0 = time.monotonic()
    while len(list((b / "tasks").glob("*.json"))) == before and proc.poll() is None:
        assert time.monotonic() - t0 < 120
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert (b / "notes.txt").read_text() == "mine"
    assert not stale.exists()  # removed at the start of the killed run (its process is dead)
    res = subprocess.run(
        [sys.executable, "-m", "riskrl", "-q", "benchmark", str(path), "--out", str(b), "--resume"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    wait_for(b / "benchmark.csv")
    assert _bytes(b) == _bytes(out) and (b / "notes.txt").read_text() == "mine"
    assert temps(b) == []
