"""Issue 17, cases 2 and 5 and the sweep parts of 7-9: a sweep removes only what it wrote,
recomputes a corrupt task result, runs alone in its directory. Real processes."""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from benchmarks.golden import hash_tree
from riskrl import io
from tests.faults.helpers import QUICK, inproc, one_error_line, riskrl, start, temps, wait_locked

SET = ["train.seeds=2", "train.episodes=2000", "risk.episodes=1000", "risk.mc_episodes=1000"]


def _spec(tmp_path: Path, probs=(0.85, 0.9), name="sw", extra=()) -> Path:
    raw = {"name": name, "experiment": str(QUICK), "grid": {"env.success_prob": list(probs)},
           "set": [*SET, *extra], "seeds_per_task": 1}  # fmt: skip
    path = tmp_path / f"{name}-{len(probs)}-{len(extra)}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _cell_files(out: Path) -> dict[str, str]:
    """The cells' and sweep.csv's hashes, timings and versions left out (as make golden does)."""
    return {k: v for k, v in hash_tree(out).items() if k.startswith("cells/") or k == "sweep.csv"}


def test_force_keeps_what_the_user_put_in_a_sweep_directory(tmp_path):
    out = tmp_path / "sw"
    assert inproc("sweep", _spec(tmp_path), "--out", out).returncode == 0
    (out / "NOTES.txt").write_text("my notes")
    (out / "mydata").mkdir()
    (out / "mydata" / "x.csv").write_text("1,2\n")
    (out / "cells" / "c000" / "mine.txt").write_text("inside a cell")
    other = _spec(tmp_path, probs=(0.8,))
    res = inproc("sweep", other, "--out", out)
    assert "holds another sweep" in one_error_line(res)
    res = inproc("sweep", other, "--out", out, "--force")
    # The old sweep's files go, the user's stay; the cell holding the user's file is not replaced.
    assert "kept what riskrl did not write" in res.stderr and "NOTES.txt" in res.stderr
    assert "cells/c000" in one_error_line(res)
    assert (out / "NOTES.txt").read_text() == "my notes"
    assert (out / "mydata" / "x.csv").read_text() == "1,2\n"
    assert (out / "cells" / "c000" / "mine.txt").read_text() == "inside a cell"
    (out / "cells" / "c000" / "mine.txt").unlink()
    res = inproc("sweep", other, "--out", out)  # the new sweep, finished
    assert res.returncode == 0, res.stderr
    assert (out / "NOTES.txt").read_text() == "my notes" and (out / "mydata" / "x.csv").exists()
    assert sorted(p.name for p in (out / "cells").iterdir()) == ["c000"]  # the new sweep's one cell
    assert temps(tmp_path) == []


def test_a_truncated_or_empty_task_result_is_recomputed(tmp_path):
    spec, out = _spec(tmp_path), tmp_path / "sw"
    assert inproc("sweep", spec, "--out", out).returncode == 0
    good = _cell_files(out)
    tasks = sorted((out / "tasks").iterdir())
    assert len(tasks) == 4
    tasks[0].write_bytes(tasks[0].read_bytes()[:100])  # truncated
    tasks[1].write_bytes(b"")  # empty
    data = bytearray(tasks[2].read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte
    tasks[2].write_bytes(bytes(data))
    res = inproc("sweep", spec, "--out", out)
    assert res.returncode == 0, res.stderr
    assert res.stderr.count("recomputing task") == 3, res.stderr
    assert _cell_files(out) == good  # merged from recomputed results, byte-identical
    assert inproc("sweep", spec, "--out", out, "--resume").returncode == 0
    assert temps(tmp_path) == []


def test_a_binary_status_file_does_not_stop_the_sweep(tmp_path):
    spec, out = _spec(tmp_path), tmp_path / "sw"
    assert inproc("sweep", spec, "--out", out).returncode == 0
    (out / "sweep_status.csv").write_bytes(bytes(range(256)) * 4)
    res = inproc("sweep", spec, "--out", out)
    assert res.returncode == 0, res.stderr
    assert (out / "sweep_status.csv").read_text().startswith("key,cell,seeds,status")


def test_two_sweeps_on_one_out_cannot_both_run(tmp_path):
    spec, out = _spec(tmp_path, extra=("train.episodes=20000000",)), tmp_path / "sw"
    first = start("sweep", spec, "--out", out)
    wait_locked(out, first)
    line = one_error_line(inproc("sweep", spec, "--out", out))
    assert "is writing to this directory" in line
    first.terminate()
    assert first.wait(timeout=60) == 143, first.stderr.read()
    assert inproc("sweep", _spec(tmp_path), "--out", out, "--force").returncode == 0
    assert temps(tmp_path) == []


def test_sweep_out_naming_a_file_is_one_line(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    assert "not a directory" in one_error_line(inproc("sweep", _spec(tmp_path), "--out", f))
    below = one_error_line(inproc("sweep", _spec(tmp_path), "--out", f / "sub"))
    assert "is a file" in below
    assert f.read_text() == "x"


def test_a_directory_of_other_files_is_not_taken_over(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "paper.tex").write_text("x")
    assert "not a sweep directory" in one_error_line(inproc("sweep", _spec(tmp_path), "--out", out))
    assert sorted(p.name for p in out.iterdir() if p.name != io.LOCK) == ["paper.tex"]


def test_temporaries_of_killed_workers_go_and_look_alikes_stay(tmp_path):
    """A worker killed while saving leaves tasks/.KEY.tmp-PID.npz, a killed command a marker
    temporary: the next sweep removes them. Files of the user that merely look similar (another
    name, a live process's number) are kept."""
    import json
    import subprocess
    import sys

    spec, out = _spec(tmp_path), tmp_path / "sw"
    assert riskrl("sweep", spec, "--out", out).returncode == 0
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = [out / "tasks" / f".0123456789abcdef.tmp-{dead.pid}.npz", out / f".riskrl.tmp-{dead.pid}",
             out / f".sweep_status.csv.tmp-{dead.pid}"]  # fmt: skip
    kept = [out / f".thesis.tex.tmp-{dead.pid}", out / "tasks" / f".0123456789abcdef.tmp-{os.getpid()}.npz",
            out / ".riskrl-mine.txt"]  # fmt: skip
    for p in stale + kept:
        p.write_bytes(b"x")
    (out / f".riskrl-tmp-{dead.pid}").mkdir()  # a killed command's staging directory
    res = riskrl("sweep", spec, "--out", out)  # a real process
    assert res.returncode == 0, res.stderr
    assert not any(p.exists() for p in stale) and not (out / f".riskrl-tmp-{dead.pid}").exists()
    assert all(p.read_bytes() == b"x" for p in kept)
    assert json.loads((out / io.MARKER).read_text())["files"]  # the sweep's marker is intact
    res = riskrl("sweep", _spec(tmp_path, probs=(0.8,)), "--out", out, "--force")
    assert ".thesis.tex.tmp" in res.stderr and ".riskrl-mine.txt" in res.stderr  # kept, and said
    assert all(p.read_bytes() == b"x" for p in kept)
