from __future__ import annotations

import contextlib
import subprocess
from pathlib import Path

import pytest


@pytest.fixture
def tmpfs(tmp_path):
    """mount(size, ro=False) -> a fresh tmpfs directory (a small disk to fill, or a read-only
    file system); skipped where this process may not mount (not root, no CAP_SYS_ADMIN)."""
    mounted: list[Path] = []

    def mount(size: str = "4M", ro: bool = False) -> Path:
        where = tmp_path / f"mnt{len(mounted)}"
        where.mkdir()
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                             capture_output=True, text=True)  # fmt: skip
        if res.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({res.stderr.strip() or 'not permitted'})")
        mounted.append(where)
        return where

    def remount_ro(where: Path) -> None:
        subprocess.run(["mount", "-o", "remount,ro", str(where)], check=True)

    mount.remount_ro = remount_ro
    yield mount
    for where in reversed(mounted):
        with contextlib.suppress(Exception):
            subprocess.run(["umount", "-l", str(where)], check=False)
