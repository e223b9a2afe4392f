"""Run directories: the files of a run (config, manifest, CSV logs, params), written and read.

Creation, replacement, locking and temporary files are ``io.atomic``'s: a run is written into
a staging directory and moved into place complete; files added to an existing run
(``estimate-risk``) are staged and swapped in together. Every file is validated as it is read,
before any computation: a corrupt, truncated or foreign one is one line naming it.
"""

from __future__ import annotations

import csv
import functools
import json
import os
import platform
import subprocess
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

import riskrl
from riskrl.base.config import Experiment, dump_yaml, load_experiment
from riskrl.base.files import (
    CONFIG,
    MANIFEST,
    RISK_CSV,
    RISK_SUMMARY_CSV,
    TRAIN_CSV,
)
from riskrl.base.risk_methods import RISK_OUTPUTS
from riskrl.base.rng import seed_fingerprint
from riskrl.io.atomic import commit, staged_files
from riskrl.io.guards import RunDirError
from riskrl.worlds import METHOD_COLUMNS, METHOD_SETTINGS, RiskResult, Runs, TrainResult, World
from riskrl.worlds.training import runs_of

if TYPE_CHECKING:  # pandas is imported where used: it costs ~0.25 s of every command's start-up
    import pandas as pd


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


def write_train(run: Path, world: World, result: TrainResult, wall_seconds: float) -> None:
    """config.yaml, manifest.json, train.csv, the learned params and the world's extra tables."""
    exp = world.exp
    (run / CONFIG).write_text(dump_yaml(exp))
    manifest = new_manifest(exp, result.runs.seeds)
    manifest["phases"]["train"] = phase_record(
        result.env_steps, result.kernel_seconds, wall_seconds, result.load_seconds
    )
    _write_json(run / MANIFEST, manifest)
    result.train_table(exp.train.log_every, exp.train.episodes).to_csv(run / TRAIN_CSV, index=False)
    for name, frame in world.extra_tables(result).items():
        frame.to_csv(run / name, index=False)
    if result.online is not None:
        for name, frame in result.multiplier_tables().items():
            frame.to_csv(run / name, index=False)
    np.savez_compressed(run / world.params_file, **result.params_arrays(world.params_key))


def _keep_previous(
    run: Path, exp: Experiment, methods: list[str], summary: pd.DataFrame
) -> tuple[list[str], list[str]]:
    """Carry over earlier results of the methods not rerun, if their settings are unchanged.

    Fills ``summary`` in place; returns (methods kept, one-line notes on methods dropped).
    """
    old = read_csv(run, RISK_SUMMARY_CSV, (exp.run_key, "seed"))
    if old is None:
        return [], []
    previous = read_config(run).risk
    import pandas as pd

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
    trace, summary = res.tables(exp.risk.log_every, exp.risk.episodes, world.action_names)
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
        CONFIG: lambda p: p.write_text(dump_yaml(exp)),
    }
    if trace is not None:
        staged[RISK_CSV] = lambda p: trace.to_csv(p, index=False)
    staged[MANIFEST] = lambda p: _write_json(p, manifest)  # last: the run's record of the phase
    with staged_files(run) as staging:
        for name, write in staged.items():
            write(staging / name)
        traces_kept = {RISK_OUTPUTS[m].trace for m in kept}  # an earlier trace still describes them
        drop = [RISK_CSV] if trace is None and RISK_CSV not in traces_kept else []
        commit(run, staging, staged, remove=drop)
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


def _corrupt(path: Path, what: str) -> RunDirError:
    return RunDirError(f"{path}: {what}; corrupt or not written by riskrl (rerun the command that writes it)")


def read_manifest(run: Path) -> dict[str, Any]:
    """manifest.json, checked: a JSON object with the keys riskrl writes."""
    path = Path(run) / MANIFEST
    if not path.exists():
        raise RunDirError(f"{run}: no {MANIFEST}; the run is incomplete, rerun `riskrl train`")
    try:
        data = json.loads(path.read_text())
    except UnicodeDecodeError:
        raise _corrupt(path, "not text") from None
    except ValueError as e:
        raise _corrupt(path, f"not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise _corrupt(path, f"a JSON {type(data).__name__}, not an object")
    for key, kind in (("master_seed", int), ("seeds", list), ("phases", dict)):
        if not isinstance(data.get(key), kind):
            raise _corrupt(path, f"key {key!r} missing or not a {kind.__name__}")
    return data


@functools.lru_cache(maxsize=1)
def _load_npz(path: str, ino: int, size: int, mtime_ns: int) -> dict[str, np.ndarray]:
    """Every array of an .npz, read once per file version (estimate-risk asks for the seeds, the
    params, the diverged flags and the etas of one file: one decompression, not four)."""
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise _corrupt(Path(path), "an .npy array, not an .npz archive")
        with z:
            return {k: z[k] for k in z.files}
    except RunDirError:
        raise
    except (zipfile.BadZipFile, EOFError, ValueError, OSError, KeyError) as e:
        why = " ".join(str(e).split())[:80]
        raise _corrupt(Path(path), f"cannot be read ({type(e).__name__}: {why})") from None


def _npz(run: Path, world: World, keys: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The run's params file, every array read and checked (a truncated or foreign file is one
    line, never a zip or pickle error)."""
    path = _params_file(run, world)
    st = path.stat()
    data = {k: a.copy() for k, a in _load_npz(str(path), st.st_ino, st.st_size, st.st_mtime_ns).items()}
    for key in (world.params_key, "seed", *keys):
        if key not in data:
            raise _corrupt(path, f"no array {key!r}")
    seed = data["seed"]
    if seed.ndim != 1 or seed.dtype.kind not in "iu" or len(seed) != len(data[world.params_key]):
        raise _corrupt(path, "array 'seed' does not match the params")
    for key, a in data.items():
        if a.dtype.kind not in "biuf":
            raise _corrupt(path, f"array {key!r} has dtype {a.dtype}, not a real number type")
    return data


def check_params(run: Path, world: World) -> None:
    """The params file fits the run's config (seeds, groups, shape), before any computation."""
    data = _npz(run, world)
    seeds = np.unique(data["seed"])
    if len(seeds) == 0 or seeds.min() < 0:
        raise _corrupt(_params_file(run, world), "no runs, or negative seed indices")
    runs = runs_of(world.exp, seeds)
    params = data[world.params_key]
    if params.shape[0] != runs.n:
        raise _corrupt(_params_file(run, world), f"{params.shape[0]} runs, the config gives {runs.n}")
    if params.shape[1:] != tuple(world.param_shape()):
        raise _corrupt(
            _params_file(run, world),
            f"params of shape {params.shape[1:]}, the config's world has {tuple(world.param_shape())}",
        )
    if not np.isfinite(params).all() and not world.can_diverge:
        raise _corrupt(_params_file(run, world), "params hold NaN or infinite values")


def read_runs(run: Path, world: World) -> Runs:
    """The (eta or Delta, seed) pairs recorded in the run's params file."""
    return runs_of(world.exp, np.unique(_npz(run, world)["seed"]))


def read_final_eta(run: Path, world: World) -> np.ndarray:
    """(R,) the eta each run's final policy was trained at (the last chunk's when learned
    online, else the fixed one)."""
    return np.asarray(_npz(run, world, ("eta",))["eta"], dtype=float)


def _params_file(run: Path, world: World) -> Path:
    path = Path(run) / world.params_file
    if not path.exists():
        raise RunDirError(
            f"{run}: no {world.params_file}; the run has no trained policies, run `riskrl train`"
        )
    return path


def read_params(run: Path, world: World) -> np.ndarray:
    """The learned params (Q tables or weights) in run order."""
    return _npz(run, world)[world.params_key]


def read_policy(run: Path, world: World) -> np.ndarray:
    """Each run's policy (what the world acts on), from the saved params."""
    return world.policy_from_params(read_params(run, world))


def read_diverged(run: Path, world: World) -> np.ndarray:
    """(R,) bool: which training runs diverged, in run order."""
    z = _npz(run, world)
    return z["diverged"].astype(bool) if "diverged" in z else np.zeros(len(z["seed"]), dtype=bool)


def read_csv(run: Path, name: str, columns: tuple[str, ...] = ()) -> pd.DataFrame | None:
    """A CSV of the run (None if absent), checked: readable text, a header, ``columns`` present.
    An empty, binary or truncated file is one line naming it (RunDirError)."""
    path = Path(run) / name
    if not path.exists():
        return None
    import pandas as pd

    try:
        frame = pd.read_csv(path)
    except UnicodeDecodeError:
        raise _corrupt(path, "not text (binary data)") from None
    except pd.errors.EmptyDataError:
        raise _corrupt(path, "empty") from None
    except (pd.errors.ParserError, ValueError, OSError) as e:
        raise _corrupt(path, f"not a readable CSV ({' '.join(str(e).split())[:80]})") from None
    if "\x00" in "".join(map(str, frame.columns)):
        raise _corrupt(path, "not text (binary data)")
    if _cut_short(path):
        raise _corrupt(path, "truncated (its last line is cut short)")
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise _corrupt(path, f"no column {missing[0]!r}")
    return frame


def _cut_short(path: Path) -> bool:
    """The file does not end in a newline, or its last line has fewer fields than its header
    (riskrl's CSVs always end in a complete line)."""
    with open(path, "rb") as f:
        header = f.readline()
        f.seek(0, os.SEEK_END)
        size = f.tell()
        f.seek(max(0, size - 65536))
        tail = f.read()
    if not tail.endswith(b"\n"):
        return True
    lines = tail.rstrip(b"\r\n").rsplit(b"\n", 1)
    last = lines[-1]
    if last == header.rstrip(b"\r\n"):
        return False
    try:
        fields = lambda b: len(next(csv.reader([b.decode()])))  # noqa: E731
        return fields(last) < fields(header)
    except (UnicodeDecodeError, csv.Error, StopIteration):
        return False


def check_previous_risk(run: Path, exp: Experiment) -> None:
    """risk_summary.csv of an earlier estimate (kept for the methods not rerun) is readable:
    checked before any computation, so a corrupt one never costs the run."""
    old = read_csv(run, RISK_SUMMARY_CSV, (exp.run_key, "seed"))
    if old is not None and old.duplicated([exp.run_key, "seed"]).any():
        raise _corrupt(Path(run) / RISK_SUMMARY_CSV, f"duplicate ({exp.run_key}, seed) rows")
