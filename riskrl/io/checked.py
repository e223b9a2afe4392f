"""Result files that prove their integrity: an .npz with the SHA-256 of its arrays inside.

A sweep's task results are such files: a truncated, empty or altered one (a killed worker, a
full disk, a copy gone wrong) is found when it is checked and recomputed, never merged.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numpy as np

CHECKSUM = "__sha256__"  # in every checked file: the digest of all its other arrays


def _digest(arrays: dict[str, np.ndarray]) -> np.ndarray:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8)


def save_checked_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``arrays`` saved atomically with their checksum (a sweep's task results); the temporary
    file is removed on every exit path (a stale one of a killed process by the next command)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}.npz")
    try:
        np.savez(tmp, **arrays, **{CHECKSUM: _digest(arrays)})
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@functools.lru_cache(maxsize=4096)
def _checked(path: str, mtime_ns: int, size: int) -> str | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 -- any unreadable file is one to recompute
        return f"unreadable ({type(e).__name__})"
    digest = arrays.pop(CHECKSUM, None)
    if digest is None:
        return "no checksum"
    if not np.array_equal(digest, _digest(arrays)):
        return "checksum mismatch"
    return None


def checked_npz_problem(path: Path) -> str | None:
    """None if the file exists and is intact (its checksum matches), else what is wrong with it."""
    try:
        st = path.stat()
    except OSError:
        return "missing"
    return _checked(str(path), st.st_mtime_ns, st.st_size)


def load_checked_npz(path: Path) -> dict[str, np.ndarray]:
    """The arrays ``save_checked_npz`` stored, without their checksum (check it first with
    ``checked_npz_problem``)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files if k != CHECKSUM}
