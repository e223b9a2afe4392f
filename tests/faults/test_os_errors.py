"""Issue 17, case 7: errors of the operating system are one line naming the path and the cause,
exit code 2, found before training where they can be; a full disk leaves nothing behind."""

from __future__ import annotations

import shutil

from tests.faults.helpers import QUICK, TINY, inproc, one_error_line, snapshot, temps

BIG = ["--set", "train.seeds=2", "--set", "train.episodes=200000", "--set", "train.log_every=1"]


def test_out_below_a_file_is_refused_before_training(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    res = inproc("train", QUICK, "--set", "train.episodes=50000000", "--out", f / "run")
    assert "is a file" in one_error_line(res) and "train:" not in res.stderr
    assert f.read_text() == "x"


def test_read_only_file_system(tmp_path, tmpfs):
    where = tmpfs("4M")
    run = where / "run"
    assert inproc("train", QUICK, *TINY, "--out", run).returncode == 0
    tmpfs.remount_ro(where)
    before = snapshot(where)
    for args in (
        ["train", QUICK, *TINY, "--out", where / "new"],
        ["train", QUICK, *TINY, "--out", run, "--force"],
        ["estimate-risk", run],
        ["report", run],
    ):
        res = inproc(*args)
        line = one_error_line(res)
        assert str(where) in line and ("read-only" in line or "not writable" in line), line
        assert "train:" not in res.stderr  # refused before any work
    assert snapshot(where) == before
    # Reading a read-only run into another directory works (the lock is not made inside it).
    res = inproc("report", run, "--out", tmp_path / "rep")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "rep" / "summary.md").exists()


def test_a_full_disk_is_one_line_and_leaves_the_disk_as_it_was(tmp_path, tmpfs):
    where = tmpfs("300K")
    (where / "thesis.tex").write_text("precious")
    free = shutil.disk_usage(where).free
    res = inproc("train", QUICK, *BIG, "--out", where / "run")  # train.csv alone is ~30 MB
    line = one_error_line(res)
    assert "no space left on device" in line, line
    assert sorted(p.name for p in where.iterdir()) == ["thesis.tex"]
    assert shutil.disk_usage(where).free == free
    assert temps(where) == []


def test_estimate_risk_on_a_full_disk_keeps_the_run(tmp_path, tmpfs):
    where = tmpfs("1M")
    run = where / "run"
    assert inproc("train", QUICK, *TINY, "--out", run).returncode == 0
    before = snapshot(run)
    filler = where / "filler"
    filler.write_bytes(b"\0" * (shutil.disk_usage(where).free - 20_000))
    res = inproc("estimate-risk", run, "--set", "risk.log_every=1", "--method", "td")
    assert "no space left on device" in one_error_line(res)
    filler.unlink()
    assert snapshot(run) == before and temps(where) == []
