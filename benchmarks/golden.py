"""`make golden`: run a fixed set of commands and hash every output, so a redesign can prove that
it changed nothing.

Runs, through the installed ``riskrl`` console script, at 1 Numba thread and at all threads:
quick and paper grid ``run`` + ``report``, a small continuous ``run`` + ``report``, ``solve`` of
both worlds, ``frontier``, and ``tune-eta`` with and without ``--mixture``; and with eta learned
online (``constraint:``): the paper grid by dual ascent and a small continuous run by PID
(``run`` + ``report``), and ``frontier --delta``. Every CSV, YAML, JSON,
Markdown and PNG file is hashed by its bytes; NPZ files by their arrays (the zip container
stores write times); manifest.json and certificate.json without the fields that record
timings, versions and threads. Both thread counts must give the same hashes (riskrl is
bit-reproducible across thread counts), and the set is compared with ``benchmarks/golden.txt``.

    python -m benchmarks.golden            # run, compare with benchmarks/golden.txt
    python -m benchmarks.golden --update   # run, write benchmarks/golden.txt
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "benchmarks" / "golden.txt"
WORK = ROOT / "results" / ".golden"

# Fields that record when, where and how fast, not what: left out of the hashes.
VOLATILE = {
    "riskrl_version",
    "git_commit",
    "python",
    "numpy",
    "numba",
    "threads",
    "kernel_seconds",
    "wall_seconds",
    "load_seconds",
    "seconds",
}

SMALL_CONTINUOUS = [
    "train.episodes=4000",
    "train.seeds=2",
    "risk.episodes=4000",
    "risk.mc_episodes=4000",
]


ONLINE_CONTINUOUS = [
    "rewards.eta=null",
    "constraint.delta=[0.3, 0.5]",
    "constraint.method=pid",
    "constraint.update_every=500",
    "constraint.eval_episodes=200",
]


def commands(out: Path) -> list[list[str]]:
    """The fixed command set (output directories under ``out``)."""
    qg, pg, qc = (
        "experiments/quick-grid.yaml",
        "experiments/paper-grid.yaml",
        "experiments/quick-continuous.yaml",
    )
    sc = [a for kv in SMALL_CONTINUOUS for a in ("--set", kv)]
    return [
        ["run", qg, "--out", f"{out}/quick-grid"],
        ["report", f"{out}/quick-grid"],
        ["run", pg, "--out", f"{out}/paper-grid"],
        ["report", f"{out}/paper-grid"],
        ["run", qc, "--out", f"{out}/quick-continuous", *sc],
        ["report", f"{out}/quick-continuous"],
        ["solve", pg, "--delta", "0.34", "0.4", "0.46", "--out", f"{out}/solve-grid"],
        ["solve", qc, "--resolution", "24", "--set", "risk.mc_episodes=4000", "--out", f"{out}/solve-cont"],
        ["frontier", qg, "--eta", "0:60:7", "--out", f"{out}/frontier-grid"],
        ["tune-eta", qg, "--delta", "0.40", "--out", f"{out}/tune"],
        ["tune-eta", qg, "--delta", "0.40", "--mixture", "--out", f"{out}/tune-mixture"],
        ["run", "experiments/paper-grid-dual.yaml", "--out", f"{out}/paper-grid-dual"],
        ["report", f"{out}/paper-grid-dual"],
        [
            "run",
            qc,
            "--out",
            f"{out}/continuous-pid",
            *sc,
            *[a for kv in ONLINE_CONTINUOUS for a in ("--set", kv)],
        ],
        ["report", f"{out}/continuous-pid"],
        [
            "frontier",
            qg,
            "--delta",
            "0.35,0.5",
            "--set",
            "constraint.method=pid",
            "--out",
            f"{out}/frontier-delta",
        ],
    ]


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def file_hash(path: Path) -> str:
    h = hashlib.sha256()
    if path.suffix == ".npz":
        with np.load(path) as z:
            for name in sorted(z.files):
                a = z[name]
                h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
                h.update(np.ascontiguousarray(a).tobytes())
    elif path.suffix == ".json":
        h.update(json.dumps(_strip(json.loads(path.read_text())), sort_keys=True).encode())
    elif path.suffix == ".md":  # summary.md names its run directory: hash it checkout-independent
        h.update(path.read_bytes().replace(str(WORK).encode(), b"<golden>"))
    else:
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


HASHED = {".csv", ".npz", ".yaml", ".json", ".md", ".png", ".svg"}


def hash_tree(out: Path) -> dict[str, str]:
    return {
        str(p.relative_to(out)): file_hash(p)
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.suffix in HASHED
    }


def run_all(threads: int | None, riskrl: str) -> tuple[dict[str, str], float]:
    out = WORK  # the same path for both passes: summary.md names its run directory
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    env = dict(os.environ)
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    t0 = time.perf_counter()
    for cmd in commands(out):
        label = " ".join(cmd)
        res = subprocess.run([riskrl, *cmd], cwd=ROOT, env=env, capture_output=True, text=True)
        if res.returncode not in (0,):
            sys.exit(f"golden: `riskrl {label}` exited {res.returncode}:\n{res.stderr}")
    return hash_tree(out), time.perf_counter() - t0


ENVIRONMENT = REFERENCE.with_name("golden-env.txt")  # the packages golden.txt was recorded with
PACKAGES = ("numpy", "numba", "llvmlite", "scipy", "pandas", "matplotlib", "pyyaml", "pydantic")


def environment() -> str:
    from importlib.metadata import PackageNotFoundError, version

    lines = [f"python {platform.python_version()}", f"machine {platform.machine()}"]
    for name in PACKAGES:
        try:
            lines.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            lines.append(f"{name} absent")
    return "\n".join(lines) + "\n"


def _environment_note() -> str | None:
    """What differs between the recorded environment and this one (floats of the exact solvers
    and PNG bytes change with scipy / matplotlib versions), or None."""
    if not ENVIRONMENT.exists():
        return None
    old = set(ENVIRONMENT.read_text().splitlines())
    new = environment().splitlines()
    changed = [line for line in new if line not in old]
    return ", ".join(changed) if changed else None


def combined(hashes: dict[str, str]) -> str:
    return hashlib.sha256("".join(f"{k} {v}\n" for k, v in hashes.items()).encode()).hexdigest()[:16]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--update", action="store_true", help="write benchmarks/golden.txt")
    ap.add_argument("--riskrl", default=str(Path(sys.executable).parent / "riskrl"))
    args = ap.parse_args()
    runs = {}
    for threads in (1, None):
        hashes, secs = run_all(threads, args.riskrl)
        runs[threads] = hashes
        print(
            f"golden: threads {threads or 'all'}: {len(hashes)} files, set {combined(hashes)} ({secs:.0f} s)"
        )
    if runs[1] != runs[None]:
        diff = sorted(k for k in runs[1].keys() | runs[None].keys() if runs[1].get(k) != runs[None].get(k))
        print("golden: 1 thread and all threads differ in: " + ", ".join(diff))
        return 1
    hashes = runs[1]
    text = "".join(f"{v}  {k}\n" for k, v in hashes.items())
    if args.update:
        REFERENCE.write_text(text)
        ENVIRONMENT.write_text(environment())
        print(f"golden: wrote {REFERENCE.relative_to(ROOT)} (set {combined(hashes)}) and {ENVIRONMENT.name}")
        return 0
    if not REFERENCE.exists():
        print(f"golden: no {REFERENCE.relative_to(ROOT)} to compare with; run with --update")
        return 1
    ref = {}
    for line in REFERENCE.read_text().splitlines():
        v, _, k = line.partition("  ")
        ref[k] = v
    if ref == hashes:
        print(f"golden: identical to {REFERENCE.relative_to(ROOT)} (set {combined(hashes)})")
        return 0
    diff = sorted(k for k in ref.keys() | hashes.keys() if ref.get(k) != hashes.get(k))
    print(f"golden: {len(diff)} files differ from {REFERENCE.relative_to(ROOT)}:")
    for k in diff:
        print(f"  {k}: {ref.get(k, 'absent')} -> {hashes.get(k, 'absent')}")
    note = _environment_note()
    if note:
        print(
            f"golden: the packages differ from {ENVIRONMENT.name} ({note}): compare the commit you "
            "started from on this machine before blaming the change"
        )
    return 1


if __name__ == "__main__":
    sys.exit(main())
