"""Issue 17, case 4 and the kill tests: Ctrl-C, SIGTERM, SIGHUP and kill -9 at several points of
train, estimate-risk and sweep. Afterwards the user's files are intact, nothing unfinished looks
finished, the exit code is the documented one, and no temporary file survives the next command.

The delays are fixed (no timing assertions): each run is stopped wherever it happens to be, and
every outcome it can reach is checked."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from riskrl import io
from tests.faults.helpers import (
    QUICK,
    ROOT,
    SLOW_RISK,
    TINY,
    complete_run,
    inproc,
    snapshot,
    start,
    temps,
    wait_for,
    wait_locked,
)

CODES = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129, signal.SIGKILL: -9}
TRAIN = ["--set", "train.seeds=6", "--set", "train.episodes=300000"]  # a few seconds of training


def _stop(proc, sig, delay):
    time.sleep(delay)
    proc.send_signal(sig)
    rc = proc.wait(timeout=120)
    return rc, proc.stderr.read()


@pytest.mark.parametrize(
    "sig, delay",
    [(signal.SIGTERM, 0.0), (signal.SIGTERM, 1.5), (signal.SIGHUP, 0.5), (signal.SIGINT, 1.0),
     (signal.SIGKILL, 0.5)],
)  # fmt: skip
def test_train_stopped_anywhere_leaves_nothing_unfinished(tmp_path, sig, delay):
    """The signal arrives ``delay`` s after training began (its staging directory exists)."""
    (tmp_path / "thesis.tex").write_text("precious")
    out = tmp_path / "run"
    proc = start("train", QUICK, *TRAIN, "--out", out, "--threads", "1")
    wait_for(tmp_path / f".run.partial-{proc.pid}")
    rc, err = _stop(proc, sig, delay)
    if rc == 0 or (rc == -sig and "wrote" in err):  # done before the signal (or in Python's exit)
        assert complete_run(out)
    else:
        assert rc == CODES[sig], err
        if sig != signal.SIGKILL:
            assert "nothing was left half-written" in err or "terminated" in err, err
            assert err.count("riskrl: error:") == 1 and "Traceback" not in err, err
            assert temps(tmp_path) == []  # cleaned on the way out
        assert not out.exists() or complete_run(out)
    # The next command in the same place removes what a killed one left, and works.
    assert inproc("train", QUICK, *TINY, "--out", tmp_path / "next").returncode == 0
    assert temps(tmp_path) == []
    assert (tmp_path / "thesis.tex").read_text() == "precious"


@pytest.mark.parametrize(
    "sig, delay",
    [(signal.SIGINT, 0.5), (signal.SIGTERM, 1.5), (signal.SIGHUP, 3.0), (signal.SIGKILL, 2.0)],
)
def test_estimate_risk_stopped_anywhere_keeps_the_run(tmp_path, sig, delay):
    run = tmp_path / "run"
    assert inproc("train", QUICK, *TINY, "--out", run).returncode == 0
    assert inproc("estimate-risk", run, "--method", "exact").returncode == 0
    (run / "notes.txt").write_text("mine")
    io.record(run, [])  # notes.txt stays foreign
    before = snapshot(run)
    proc = start("estimate-risk", run, "--method", "mc", *SLOW_RISK)
    wait_locked(run, proc)
    rc, err = _stop(proc, sig, delay)
    assert rc == CODES[sig], err
    if sig != signal.SIGKILL:
        assert err.strip().endswith("nothing was left half-written"), err
        assert temps(tmp_path) == []
    assert snapshot(run) == {k: v for k, v in before.items()} | {
        k: v for k, v in snapshot(run).items() if k.startswith(".riskrl-tmp-")
    }  # the run as it was (a killed process's staging directory aside)
    assert inproc("estimate-risk", run, "--method", "exact").returncode == 0
    assert temps(tmp_path) == []  # the next command removed the killed one's staging directory
    assert (run / "notes.txt").read_text() == "mine"


def test_run_terminated_in_its_risk_phase_says_training_is_complete(tmp_path):
    out = tmp_path / "run"
    proc = start("run", QUICK, *TINY, *SLOW_RISK, "--out", out)
    t0 = time.monotonic()
    while not (out / "q.npz").exists():
        assert time.monotonic() - t0 < 120 and proc.poll() is None
        time.sleep(0.05)
    wait_locked(out, proc)
    rc, err = _stop(proc, signal.SIGTERM, 0.5)
    assert rc == 143, err
    assert "terminated (SIGTERM) during risk estimation; training is complete" in err
    assert complete_run(out) and not (out / "risk_summary.csv").exists()
    assert temps(tmp_path) == []


@pytest.mark.parametrize("sig, delay", [(signal.SIGKILL, 4.0)])  # SIGTERM: test_sweep_faults
def test_sweep_killed_then_rerun_gives_the_uninterrupted_result(tmp_path, sig, delay):
    import yaml

    from benchmarks.golden import hash_tree

    raw = {"name": "sw", "experiment": str(QUICK), "grid": {"env.success_prob": [0.85, 0.9]},
           "set": ["train.seeds=4", "train.episodes=30000", "risk.episodes=2000", "risk.mc_episodes=2000"],
           "seeds_per_task": 1}  # fmt: skip
    spec = tmp_path / "sw.yaml"
    spec.write_text(yaml.safe_dump(raw))
    ref, out = tmp_path / "ref", tmp_path / "sw"
    assert inproc("sweep", spec, "--out", ref).returncode == 0
    rc, err = _stop(start("sweep", spec, "--out", out), sig, delay)
    assert rc in (0, CODES[sig]), err
    res = inproc("sweep", spec, "--out", out)
    assert res.returncode == 0, res.stderr
    assert temps(tmp_path) == []

    def results(d):
        return {k: v for k, v in hash_tree(d).items() if k.startswith("cells/") or k == "sweep.csv"}

    assert results(out) == results(ref)


def test_the_staging_directory_of_a_killed_command_is_removed_by_the_next(tmp_path):
    """Whatever a killed command had staged (here files no riskrl table is named like) goes;
    a directory merely named like a staging one, without riskrl's staging marker, stays."""
    import json
    import subprocess
    import sys

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    staged = tmp_path / f".tune.partial-{dead.pid}"
    (staged / "policy").mkdir(parents=True)
    (staged / "policy" / "weights.bin").write_bytes(b"x" * 1000)
    (staged / io.MARKER).write_text(json.dumps({"written_by": "riskrl", "files": [], "staging": True}))
    mine = tmp_path / f".mine.partial-{dead.pid}"
    mine.mkdir()
    (mine / "data.bin").write_bytes(b"mine")
    assert inproc("train", QUICK, *TINY, "--out", tmp_path / "run").returncode == 0
    assert not staged.exists()
    assert (mine / "data.bin").read_bytes() == b"mine"


def test_a_signal_whose_exception_was_swallowed_is_raised_again(monkeypatch):
    """Python drops an exception raised in a ctypes callback (Numba loading its cache): the
    signal is then raised again between kernel chunks and before any result is moved in."""
    from riskrl.base import errors, progress

    monkeypatch.setattr(errors, "_signalled", None)
    try:
        errors._on_signal(signal.SIGTERM, None)
    except errors.Terminated:
        pass  # swallowed, as in a callback
    ticker = progress.Ticker("x", 1, None)
    with pytest.raises(errors.Terminated):
        ticker.next(10, 100)
    with pytest.raises(errors.Terminated), io.critical():
        raise AssertionError("critical() must not be entered after a signal")
    monkeypatch.setattr(errors, "_signalled", None)
    assert ticker.next(10, 100) > 0  # no signal: chunks as before


def test_an_interrupt_inside_a_finalizer_prints_no_traceback():
    """A signal whose interrupt is raised inside a ``__del__`` (llvmlite freeing compiler objects,
    seen once when SIGTERM came at the start of a train) is not printed as "Exception ignored ...
    Traceback": check_signal raises it again. Other errors in finalizers are still printed."""
    script = (
        "import sys\n"
        "from riskrl.base import errors\n"
        "errors.install_signal_handlers()\n"
        "class Freed:\n"
        "    def __init__(self, exc): self.exc = exc\n"
        "    def __del__(self): raise self.exc\n"
        "Freed(ValueError('a bug')).__init__\n"
        "errors._signalled = 15\n"
        "Freed(errors.Terminated(15)).__init__\n"
        "print('after', file=sys.stderr)\n"
    )
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stderr.count("Exception ignored") == 1 and "ValueError: a bug" in res.stderr, res.stderr
    assert "Terminated" not in res.stderr and res.stderr.rstrip().endswith("after"), res.stderr


def test_a_handled_interrupt_exits_with_its_code_though_cpython_flagged_it_unhandled(tmp_path):
    """CPython flags a KeyboardInterrupt that left code run by its PyRun_* functions (Ctrl-C
    while Numba's first kernel imports scipy.linalg) and, under ``python -m`` (as the tests and
    many users run riskrl), kills the process with SIGINT at exit (status -2), though riskrl
    handled it: planted here by setting the flag, the process must still exit with its own
    code, 130."""
    (tmp_path / "flagged.py").write_text(
        "import ctypes, sys\n"
        "from riskrl.base import errors\n"
        "errors.install_signal_handlers()\n"
        "ctypes.c_int.in_dll(ctypes.pythonapi, '_Py_UnhandledKeyboardInterrupt').value = 1\n"
        "errors._signalled = 2\n"
        "sys.exit(130)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    assert subprocess.run([sys.executable, "-m", "flagged"], cwd=tmp_path, env=env).returncode == 130
