"""`make golden`: run a fixed set of commands and check every output, so a redesign can prove that
it changed nothing.

Runs, through the installed ``riskrl`` console script, at 1 Numba thread and at all threads:
quick and paper grid ``run`` + ``report``, a small continuous ``run`` + ``report``, ``solve`` of
both worlds, ``frontier``, and ``tune-eta`` with and without ``--mixture``; and with eta learned
online (``constraint:``): the paper grid by dual ascent and a small continuous run by PID
(``run`` + ``report``), and ``frontier --delta``.

Data outputs are compared exactly: every CSV, YAML, JSON, Markdown and SVG file is hashed by its
bytes; NPZ files by their arrays (the zip container stores write times); manifest.json and
certificate.json without the fields that record timings, versions and threads. Their floats come
from numpy, numba, scipy and pandas, so ``make`` installs the versions in ``.ci/constraints.txt``.

Figures (PNG) are compared by what they show, not by their bytes (which change with any
matplotlib, freetype or Pillow release): the decoded image's size, its ink (the share of pixels
not near-white), the share of its pixels in each of HUES bins of hue (grey text counts in none)
and the mean colour of each block of a GRID x GRID grid, written in golden.txt as a line of hue
shares and an RRGGBB thumbnail below the figure's header line. A figure passes if its size is
the same and every block, hue share and its ink are within the tolerances below; a dropped curve
or a changed colour moves them far more than that (``tests/test_golden_check.py``). Figures
whose bytes changed within tolerance are named in one line, not failed. ``--tree DIR`` checks
(or with ``--update`` records) outputs already on disk instead of running the commands.

Both thread counts must give the same records (riskrl is bit-reproducible across thread counts),
and the set is compared with ``benchmarks/golden.txt``.

    python -m benchmarks.golden            # run, compare with benchmarks/golden.txt
    python -m benchmarks.golden --update   # run, write benchmarks/golden.txt
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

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


# results/.golden of any checkout (a tree compared with --tree ran in another one)
RUN_PATH = re.compile(rb"[^\s`'\"]*/results/\.golden")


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
        h.update(RUN_PATH.sub(b"<golden>", path.read_bytes().replace(str(WORK).encode(), b"<golden>")))
    else:
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


DATA = {".csv", ".npz", ".yaml", ".json", ".md", ".svg"}
FIGURES = {".png"}

# Figure tolerances, measured on the quick grid and continuous reports (16 figures). Re-rendering
# them with text.hinting none and hinting_factor 1 (standing in for another freetype: every glyph
# rasterised otherwise) moved a block by at most 4 levels, a hue share by at most 0.5% of itself
# (0.0018 of the pixels at a share of 0.29) and the ink by 0.0021. Planted changes: a dashed line
# turned black moved a block by 11 levels and a hue share by 0.0029 (tolerance there 0.0020);
# dropping the Monte Carlo lines of p_fail_td by 15 to 26 levels; a band's mean line in another
# colour by 11 to 45. Missing small black markers (the exact P_fail ticks of p_fail_methods:
# 5 levels, no hue) pass: the check is for what a figure shows, not for every pixel.
GRID = 12  # blocks per side of a figure's thumbnail
BLOCK_TOL = 6  # largest accepted change of a block's mean channel, in levels of 255
INK_TOL = 0.004  # largest accepted change of a figure's ink share (0.4% of its pixels)
INK_LEVEL = 240  # a pixel with a channel below this counts as ink (figures are on white)
HUES = 12  # hue bins of 30 degrees
# largest accepted change of a hue bin's share of the pixels: HUE_ABS + HUE_REL x the share
HUE_ABS = 0.0005
HUE_REL = 0.015
CHROMA = 24  # a pixel whose channels spread less is grey: in no hue bin


def thumbnail(rgb: np.ndarray, grid: int = GRID) -> np.ndarray:
    """Mean colour of each block of an image (H, W, 3) split into grid x grid blocks (rows of
    nearly equal height, columns of nearly equal width), rounded: (grid, grid, 3) ints in 0..255."""
    h, w = rgb.shape[:2]
    rows = np.array([len(r) for r in np.array_split(np.arange(h), grid)])
    cols = np.array([len(c) for c in np.array_split(np.arange(w), grid)])
    starts = (np.concatenate([[0], np.cumsum(rows)[:-1]]), np.concatenate([[0], np.cumsum(cols)[:-1]]))
    sums = np.add.reduceat(np.add.reduceat(rgb, starts[0], axis=0, dtype=np.float64), starts[1], axis=1)
    return np.rint(sums / (rows[:, None, None] * cols[None, :, None])).astype(np.int64)


def hues(rgb: np.ndarray) -> np.ndarray:
    """Share of an image's (H, W, 3) pixels in each of HUES bins of hue, 360 / HUES degrees wide
    and the first centred on red, counting only coloured pixels (max - min channel >= CHROMA):
    grey text, however it is rendered, counts nowhere; a curve counts in its colour's bin."""
    flat = rgb.reshape(-1, 3)
    hi, lo = flat.max(axis=1), flat.min(axis=1)
    keep = (hi.astype(np.int64) - lo) >= CHROMA
    c = flat[keep].astype(np.float64)
    mx, chroma = c.max(axis=1), np.ptp(c, axis=1)
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    sector = np.where(
        mx == r, ((g - b) / chroma) % 6, np.where(mx == g, (b - r) / chroma + 2, (r - g) / chroma + 4)
    )
    bins = np.floor(sector * HUES / 6 + 0.5).astype(np.int64) % HUES
    return np.bincount(bins, minlength=HUES) / flat.shape[0]


def image_record(rgb: np.ndarray, digest: str = "-") -> str:
    """The golden record of an image (H, W, 3) of levels 0..255: a header line
    ``png WxH ink SHARE sha DIGEST``, a line ``hue`` with the HUES shares of ``hues``, and GRID
    lines of RRGGBB block means, top row first."""
    h, w = rgb.shape[:2]
    ink = float(np.mean(rgb.min(axis=2) < INK_LEVEL))
    blocks = thumbnail(rgb)
    rows = [" ".join(f"{r:02x}{g:02x}{b:02x}" for r, g, b in row) for row in blocks]
    hue = " ".join(f"{v:.4f}" for v in hues(rgb))
    return "\n".join([f"png {w}x{h} ink {ink:.5f} sha {digest}", f"hue {hue}", *rows])


def decode_png(path: Path) -> np.ndarray:
    """A PNG as an (H, W, 3) array of levels 0..255 (uint8, or float if any transparency had to
    be laid on white)."""
    from PIL import Image  # Pillow: matplotlib's own PNG reader and writer

    with Image.open(path) as im:
        rgba = np.asarray(im.convert("RGBA"))
    if (rgba[..., 3] == 255).all():
        return rgba[..., :3]
    alpha = rgba[..., 3:] / 255.0
    return rgba[..., :3] * alpha + 255.0 * (1.0 - alpha)


def figure_record(path: Path) -> str:
    return image_record(decode_png(path), file_hash(path))


class FigureRecord(NamedTuple):
    size: tuple[int, int]  # width, height
    ink: float
    sha: str
    hues: np.ndarray  # (HUES,) shares of the pixels
    blocks: np.ndarray  # (GRID, GRID, 3) mean levels


def parse_record(record: str) -> FigureRecord:
    head, hue, *rows = record.splitlines()
    _, size, _, ink, _, digest = head.split()
    w, h = (int(x) for x in size.split("x"))
    blocks = np.array([[[int(c[k : k + 2], 16) for k in (0, 2, 4)] for c in row.split()] for row in rows])
    return FigureRecord((w, h), float(ink), digest, np.array([float(v) for v in hue.split()[1:]]), blocks)


def figure_difference(ref: str, new: str) -> str | None:
    """Why figure record ``new`` does not show what ``ref`` shows, or None if it is within
    tolerance (same size, every block channel within BLOCK_TOL, every hue share within HUE_ABS +
    HUE_REL x the share, ink within INK_TOL)."""
    a, b = parse_record(ref), parse_record(new)
    if a.size != b.size:
        return f"size {a.size[0]}x{a.size[1]} -> {b.size[0]}x{b.size[1]}"
    if a.blocks.shape != b.blocks.shape or a.hues.shape != b.hues.shape:
        return "recorded with another GRID or HUES: run golden-update"
    worst = np.abs(b.blocks - a.blocks).max(axis=2)
    i, j = np.unravel_index(int(np.argmax(worst)), worst.shape)
    if worst[i, j] > BLOCK_TOL:
        return f"block (row {i}, col {j}) moved {worst[i, j]} levels (tolerance {BLOCK_TOL})"
    excess = np.abs(b.hues - a.hues) - (HUE_ABS + HUE_REL * np.maximum(a.hues, b.hues))
    k = int(np.argmax(excess))
    if excess[k] > 0:
        return (
            f"hue bin {k * 360 // HUES} deg: {a.hues[k]:.4f} -> {b.hues[k]:.4f} of the pixels "
            f"(tolerance {HUE_ABS} + {HUE_REL:.1%} of the share)"
        )
    if abs(b.ink - a.ink) > INK_TOL:
        return f"ink {a.ink:.5f} -> {b.ink:.5f} (tolerance {INK_TOL})"
    return None


def record_of(path: Path) -> str:
    return figure_record(path) if path.suffix in FIGURES else file_hash(path)


def hash_tree(out: Path) -> dict[str, str]:
    return {
        str(p.relative_to(out)): record_of(p)
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.suffix in DATA | FIGURES
    }


def format_records(records: dict[str, str]) -> str:
    """golden.txt: ``VALUE  PATH`` per file, a figure's thumbnail rows below it, indented."""
    lines = []
    for path, value in records.items():
        head, *rows = value.splitlines()
        lines.append(f"{head}  {path}")
        lines.extend(f"    {row}" for row in rows)
    return "".join(f"{line}\n" for line in lines)


def parse_records(text: str) -> dict[str, str]:
    records: dict[str, str] = {}
    path = None
    for line in text.splitlines():
        if line.startswith(" ") and path is not None:
            records[path] += "\n" + line.strip()
        elif line.strip():
            value, _, path = line.partition("  ")
            records[path] = value
    return records


def differences(ref: dict[str, str], new: dict[str, str]) -> dict[str, str]:
    """File -> what changed, for the data files whose hash differs and the figures out of
    tolerance (and files present on one side only)."""
    out = {}
    for key in sorted(ref.keys() | new.keys()):
        old, cur = ref.get(key), new.get(key)
        if old is None or cur is None:
            out[key] = "new file" if old is None else "missing"
        elif Path(key).suffix in FIGURES:
            why = figure_difference(old, cur)
            if why:
                out[key] = why
        elif old != cur:
            out[key] = f"{old} -> {cur}"
    return out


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
PACKAGES = ("numpy", "numba", "llvmlite", "scipy", "pandas", "matplotlib", "pillow", "pyyaml", "pydantic")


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


def compare(records: dict[str, str]) -> int:
    """Compare ``records`` with benchmarks/golden.txt; print what differs; 0 if nothing does."""
    if not REFERENCE.exists():
        print(f"golden: no {REFERENCE.relative_to(ROOT)} to compare with; run with --update")
        return 1
    ref = parse_records(REFERENCE.read_text())
    diff = differences(ref, records)
    if not diff:
        bytes_moved = [k for k in records if k in ref and records[k] != ref[k]]
        how = "matches" if bytes_moved else "identical to"
        within = f"; {len(bytes_moved)} figures differ in bytes within tolerance" if bytes_moved else ""
        print(f"golden: {how} {REFERENCE.relative_to(ROOT)} (set {combined(records)}){within}")
        if bytes_moved:
            print("golden: figures within tolerance: " + ", ".join(bytes_moved))
        return 0
    print(f"golden: {len(diff)} files differ from {REFERENCE.relative_to(ROOT)}:")
    for k, why in diff.items():
        print(f"  {k}: {why}")
    note = _environment_note()
    if note:
        print(
            f"golden: the packages differ from {ENVIRONMENT.name} ({note}): compare the commit you "
            "started from on this machine before blaming the change"
        )
    return 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--update", action="store_true", help="write benchmarks/golden.txt")
    ap.add_argument("--riskrl", default=str(Path(sys.executable).parent / "riskrl"))
    ap.add_argument(
        "--tree",
        type=Path,
        help="check (or with --update record) the outputs already in this directory, a copy of "
        "results/.golden, instead of running the commands (no thread check)",
    )
    args = ap.parse_args()
    if args.tree:
        records = hash_tree(args.tree)
        if args.update:
            REFERENCE.write_text(format_records(records))
            print(f"golden: wrote {REFERENCE.relative_to(ROOT)} from {args.tree} (set {combined(records)})")
            return 0
        return compare(records)
    runs = {}
    for threads in (1, None):
        hashes, secs = run_all(threads, args.riskrl)
        runs[threads] = hashes
        print(
            f"golden: threads {threads or 'all'}: {len(hashes)} files, set {combined(hashes)} ({secs:.0f} s)",
            flush=True,  # CI logs show each pass as it ends
        )
    if runs[1] != runs[None]:
        diff = sorted(k for k in runs[1].keys() | runs[None].keys() if runs[1].get(k) != runs[None].get(k))
        print("golden: 1 thread and all threads differ in: " + ", ".join(diff))
        return 1
    hashes = runs[1]
    if args.update:
        REFERENCE.write_text(format_records(hashes))
        ENVIRONMENT.write_text(environment())
        print(f"golden: wrote {REFERENCE.relative_to(ROOT)} (set {combined(hashes)}) and {ENVIRONMENT.name}")
        return 0
    return compare(hashes)


if __name__ == "__main__":
    sys.exit(main())
