"""Run directories: staged creation, CSV logs, config, manifest, and reading them back.

A run directory is built in a hidden sibling ``.NAME.partial-PID`` and renamed into place only
when complete, so an interrupted or failed run never leaves a directory that looks finished,
and an existing run is replaced only with ``force``. Files added to an existing run
(``estimate-risk``) are written to temporary names and swapped in together.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import json
import os
import platform
import re
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pandas as pd

import riskrl
from riskrl.base.config import Experiment, dump_yaml, load_experiment
from riskrl.base.errors import RiskrlError
from riskrl.base.rng import seed_fingerprint
from riskrl.envs.grid import ACTIONS
from riskrl.worlds import RiskResult, Runs, TrainResult, World, outcome_fractions


class RunDirError(RiskrlError, ValueError):
    """Missing or incomplete run directory; ``str(err)`` is a one-line message."""


CONFIG = "config.yaml"
MANIFEST = "manifest.json"
TRAIN_CSV = "train.csv"
RISK_CSV = "risk.csv"
RISK_SUMMARY_CSV = "risk_summary.csv"
MULTIPLIER_CSV = "multiplier.csv"  # constrained runs: one row per (Delta, seed, update)
MULTIPLIER_SUMMARY_CSV = "multiplier_summary.csv"  # constrained runs: one row per (Delta, seed)


MARKER = ".riskrl"  # in every directory riskrl writes: only such a directory may be replaced


def _replaceable(out: Path) -> bool:
    """An empty directory, or one riskrl wrote (marker; or manifest.json from older versions)."""
    return (out / MARKER).exists() or (out / MANIFEST).exists() or not any(out.iterdir())


@contextlib.contextmanager
def staged_dir(out: Path, force: bool) -> Iterator[Path]:
    """Yield a temporary directory that becomes ``out`` when the block succeeds.

    ``force`` replaces an existing ``out`` only if riskrl wrote it (or it is empty): a
    directory holding anything else is never deleted. The replacement is one atomic exchange of
    the two directories where the system has one (Linux ``renameat2``), so a reader sees the old
    run or the new one, never neither. Without ``force``, a directory that appeared at ``out``
    while this one was being written (another command with the same ``--out``) is never
    replaced: the finished results are kept beside it under a name the error gives. Stale
    ``.NAME.partial-PID`` directories of processes that no longer exist are removed first.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"{out}: exists and is not a directory; choose another --out")
    if out.exists() and not force:
        raise RunDirError(f"{out}: already exists; pass --force to replace it or --out DIR")
    if out.exists() and not _replaceable(out):
        raise RunDirError(
            f"{out}: exists and was not written by riskrl; refusing to replace it, choose another --out"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(out.parent)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    (tmp / MARKER).write_text(
        f"written by riskrl {riskrl.__version__}; `--force` may replace this directory\n"
    )
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _move_into_place(tmp, out, force)


def _move_into_place(tmp: Path, out: Path, force: bool) -> None:
    if force and out.is_dir() and _replaceable(out):
        if _exchange(tmp, out):  # tmp now holds the old run
            shutil.rmtree(tmp, ignore_errors=True)
            return
        trash = out.parent / f".{out.name}.old-{os.getpid()}"
        out.rename(trash)
        tmp.rename(out)
        shutil.rmtree(trash, ignore_errors=True)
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
            f"{out}: appeared while this run was being written (another command with the same "
            f"--out?); it was not replaced, and this run's results are kept in {kept}"
        ) from None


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


_STALE = re.compile(r"^\..+\.(partial|old)-(\d+)$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(parent: Path) -> list[Path]:
    """Remove ``.NAME.partial-PID`` / ``.NAME.old-PID`` directories (riskrl's, by their marker)
    left in ``parent`` by processes that no longer exist; returns what was removed."""
    removed = []
    try:
        entries = list(Path(parent).iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _STALE.match(p.name)
        if m is None or not p.is_dir() or int(m.group(2)) == os.getpid() or _alive(int(m.group(2))):
            continue
        if (p / MARKER).exists() or not any(p.iterdir()):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


LOCK = ".riskrl.lock"


@contextlib.contextmanager
def locked(run: Path, what: str) -> Iterator[None]:
    """Hold the run directory's lock while writing into it; one line (RunDirError) if another
    riskrl command holds it. The lock (``flock`` on ``.riskrl.lock``) dies with its process."""
    path = Path(run) / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another riskrl command"
            raise RunDirError(
                f"{run}: {holder} is writing to this run directory; {what} again when it has finished"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"riskrl pid {os.getpid()}".encode(), 0)
        yield
    finally:
        os.close(fd)


def _git_commit() -> str | None:
    try:
        res = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(riskrl.__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() or None if res.returncode == 0 else None


def new_manifest(exp: Experiment, seeds: np.ndarray) -> dict[str, Any]:
    """Versions, threads and the master seed; ``seeds``: the seed indices the run holds."""
    master = exp.train.seed
    return {
        "riskrl_version": riskrl.__version__,
        "git_commit": _git_commit(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "threads": numba.get_num_threads(),
        "master_seed": master,
        "seeds": [
            {"index": int(i), "spawn_key": [int(i)], "fingerprint": seed_fingerprint(master, int(i))}
            for i in seeds
        ],
        "phases": {},
    }


def phase_record(
    env_steps: int, kernel_seconds: float, wall_seconds: float, load_seconds: float = 0.0
) -> dict[str, Any]:
    """A phase of the manifest: env steps; kernel_seconds is the kernels' execution only,
    load_seconds the loading of them from the JIT cache (compiling on a first run)."""
    return {
        "env_steps": int(env_steps),
        "kernel_seconds": round(kernel_seconds, 4),
        "load_seconds": round(load_seconds, 4),
        "wall_seconds": round(wall_seconds, 4),
        "threads": numba.get_num_threads(),
    }


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2) + "\n")


def train_frame(result: TrainResult, log_every: int, episodes: int) -> pd.DataFrame:
    runs, log = result.runs, result.log
    n_blocks = log.counts.shape[1]
    episode = np.minimum((np.arange(n_blocks) + 1) * log_every, episodes)
    n_ep = log.counts.sum(axis=2)
    cols: dict[str, Any] = {
        runs.key: np.repeat(runs.group, n_blocks),
        "seed": np.repeat(runs.seed, n_blocks),
        "episode": np.tile(episode, runs.n),
    }
    if result.online is not None:  # the eta each block was trained at (blocks never straddle updates)
        update_every = int(result.online.episode[0])
        cols["eta"] = result.online.eta[:, (episode - 1) // update_every].ravel()
    for name, frac in outcome_fractions(log).items():
        cols[name] = frac.ravel()
    with np.errstate(invalid="ignore", divide="ignore"):
        cols["mean_steps"] = (log.steps / n_ep).ravel()
        cols["mean_return"] = (log.ret / n_ep).ravel()
    for a, name in enumerate(ACTIONS):
        cols[f"q_start_{name}"] = log.q_start[:, :, a].ravel()
    df = pd.DataFrame(cols)
    # A diverged run stops early: its later blocks hold no episodes (NaN, never zeros).
    empty = (n_ep == 0).ravel()
    if empty.any():
        df.loc[empty, [f"q_start_{name}" for name in ACTIONS]] = np.nan
    df["diverged"] = np.repeat(result.diverged, n_blocks)
    return df


def write_train(run: Path, world: World, result: TrainResult, wall_seconds: float) -> None:
    """config.yaml, manifest.json, train.csv, the learned params and the world's extra tables."""
    exp = world.exp
    (run / CONFIG).write_text(dump_yaml(exp))
    manifest = new_manifest(exp, result.runs.seeds)
    manifest["phases"]["train"] = phase_record(
        result.env_steps, result.kernel_seconds, wall_seconds, result.load_seconds
    )
    _write_json(run / MANIFEST, manifest)
    train_frame(result, exp.train.log_every, exp.train.episodes).to_csv(run / TRAIN_CSV, index=False)
    for name, frame in world.extra_tables(result).items():
        frame.to_csv(run / name, index=False)
    runs = result.runs
    arrays = {runs.key: runs.group, "seed": runs.seed, "diverged": result.diverged}
    if result.online is not None:
        for name, frame in multiplier_frames(result).items():
            frame.to_csv(run / name, index=False)
        arrays |= {"eta": result.online.last_eta, "snapshots": result.online.snapshots}
    np.savez_compressed(run / world.params_file, **{world.params_key: result.params}, **arrays)


def multiplier_frames(result: TrainResult) -> dict[str, pd.DataFrame]:
    """multiplier.csv (per update: the eta of the chunk, its failure fraction, the greedy
    policy's P_fail after it) and multiplier_summary.csv (per run: eta_last, the eta of the last
    chunk, which the final policy was trained at; eta_final, after the last update; eta* of the
    constrained optimum; the last snapshot's and the snapshot mixture's values)."""
    runs, on = result.runs, result.online
    n_up = len(on.episode)
    per_update = pd.DataFrame(
        {
            "delta": np.repeat(runs.group, n_up),
            "seed": np.repeat(runs.seed, n_up),
            "update": np.tile(np.arange(1, n_up + 1), runs.n),
            "episode": np.tile(on.episode, runs.n),
            "eta": on.eta.ravel(),
            "fail_frac": on.fail_frac.ravel(),
            "p_fail_greedy": on.p_fail.ravel(),
        }
    )
    eta_star = np.repeat(on.eta_star, len(runs.seeds))
    j_star = np.repeat(on.j_star, len(runs.seeds))
    summary = pd.DataFrame(
        {
            "delta": runs.group,
            "seed": runs.seed,
            "eta_last": on.last_eta,
            "eta_final": on.final_eta,
            "eta_star": eta_star,
            "j_star": j_star,
            "snapshots": on.snapshots.shape[1],
            **on.mixture,
            "diverged": result.diverged,
        }
    )
    for which in ("last", "mixture"):
        if f"p_fail_{which}" in summary:
            summary[f"feasible_{which}"] = summary[f"p_fail_{which}"] <= summary["delta"]
    return {MULTIPLIER_CSV: per_update, MULTIPLIER_SUMMARY_CSV: summary}


# The risk_summary.csv columns of each method, and the risk.* settings its results depend on.
METHOD_COLUMNS = {
    "td": ("p_fail_td",),
    "mc": ("p_fail_mc", "p_fail_mc_low", "p_fail_mc_high", "p_timeout_mc", "mc_episodes",
           "travel_return_mc", "steps_mc"),
    "exact": ("p_fail_exact", "p_timeout_exact", "p_fail_exact_uncapped"),
}  # fmt: skip
METHOD_SETTINGS = {
    "td": ("episodes", "max_steps", "timeout", "log_every", "schedule"),
    "mc": ("mc_episodes", "max_steps"),
    "exact": ("max_steps",),
}


def risk_frames(exp: Experiment, res: RiskResult) -> tuple[pd.DataFrame | None, pd.DataFrame]:
    runs = res.runs
    trace = None
    if res.td_trace is not None:
        n_blocks = res.td_trace.shape[1]
        episode = np.minimum((np.arange(n_blocks) + 1) * exp.risk.log_every, exp.risk.episodes)
        trace = pd.DataFrame(
            {
                runs.key: np.repeat(runs.group, n_blocks),
                "seed": np.repeat(runs.seed, n_blocks),
                "episode": np.tile(episode, runs.n),
                "p_fail_td": res.td_trace.ravel(),
            }
        )
    blank = np.full(runs.n, np.nan)
    summary: dict[str, Any] = {
        runs.key: runs.group,
        "seed": runs.seed,
        "start_action": np.asarray(ACTIONS)[res.start_action],
        "p_fail_td": res.p_fail_td if res.p_fail_td is not None else blank,
    }
    mc = res.mc_table() if res.mc is not None else {}
    for c in METHOD_COLUMNS["mc"]:
        summary[c] = mc.get(c, blank)
    exact = res.exact or {}
    for c in METHOD_COLUMNS["exact"]:
        summary[c] = exact.get(c, blank)
    df = pd.DataFrame(summary)
    if res.diverged is not None:  # worlds whose learner can diverge: the training run diverged
        df["diverged"] = np.asarray(res.diverged, dtype=bool)
        if trace is not None:
            trace["diverged"] = np.repeat(np.asarray(res.diverged, dtype=bool), n_blocks)
    if "mc_episodes" in mc:
        df["mc_episodes"] = df["mc_episodes"].astype("Int64")
    return trace, df


def _keep_previous(
    run: Path, exp: Experiment, methods: list[str], summary: pd.DataFrame
) -> tuple[list[str], list[str]]:
    """Carry over earlier results of the methods not rerun, if their settings are unchanged.

    Fills ``summary`` in place; returns (methods kept, one-line notes on methods dropped).
    """
    old = read_csv(run, RISK_SUMMARY_CSV)
    if old is None:
        return [], []
    previous = read_config(run).risk
    old = old.set_index([exp.run_key, "seed"])
    key = pd.MultiIndex.from_arrays([summary[exp.run_key], summary["seed"]])
    kept, notes = [], []
    for method, cols in METHOD_COLUMNS.items():
        if method in methods or cols[0] not in old or old[cols[0]].isna().all():
            continue
        changed = [k for k in METHOD_SETTINGS[method] if getattr(previous, k) != getattr(exp.risk, k)]
        if changed:
            notes.append(
                f"earlier {method} results dropped: risk.{changed[0]} changed; rerun --method {method}"
            )
            continue
        for c in cols:
            summary[c] = old[c].reindex(key).to_numpy()
        kept.append(method)
    return kept, notes


def write_risk(run: Path, world: World, res: RiskResult, wall_seconds: float) -> list[str]:
    """risk.csv, risk_summary.csv, and the risk phase of config.yaml / manifest.json, together.

    Results of methods not rerun now are kept from the previous estimate when the settings they
    depend on did not change (else dropped, with a note). Returns those notes.
    """
    exp = world.exp
    if world.can_diverge and res.diverged is None:
        res.diverged = read_diverged(run, world)
    trace, summary = risk_frames(exp, res)
    if exp.constraint is not None:  # the eta each policy was trained at in its last chunk
        summary.insert(2, "eta", read_final_eta(run, world))
    kept, notes = _keep_previous(run, exp, res.methods, summary)
    manifest = read_manifest(run)
    manifest["phases"]["risk"] = phase_record(
        res.env_steps, res.kernel_seconds, wall_seconds, res.load_seconds
    )
    manifest["phases"]["risk"]["methods"] = res.methods
    if kept:
        manifest["phases"]["risk"]["kept_from_previous"] = kept
    staged: dict[str, Any] = {
        RISK_SUMMARY_CSV: lambda p: summary.to_csv(p, index=False),
        MANIFEST: lambda p: _write_json(p, manifest),
        CONFIG: lambda p: p.write_text(dump_yaml(exp)),
    }
    if trace is not None:
        staged[RISK_CSV] = lambda p: trace.to_csv(p, index=False)
    tmp_paths = {}
    try:
        for name, write in staged.items():
            tmp = run / f".{name}.tmp-{os.getpid()}"
            write(tmp)
            tmp_paths[name] = tmp
    except BaseException:
        for tmp in tmp_paths.values():
            tmp.unlink(missing_ok=True)
        raise
    for name, tmp in tmp_paths.items():
        os.replace(tmp, run / name)
    if trace is None and "td" not in kept:
        (run / RISK_CSV).unlink(missing_ok=True)
    return notes


def write_tables(run: Path, exp: Experiment, tables: dict[str, pd.DataFrame]) -> None:
    """config.yaml and the given CSV tables (file name -> frame) into a (staged) directory."""
    (Path(run) / CONFIG).write_text(dump_yaml(exp))
    for name, frame in tables.items():
        frame.to_csv(Path(run) / name, index=False)


# --------------------------------------------------------------------------------------------
# Reading


def check_run_dir(run: Path) -> Path:
    """A directory written by ``riskrl train`` (config.yaml and manifest.json), else RunDirError."""
    run = Path(run)
    if not run.exists():
        raise RunDirError(f"{run}: no such run directory")
    if not run.is_dir():
        raise RunDirError(f"{run}: not a directory")
    for name in (CONFIG, MANIFEST):
        if not (run / name).exists():
            raise RunDirError(f"{run}: not a run directory (no {name}); make one with `riskrl train`")
    return run


def read_config(run: Path, overrides: list[str] | None = None) -> Experiment:
    """The run's config.yaml, overridden (``--set``) and validated like an experiment file."""
    return load_experiment(check_run_dir(run) / CONFIG, overrides)


def read_manifest(run: Path) -> dict[str, Any]:
    path = Path(run) / MANIFEST
    if not path.exists():
        raise RunDirError(f"{run}: no {MANIFEST}; the run is incomplete, rerun `riskrl train`")
    return json.loads(path.read_text())


def read_runs(run: Path, world: World) -> Runs:
    """The (eta or Delta, seed) pairs recorded in the run's params file."""
    with np.load(_params_file(run, world)) as z:
        return world.runs(np.unique(z["seed"]))


def read_final_eta(run: Path, world: World) -> np.ndarray:
    """(R,) the eta each run's final policy was trained at (the last chunk's when learned
    online, else the fixed one)."""
    with np.load(_params_file(run, world)) as z:
        return np.asarray(z["eta"], dtype=float)


def _params_file(run: Path, world: World) -> Path:
    path = Path(run) / world.params_file
    if not path.exists():
        raise RunDirError(
            f"{run}: no {world.params_file}; the run has no trained policies, run `riskrl train`"
        )
    return path


def read_params(run: Path, world: World) -> np.ndarray:
    """The learned params (Q tables or weights) in run order."""
    with np.load(_params_file(run, world)) as z:
        return z[world.params_key]


def read_policy(run: Path, world: World) -> np.ndarray:
    """Each run's policy (what the world acts on), from the saved params."""
    return world.policy_from_params(read_params(run, world))


def read_diverged(run: Path, world: World) -> np.ndarray:
    """(R,) bool: which training runs diverged, in run order."""
    with np.load(_params_file(run, world)) as z:
        return z["diverged"].astype(bool) if "diverged" in z else np.zeros(len(z["seed"]), dtype=bool)


def read_csv(run: Path, name: str) -> pd.DataFrame | None:
    path = Path(run) / name
    return pd.read_csv(path) if path.exists() else None
