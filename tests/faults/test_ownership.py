"""Issue 17, cases 1-3 and the symlink case of 9: --force replaces only what riskrl wrote, and
one writer at a time. Real processes, real directories."""

from __future__ import annotations

import json
import os
import signal

from riskrl import io
from tests.faults.helpers import (
    QUICK,
    SLOW_RISK,
    TINY,
    complete_run,
    inproc,
    one_error_line,
    snapshot,
    start,
    temps,
    train_here,
    wait_locked,
)  # fmt: skip


def test_force_refuses_a_directory_that_merely_holds_a_manifest(tmp_path):
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "manifest.json").write_text("{}")
    (fake / "thesis.tex").write_text("precious")
    before = snapshot(fake)
    line = one_error_line(inproc("train", QUICK, *TINY, "--out", fake, "--force"))
    assert "not written by riskrl" in line and str(fake) in line
    assert snapshot(fake) == before
    assert temps(tmp_path) == []


def test_force_refuses_a_run_with_a_file_the_user_added(tmp_path):
    run = tmp_path / "run"
    assert inproc("train", QUICK, *TINY, "--out", run).returncode == 0
    (run / "notes.txt").write_text("my notes")
    (run / "figures").mkdir()
    (run / "figures" / "mine.png").write_bytes(b"\x89PNG mine")
    before = snapshot(run)
    line = one_error_line(inproc("train", QUICK, *TINY, "--set", "train.seed=1", "--out", run, "--force"))
    assert "notes.txt" in line and "figures/mine.png" in line
    assert snapshot(run) == before
    assert temps(tmp_path) == []


def test_force_replaces_a_run_riskrl_wrote_whole(tmp_path):
    """The rule does not forbid the common case: a run plus its estimate and report, replaced."""
    run = tmp_path / "run"
    assert inproc("train", QUICK, *TINY, "--out", run).returncode == 0
    assert inproc("estimate-risk", run, "--method", "exact").returncode == 0
    assert inproc("report", run).returncode == 0
    assert io.foreign_entries(run) == []
    res = inproc("train", QUICK, *TINY, "--set", "train.seed=1", "--out", run, "--force")
    assert res.returncode == 0, res.stderr
    assert "master_seed" in (run / "manifest.json").read_text()
    assert json.loads((run / "manifest.json").read_text())["master_seed"] == 1
    assert not (run / "risk_summary.csv").exists() and not (run / "figures").exists()
    assert complete_run(run)
    assert temps(tmp_path) == []


def test_an_older_marker_protects_unknown_files(tmp_path):
    """Directories of older versions (a text marker, no file list): riskrl's names only."""
    run = tmp_path / "run"
    assert inproc("train", QUICK, *TINY, "--out", run).returncode == 0
    (run / io.MARKER).write_text("written by riskrl 0.1.0; `--force` may replace this directory\n")
    (run / "draft.md").write_text("mine")
    line = one_error_line(inproc("train", QUICK, *TINY, "--out", run, "--force"))
    assert "draft.md" in line
    (run / "draft.md").unlink()
    assert inproc("train", QUICK, *TINY, "--out", run, "--force").returncode == 0


def test_train_force_is_refused_while_estimate_risk_writes(tmp_path):
    """Case 3: the lock is taken by train --force too; the run is never a mix of two. The
    estimate is then interrupted (Ctrl-C): exit 130, the run as it was, no temporary left."""
    run = tmp_path / "run"
    assert inproc("train", QUICK, *TINY, "--out", run).returncode == 0
    before = snapshot(run)
    est = start("estimate-risk", run, "--method", "mc", *SLOW_RISK)
    wait_locked(run, est)
    line = one_error_line(inproc("train", QUICK, *TINY, "--set", "train.seed=7", "--out", run, "--force"))
    assert "is writing to this directory" in line
    assert est.poll() is None  # still running: the refusal was the lock's
    est.send_signal(signal.SIGINT)
    assert est.wait(timeout=60) == 130, est.stderr.read()
    assert "nothing was left half-written" in est.stderr.read()
    assert snapshot(run) == before
    assert temps(tmp_path) == []


def test_estimate_risk_is_refused_while_train_force_replaces_the_run(tmp_path):
    run = tmp_path / "run"
    assert inproc("train", QUICK, *TINY, "--out", run).returncode == 0
    slow_train = ["--set", "train.seeds=40", "--set", "train.episodes=200000"]
    tr = start(
        "train", QUICK, *slow_train, "--set", "train.seed=5", "--out", run, "--force", "--threads", "1"
    )
    wait_locked(run, tr)
    line = one_error_line(inproc("estimate-risk", run, "--method", "exact"))
    assert "is writing to this directory" in line
    assert tr.wait(timeout=300) == 0, tr.stderr.read()
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["master_seed"] == 5 and "risk" not in manifest["phases"]
    assert "seed: 5" in (run / "config.yaml").read_text()
    assert not (run / "risk_summary.csv").exists()
    assert temps(tmp_path) == []


def test_force_on_a_symlinked_out_follows_it_and_leaves_no_stale_link(tmp_path):
    real = tmp_path / "real"
    assert inproc("train", QUICK, *TINY, "--out", real).returncode == 0
    link = tmp_path / "link"
    link.symlink_to(real)
    res = inproc("train", QUICK, *TINY, "--set", "train.seed=2", "--out", link, "--force")
    assert res.returncode == 0, res.stderr
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert json.loads((real / "manifest.json").read_text())["master_seed"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


def test_a_dangling_symlink_out_is_refused_before_training(tmp_path):
    link = tmp_path / "dangling"
    link.symlink_to(tmp_path / "nowhere")
    res = inproc("train", QUICK, "--set", "train.episodes=5000000", "--out", link)
    line = one_error_line(res)
    assert "does not exist" in line and "dangling" in line or "nowhere" in line
    assert "train:" not in res.stderr  # refused before any training began
    assert link.is_symlink() and sorted(p.name for p in tmp_path.iterdir()) == ["dangling"]


def test_a_riskrl_file_the_user_edited_is_theirs(tmp_path):
    """The marker holds the digest of what riskrl wrote: an edited summary.md is not overwritten
    by the next report, an edited config.yaml stops --force from replacing the run."""
    run = train_here(tmp_path / "run")
    assert inproc("report", run, "--out", tmp_path / "rep").returncode == 0
    (tmp_path / "rep" / "summary.md").write_text("my edited summary")
    line = one_error_line(inproc("report", run, "--out", tmp_path / "rep"))
    assert "summary.md" in line and "edited" in line
    assert (tmp_path / "rep" / "summary.md").read_text() == "my edited summary"
    (run / "config.yaml").write_text((run / "config.yaml").read_text() + "# my note\n")
    before = snapshot(run)
    line = one_error_line(inproc("train", QUICK, *TINY, "--out", run, "--force"))
    assert "config.yaml" in line
    assert snapshot(run) == before
    assert temps(tmp_path) == []


def test_a_user_file_inside_a_nested_run_directory_is_found(tmp_path):
    """tune-eta's policy/ is a run directory of its own (its own marker) inside the tuning: a
    file the user put there stops tune-eta --force, as one at the top would."""
    import yaml

    from tests.conftest import grid_raw

    exp = tmp_path / "exp.yaml"
    exp.write_text(yaml.safe_dump(grid_raw()))
    out = tmp_path / "tune"
    assert inproc("tune-eta", exp, "--delta", 0.4, "--out", out).returncode == 0
    (out / "policy" / "notes.txt").write_text("mine")
    before = snapshot(out)
    line = one_error_line(inproc("tune-eta", exp, "--delta", 0.4, "--out", out, "--force"))
    assert "policy/notes.txt" in line
    assert snapshot(out) == before and temps(tmp_path) == []
