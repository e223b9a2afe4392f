"""Directories riskrl writes: ownership, staged creation, one writer at a time, no stranded temps.

The rules (README, "Reliability"), each backed by a test in ``tests/faults/``:

- **Ownership.** Every directory riskrl writes holds a marker ``.riskrl`` listing every file it
  wrote there with the SHA-256 of what it wrote (``record``). ``--force`` replaces a directory
  only if each of its entries is listed, unchanged (``foreign_entries``): a file the user added,
  or a riskrl file the user edited since, is refused by name. Nothing is ever deleted that is not
  so listed: the old run is removed file by file (``remove_owned``).
- **Staged creation.** A new directory is built in a hidden sibling ``.NAME.partial-PID`` and
  moved into place only when complete (Linux ``renameat2`` exchange for a replacement), so an
  interrupted command leaves nothing that looks finished.
- **One writer.** Every command that writes into an existing run or sweep directory holds an
  exclusive ``flock`` on its ``.riskrl.lock`` (``locked``) from before it reads the directory
  until it has written; readers hold a shared one. A second writer is refused in one line.
- **Nothing stranded.** Temporary files live in one staging directory per command
  (``.riskrl-tmp-PID`` inside the directory, ``staged_files``), removed on every exit path;
  those of dead processes are removed by the next command (``remove_stale``). Signals are held
  off while finished files are swapped in (``critical``).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import fnmatch
import functools
import hashlib
import json
import os
import re
import shutil
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import riskrl
from riskrl.io.guards import RunDirError, check_out_path, critical

MARKER = ".riskrl"  # JSON {"written_by": ..., "files": [relative paths riskrl wrote]}
LOCK = ".riskrl.lock"
_ALWAYS_OURS = {MARKER, LOCK}
_STAGING = ".riskrl-tmp-"  # + PID: a command's temporary files inside a directory
_STALE = re.compile(r"^\..+\.(partial|old)-(\d+)$")
_STALE_TEMP = re.compile(r"^" + re.escape(_STAGING) + r"(\d+)$")
# Temporary files of older versions (``.risk.csv.tmp-PID``, ``.KEY.tmp-PID.npz``) and of the marker.
# Only names riskrl writes: its marker, its tables and files (``write_file``, older versions'
# ``.risk.csv.tmp-PID``), a sweep's task results (``.KEY.tmp-PID.npz``) and a benchmark's
# (``.KEY.json.tmp-PID``, ``write_file`` in its tasks/).
_STALE_FILE = re.compile(
    r"^\.(riskrl|config\.yaml|manifest\.json|[a-z_]+\.(csv|md|npz|json|yaml)|[0-9a-f]{16}(\.json)?)"
    r"\.tmp-(?P<pid>\d+)(\.npz)?$"
)
# The entries of riskrl's own bookkeeping in a directory: marker, lock, staging, their temps.
_BOOKKEEPING = re.compile(r"^(\.riskrl|\.riskrl\.lock|\.riskrl-tmp-\d+(/.*)?|\.riskrl\.tmp-\d+)$")

# Directories written before markers listed their files (a marker with plain text): the names
# riskrl writes there. Anything else in such a directory is foreign.
_LEGACY = re.compile(
    r"^(config\.yaml|manifest\.json|train\.csv|risk\.csv|risk_summary\.csv|multiplier\.csv"
    r"|multiplier_summary\.csv|policy\.csv|q\.npz|weights\.npz|summary\.(md|csv)|\.sweep-task"
    r"|figures/[^/]+\.(png|svg|pdf)|figures/"
    r"|optimal\.csv|optimal_policy\.csv|breakpoints\.csv|constrained\.csv|constrained_policy\.csv"
    r"|reference\.csv|eta_step\.png|exact_frontier\.png|frontier\.(csv|png)|tune\.(csv|png)"
    r"|certificate\.json|evaluation\.csv|benchmark\.(csv|md)|regret_(violation|steps)\.png"
    r"|sweep\.yaml|sweep\.csv|cells\.csv|sweep_status\.csv|tasks/|tasks/[0-9a-f]{16}\.npz|cells/)$"
)


# --------------------------------------------------------------------------------------------
# Ownership


def _entries(d: Path, top: Path | None = None) -> Iterator[tuple[str, Path]]:
    """(relative path, path) of every file, link and empty directory below ``d`` (an empty
    directory's path ends in a slash); a subdirectory with a marker of its own is one entry
    ``NAME/`` (its ownership is its own marker's). Links are never followed."""
    top = d if top is None else top
    for p in sorted(d.iterdir()):
        rel = p.relative_to(top).as_posix()
        if p.is_dir() and not p.is_symlink():
            if (p / MARKER).is_file() and p != top:
                yield rel + "/", p
                continue
            inner = list(_entries(p, top))
            yield from inner
            if not inner:
                yield rel + "/", p
        else:
            yield rel, p


def digest(p: Path) -> str:
    """What riskrl wrote at ``p``: the SHA-256 of a file's bytes, a link's target."""
    if p.is_symlink():
        return "link:" + os.readlink(p)
    st = p.stat()
    return _file_digest(str(p), st.st_ino, st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=1024)
def _file_digest(path: str, ino: int, size: int, mtime_ns: int) -> str:
    """Once per file version and process: ``--force`` checks the old run, re-checks it before
    the exchange and removes it file by file, each time by its digests."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_marker(d: Path) -> dict[str, str | None] | None:
    """The entries riskrl recorded in ``d`` -> the digest of what it wrote (None: any content,
    a directory or a pattern); None without a marker. A marker of an older version (plain text)
    lists nothing: its directory's riskrl files are recognised by name."""
    path = Path(d) / MARKER
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError, OSError):
        return {}  # an older marker (plain text): the legacy names apply
    files = data.get("files") if isinstance(data, dict) else None
    if isinstance(files, list) and all(isinstance(f, str) for f in files):
        return dict.fromkeys(files)  # a list without digests
    if isinstance(files, dict) and all(isinstance(v, str | None) for v in files.values()):
        return files
    return {}


def _owned(d: Path, listed: dict[str, str | None], rel: str) -> bool:
    """``rel`` (not below a nested riskrl directory) is riskrl's in ``d``, as riskrl wrote it."""
    if _BOOKKEEPING.match(rel):
        return True
    if rel in listed:
        want = listed[rel]
        return want is None or rel.endswith("/") or want == digest(d / rel)
    if any(fnmatch.fnmatchcase(rel, pat) for pat in listed if "*" in pat or "?" in pat):
        return True  # e.g. a sweep's tasks/*.npz
    return not listed and bool(_LEGACY.match(rel))  # a marker of an older version: by name


def foreign_entries(d: Path) -> list[str]:
    """Entries of ``d`` that riskrl did not write, or that changed since (empty list: every
    entry is riskrl's). A subdirectory with its own marker (a tune's policy/, a sweep's cells)
    is checked by it."""
    d = Path(d)
    listed = read_marker(d)
    if listed is None:
        return sorted(
            p.name + ("/" if p.is_dir() else "") for p in d.iterdir() if not _BOOKKEEPING.match(p.name)
        )
    out = []
    for rel, p in _entries(d):
        if rel.endswith("/") and (p / MARKER).is_file():  # judged by its own marker, always
            out += [f"{rel}{f}" for f in foreign_entries(p)]
        elif not _owned(d, listed, rel):
            out.append(rel)
    return sorted(out)


def _is_staging(d: Path) -> bool:
    try:
        return json.loads((Path(d) / MARKER).read_text()).get("staging") is True
    except (OSError, ValueError, UnicodeDecodeError, AttributeError):
        return False


def is_ours(d: Path) -> bool:
    """``d`` is a directory riskrl wrote and holds nothing else."""
    return Path(d).is_dir() and read_marker(d) is not None and not foreign_entries(d)


def _write_marker(d: Path, files: dict[str, str | None], staging: bool = False) -> None:
    """``staging``: ``d`` is a staging directory being written (removed whole if its process dies)."""
    kept = {k: files[k] for k in sorted(files) if k not in _ALWAYS_OURS}
    data = {"written_by": f"riskrl {riskrl.__version__}", "files": kept}
    if staging:
        data["staging"] = True
    text = json.dumps(data, indent=1)
    tmp = Path(d) / f".{MARKER}.tmp-{os.getpid()}"
    try:
        tmp.write_text(text + "\n")
        os.replace(tmp, Path(d) / MARKER)
    finally:
        tmp.unlink(missing_ok=True)


def _digests(root: Path, names: Iterable[str]) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for n in names:
        p = Path(root) / n
        patterned = "*" in n or "?" in n
        out[n] = None if patterned or n.endswith("/") or not (p.is_file() or p.is_symlink()) else digest(p)
    return out


def record(d: Path, names: Iterable[str], src: Path | None = None) -> None:
    """Add ``names`` (paths relative to ``d``; a directory with a trailing slash, or a pattern
    such as ``tasks/*.npz``) to what riskrl wrote in ``d``, with the digest of each file as it
    is now in ``d`` (or in ``src``, where it is staged)."""
    _write_marker(d, (read_marker(d) or {}) | _digests(src or d, names))


def record_all(d: Path) -> None:
    """Record every entry now below ``d`` as riskrl's (``d`` is a staging directory riskrl made)."""
    _write_marker(d, _digests(d, (rel for rel, _ in _entries(d))))


def remove_owned(d: Path, keep_dir: bool = False) -> list[str]:
    """Delete what riskrl recorded in ``d`` (and the directories that leaves empty), never
    anything else; returns the foreign entries left. ``d`` itself is removed if nothing is left,
    unless ``keep_dir`` (its marker and lock stay: the caller holds the lock)."""
    d = Path(d)
    foreign = foreign_entries(d)
    if read_marker(d) is None:
        if not foreign:  # an empty directory (perhaps with riskrl's lock file)
            for p in d.iterdir():
                if p.is_file():
                    p.unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                d.rmdir()
        return foreign
    keep = set(foreign)
    for rel, p in _entries(d):
        if rel in keep or any(f.startswith(rel) for f in foreign if rel.endswith("/")):
            if rel.endswith("/") and (p / MARKER).is_file():
                remove_owned(p)  # a nested riskrl directory with foreign files: ours go
            continue
        if rel.endswith("/"):
            if (p / MARKER).is_file():
                remove_owned(p)
            else:
                with contextlib.suppress(OSError):
                    p.rmdir()
        else:
            p.unlink(missing_ok=True)
    for root, dirs, _ in os.walk(d, topdown=False):  # directories the deletions emptied
        for name in dirs:
            p = Path(root) / name
            if p.relative_to(d).as_posix() + "/" not in keep:
                with contextlib.suppress(OSError):
                    p.rmdir()
    if not foreign and not keep_dir:
        for name in _ALWAYS_OURS:
            (d / name).unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            d.rmdir()
    return foreign


def _foreign_line(d: Path, foreign: list[str]) -> str:
    shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
    return f"{d}: holds entries riskrl did not write, or that were edited since ({shown})"


# --------------------------------------------------------------------------------------------
# Locks


class _Lock:
    def __init__(self, fd: int | None):
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def _acquire(d: Path, what: str, shared: bool = False) -> _Lock:
    """The lock of directory ``d``; RunDirError if another riskrl command holds it. A shared
    lock of a directory that cannot hold a lock file (read-only) is no lock: nobody writes there."""
    path = Path(d) / LOCK
    for _ in range(10):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            if shared and e.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
                try:
                    fd = os.open(path, os.O_RDONLY)
                except OSError:
                    return _Lock(None)
            elif e.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
                raise RunDirError(f"{d}: not writable ({e.strerror}); nothing was changed") from None
            else:
                raise
        try:
            fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another riskrl command"
            os.close(fd)
            raise RunDirError(
                f"{d}: {holder} is writing to this directory; {what} again when it has finished"
            ) from None
        # The directory may have been replaced between open and flock: then this is the lock of
        # the old one. Retry on the new one.
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            if not shared:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"riskrl pid {os.getpid()}".encode(), 0)
            return _Lock(fd)
        os.close(fd)
    raise RunDirError(f"{d}: replaced repeatedly while {what} tried to lock it")


@contextlib.contextmanager
def locked(d: Path, what: str, shared: bool = False) -> Iterator[None]:
    """Hold ``d``'s lock (exclusive for writers, ``shared`` for readers) for the block; one line
    (RunDirError) if another riskrl command holds it. The ``flock`` dies with its process.
    A writer first removes the stale temporary files of dead processes in ``d``."""
    lock = _acquire(d, what, shared)
    try:
        if not shared:
            remove_stale(d)
        yield
    finally:
        lock.release()


# --------------------------------------------------------------------------------------------
# Stale temporaries


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(parent: Path, ours: bool | None = None) -> list[Path]:
    """Remove what dead riskrl processes left in ``parent``: ``.NAME.partial-PID`` /
    ``.NAME.old-PID`` directories (only riskrl's files in them) and, where ``parent`` is riskrl's
    (its marker; ``ours``: the caller knows, e.g. a sweep's tasks/), ``.riskrl-tmp-PID`` staging
    directories and temporary files of riskrl's names; returns what was removed."""
    removed = []
    try:
        entries = list(Path(parent).iterdir())
    except OSError:
        return removed
    ours = (Path(parent) / MARKER).is_file() if ours is None else ours
    for p in entries:
        if ours and p.is_file() and not p.is_symlink():
            m = _STALE_FILE.match(p.name)
            pid = int(m.group("pid")) if m is not None else 0
            if m is not None and pid != os.getpid() and not _alive(pid):
                p.unlink(missing_ok=True)
                removed.append(p)
            continue
        m = _STALE.match(p.name) or (_STALE_TEMP.match(p.name) if ours else None)
        if m is None or not p.is_dir() or p.is_symlink():
            continue
        pid = int(m.group(m.lastindex))
        if pid == os.getpid() or _alive(pid):
            continue
        try:
            if _STALE_TEMP.match(p.name) or _is_staging(p):
                shutil.rmtree(p)  # riskrl's own staging directory: only riskrl's temporaries
            elif (p / MARKER).exists():
                if remove_owned(p):
                    continue  # foreign files in it: kept
            elif not any(p.iterdir()):
                p.rmdir()
            else:
                continue
        except OSError:
            continue
        removed.append(p)
    return removed


@contextlib.contextmanager
def staged_files(d: Path) -> Iterator[Path]:
    """A staging directory for new files of ``d`` (hold ``d``'s lock): write them into the
    yielded directory; ``commit(d, staging, names)`` moves them into place. The staging
    directory is removed on every exit path."""
    staging = Path(d) / f"{_STAGING}{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def foreign_among(d: Path, names: Iterable[str]) -> list[str]:
    """Those of ``names`` (relative paths) that exist in ``d`` and riskrl did not write there."""
    d = Path(d)
    present = [n for n in names if (d / n).exists() or (d / n).is_symlink()]
    listed = read_marker(d)
    if not present or listed is None:
        return present  # nothing in a directory without a marker is riskrl's
    out = []
    for n in present:  # only the named files are checked, not the whole directory
        head, _, rest = n.partition("/")
        if rest and (d / head / MARKER).is_file():  # judged by its own marker
            out += [n for _ in foreign_among(d / head, [rest])]
        elif not _owned(d, listed, n):
            out.append(n)
    return out


def commit(d: Path, staging: Path, names: Iterable[str], remove: Iterable[str] = ()) -> None:
    """Move the staged files ``names`` into ``d`` and delete ``remove`` (riskrl's), recorded in
    the marker, with interrupts held off. A name that exists in ``d`` but is not riskrl's is
    never overwritten (RunDirError)."""
    names, remove = list(names), list(remove)
    clash = foreign_among(d, names)
    if clash:
        raise RunDirError(
            f"{d}: {clash[0]} exists and is not as riskrl wrote it (added or edited since); not overwritten"
        )
    with critical():
        record(d, names, src=staging)
        for name in names:
            (Path(d) / name).parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging / name, Path(d) / name)
        for name in remove:  # only riskrl's, as riskrl wrote it
            if (Path(d) / name).exists() and not foreign_among(d, [name]):
                (Path(d) / name).unlink(missing_ok=True)


def write_file(path: Path, write) -> None:
    """``write(tmp)`` then an atomic rename to ``path``; the temporary file is removed on every
    exit path (a full disk, an interrupt)."""
    tmp = Path(path).with_name(f".{Path(path).name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


# --------------------------------------------------------------------------------------------
# Staged creation and replacement


@contextlib.contextmanager
def staged_dir(out: Path, force: bool, what: str = "rerun") -> Iterator[Path]:
    """Yield a temporary directory that becomes ``out`` when the block succeeds.

    Checked before the block runs (so before any computation): the path (``check_out_path``);
    without ``force`` an existing ``out`` is refused; with ``force`` it is replaced only if riskrl
    wrote every entry of it, and its lock is held for the whole block (no other riskrl command
    writes into it meanwhile). The replacement is one atomic exchange where the system has one
    (Linux ``renameat2``): a reader sees the old run or the new one, never neither; the old one
    is then removed file by file. A directory that appeared at ``out`` meanwhile (another
    command with the same ``--out``) is never replaced: the results are kept beside it under a
    name the error gives. Stale staging directories of dead processes are removed first.
    """
    out = check_out_path(out)
    if out.exists() and not force:
        raise RunDirError(f"{out}: already exists; pass --force to replace it or --out DIR")
    lock = None
    if out.exists():
        if read_marker(out) is None and any(out.iterdir()):
            raise RunDirError(
                f"{out}: exists and was not written by riskrl (no {MARKER} marker); refusing to "
                "replace it, choose another --out"
            )
        lock = _acquire(out, f"{what} with --force")
        remove_stale(out)
        foreign = foreign_entries(out)
        if foreign:
            lock.release()
            raise RunDirError(_foreign_line(out, foreign) + "; refusing to replace it, choose another --out")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        remove_stale(out.parent)
        tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
        if tmp.exists():  # this process's own leftover (an earlier command in the same process)
            shutil.rmtree(tmp) if _is_staging(tmp) else remove_owned(tmp)
        tmp.mkdir()
        try:
            _write_marker(tmp, {}, staging=True)
            yield tmp
            record_all(tmp)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)  # our own staging directory
            raise
        with critical():
            _move_into_place(tmp, out, replace=lock is not None)
    finally:
        if lock is not None:
            lock.release()


def _move_into_place(tmp: Path, out: Path, replace: bool) -> None:
    """``replace``: ``out`` existed, with ``force``, and its lock is held by this command."""
    if replace and out.is_dir():
        foreign = foreign_entries(out)  # files added while this command ran: keep everything
        if not foreign:
            if _exchange(tmp, out):  # tmp now holds the old run
                _discard_old(tmp, out)
                return
            trash = out.parent / f".{out.name}.old-{os.getpid()}"
            out.rename(trash)
            tmp.rename(out)
            _discard_old(trash, out)
            return
    try:
        if out.exists() and any(out.iterdir()):
            raise FileExistsError(out)
        os.rename(tmp, out)  # fails if a non-empty directory appeared at out meanwhile
    except OSError as e:
        if e.errno not in (errno.EEXIST, errno.ENOTEMPTY) and not isinstance(e, FileExistsError):
            raise
        kept = out.parent / f"{out.name}.kept-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
        os.rename(tmp, kept)
        raise RunDirError(
            f"{out}: appeared or changed while this command was writing (another command with the "
            f"same --out, or files added to it?); it was not replaced, and the new results are kept in {kept}"
        ) from None


def _discard_old(old: Path, out: Path) -> None:
    left = remove_owned(old)
    if left:  # a file appeared in the old run at the last moment: keep it in plain sight
        kept = out.parent / f"{out.name}.old-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
        os.rename(old, kept)


_RENAME_EXCHANGE = 2  # linux/fs.h


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    rc = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE)
    return rc == 0
