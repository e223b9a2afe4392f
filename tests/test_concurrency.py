"""Several commands at once: no finished result is ever lost, writers of one run directory are
serialised by its lock, stale partial directories are cleaned. Real processes where it matters."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from riskrl import io
from tests.conftest import PAPER_GRID, ROOT

# ~1-2 s of training on 2 cores: long enough that both commands pass the start-up check before
# either finishes (then the second to finish must keep its results beside the first's).
SLOW = ["--set", "train.seeds=20", "--set", "train.episodes=100000", "--set", "train.log_every=1000"]


def _start(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "riskrl", *map(str, args)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _complete(run) -> bool:
    return all((run / f).exists() for f in ("config.yaml", "manifest.json", "train.csv", "q.npz"))


def test_two_trains_with_one_out_lose_nothing(tmp_path):
    out = tmp_path / "run"
    procs = [_start("train", PAPER_GRID, "--out", out, "--threads", "1", *SLOW) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results
    assert _complete(out)
    (err,) = [e for rc, e in results if rc == 2]
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and errors[0].startswith("riskrl: error: "), err
    kept = sorted(tmp_path.glob("run.kept-*"))
    if "kept in" in err:  # both ran to the end: the second's results are kept, not dropped
        assert len(kept) == 1 and str(kept[0]) in err and _complete(kept[0])
    else:  # the second started after the first had finished: refused before training
        assert "already exists" in err and not kept
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name or ".old-" in p.name]


def test_a_directory_appearing_meanwhile_is_not_replaced(tmp_path):
    """Deterministic form of the race: the target appears while the block runs."""
    out = tmp_path / "run"
    with pytest.raises(io.RunDirError, match="kept in") as err:
        with io.staged_dir(out, force=False) as tmp:
            (tmp / "mine.txt").write_text("new results")
            out.mkdir()
            (out / "theirs.txt").write_text("other results")
    assert (out / "theirs.txt").read_text() == "other results"
    (kept,) = tmp_path.glob("run.kept-*")
    assert (kept / "mine.txt").read_text() == "new results" and str(kept) in str(err.value)


def test_force_replaces_in_one_step(tmp_path):
    out = tmp_path / "run"
    for text in ("first", "second"):
        with io.staged_dir(out, force=True) as tmp:
            (tmp / "result.txt").write_text(text)
    assert (out / "result.txt").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no .old / .partial left


def test_writers_of_one_run_are_refused_while_it_is_locked(tmp_path):
    """estimate-risk in another process, while this one holds the run's lock: one line, exit 2."""
    run = tmp_path / "run"
    res = subprocess.run(
        [sys.executable, "-m", "riskrl", "train", "experiments/quick-grid.yaml", "--out", run],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    with io.locked(run, "run estimate-risk"):
        for cmd in (["estimate-risk", run], ["report", run]):
            other = subprocess.run(
                [sys.executable, "-m", "riskrl", *map(str, cmd)], cwd=ROOT, capture_output=True, text=True
            )
            assert other.returncode == 2, other.stderr
            assert f"riskrl pid {os.getpid()} is writing to this directory" in other.stderr
            assert other.stderr.count("\n") == 1
    assert not (run / "risk_summary.csv").exists()
    with io.locked(run, "x"):  # released: it can be taken again
        pass


def test_stale_partial_directories_are_removed(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a pid that no longer exists
    stale = tmp_path / f".old-run.partial-{dead.pid}"
    stale.mkdir()
    (stale / io.MARKER).write_text("riskrl")
    alive = tmp_path / f".busy.partial-{os.getppid()}"  # a live process: kept
    alive.mkdir()
    (alive / io.MARKER).write_text("riskrl")
    foreign = tmp_path / f".notours.partial-{dead.pid}"  # not riskrl's (no marker, not empty)
    foreign.mkdir()
    (foreign / "data").write_text("x")
    with io.staged_dir(tmp_path / "new", force=False) as tmp:
        (tmp / "x").write_text("1")
    assert not stale.exists() and alive.exists() and foreign.exists()
