"""Real processes for the fault-injection tests: run riskrl, look at what it left behind."""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "experiments" / "quick-grid.yaml"
TINY = ["--set", "train.seeds=2", "--set", "train.episodes=2000"]  # ~1 s of work
# An estimate-risk that runs for minutes (4 policies x 1,000 M Monte Carlo episodes, ~95 s at the
# 42 M episodes/s of a quiet 2-core machine): the tests interrupt it. (50 M took only 6 s once
# the kernels got faster.)
SLOW_RISK = ["--set", "risk.mc_episodes=1000000000", "--set", "risk.episodes=20000"]

# Every name riskrl uses for something unfinished or temporary.
TEMP = re.compile(r"(\.partial-\d+|\.old-\d+|\.tmp-\d+|^\.riskrl-tmp-\d+|\.kept-)")


def riskrl(*args, cwd=ROOT, timeout=300, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "riskrl", "-q", *map(str, args)],
        cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env,
    )  # fmt: skip


def inproc(*args) -> subprocess.CompletedProcess:
    """The command in this process (Typer's runner: the same error handling, no start-up cost):
    for the checks of what a command says and writes that need no process of their own."""
    from typer.testing import CliRunner

    from riskrl.cli import app

    res = CliRunner().invoke(app, ["-q", *map(str, args)])
    err = getattr(res, "stderr", None) or res.output
    return subprocess.CompletedProcess(args, res.exit_code, res.stdout, err)


def train_here(out: Path, *overrides: str, experiment: Path = QUICK) -> Path:
    """A small trained run (in this process: the set-up of a test, not what it checks)."""
    from riskrl.pipelines.train import train

    sets = ["train.seeds=2", "train.episodes=2000", *overrides]
    return train(experiment, out, sets)


def _default_signals() -> None:
    """In the child before exec: SIGHUP, SIGINT and SIGTERM at their defaults, as in a terminal.
    riskrl leaves a signal its parent ignored ignored (``nohup``, a job started with Ctrl-C
    ignored), so under ``nohup make test`` the signal tests would otherwise send a SIGHUP that
    nothing hears."""
    for sig in (signal.SIGHUP, signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)


def start(*args, cwd=ROOT, env=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "riskrl", "-q", *map(str, args)],
        cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=_default_signals,
    )  # fmt: skip


def wait_for(path: Path, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        if time.monotonic() - t0 > timeout:
            raise TimeoutError(path)
        time.sleep(0.02)


def wait_locked(d: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until ``proc`` holds the lock of directory ``d`` (its pid is in the lock file, and the
    lock cannot be taken)."""
    lock = Path(d) / ".riskrl.lock"
    t0 = time.monotonic()
    while not (lock.exists() and f"pid {proc.pid}" in lock.read_text() and _held(lock)):
        if proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode} first: {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            raise TimeoutError(lock)
        time.sleep(0.02)


def _held(lock: Path) -> bool:
    fd = os.open(lock, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def snapshot(d: Path) -> dict[str, str]:
    """relative path -> sha256 of every file below ``d`` (links and directories by name); the
    lock file riskrl may create to refuse a command is left out."""
    out = {}
    for p in sorted(Path(d).rglob("*")):
        rel = p.relative_to(d).as_posix()
        if p.name == ".riskrl.lock":
            continue
        if p.is_symlink():
            out[rel] = "link:" + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_dir():
            out.setdefault(rel + "/", "dir")
    return out


def temps(d: Path) -> list[str]:
    """Temporary or unfinished entries anywhere below ``d``."""
    return sorted(p.relative_to(d).as_posix() for p in Path(d).rglob("*") if TEMP.search(p.name))


def one_error_line(res: subprocess.CompletedProcess, code: int = 2) -> str:
    """The command failed with ``code`` and said so in exactly one line, no traceback."""
    assert res.returncode == code, (res.returncode, res.stderr)
    errors = [line for line in res.stderr.splitlines() if line.startswith("riskrl: error:")]
    assert len(errors) == 1, res.stderr
    assert "Traceback" not in res.stderr and "internal error" not in res.stderr, res.stderr
    return errors[0]


def complete_run(d: Path) -> bool:
    """A run directory that looks finished has every training file, and its marker lists them."""
    from riskrl import io

    names = {"config.yaml", "manifest.json", "train.csv", "q.npz", "policy.csv"}
    listed = set(io.read_marker(d) or {})
    return all((d / n).is_file() for n in names) and names <= listed
