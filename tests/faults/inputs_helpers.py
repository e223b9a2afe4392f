"""Helpers of the input-side fault tests: run riskrl as a real process, check its one-line error,
and snapshot a directory to show that nothing was written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def riskrl_env() -> dict[str, str]:
    """The environment of a riskrl subprocess: this checkout first on the path, no traceback
    mode, no .pyc files written next to the user's modules (they would count as written)."""
    env = {k: v for k, v in os.environ.items() if k != "RISKRL_DEBUG"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def riskrl(*args, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python -m riskrl --quiet ARGS`` in ``cwd``."""
    return subprocess.run(
        [sys.executable, "-m", "riskrl", "--quiet", *map(str, args)],
        cwd=cwd,
        env=riskrl_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def assert_one_line_error(res: subprocess.CompletedProcess, *fragments: str, code: int = 2) -> str:
    """Exit ``code``, the error in one last line ``riskrl: error: ...`` holding every fragment
    (before it, only riskrl's own progress lines), no traceback."""
    lines = res.stderr.strip().splitlines()
    assert res.returncode == code, (res.returncode, res.stderr)
    assert lines and lines[-1].startswith("riskrl: error: "), res.stderr
    assert all(line.startswith("riskrl: ") and "error" not in line for line in lines[:-1]), res.stderr
    assert "Traceback" not in res.stderr + res.stdout, res.stderr
    for fragment in fragments:
        assert fragment in lines[-1], (fragment, lines[-1])
    return lines[-1]


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (relative path -> content)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
