"""Versioned benchmark suites with known optima (issue 21): ``build`` and ``check``.

A suite *spec* (``experiments/suites/NAME.yaml``) lists its worlds:

* ``generated``: seeded random grid maps (``envs.generate.random_layout``: rows, cols, hazard
  density, slip), each written out as an experiment file of the suite (the layout itself is
  stored, so the suite does not depend on the generator staying the same);
* ``experiments``: existing experiment files (paths relative to the spec), recorded by path and
  SHA-256;

and how each world's Deltas are chosen: explicit ``deltas``, or ``delta_fractions`` of the range of
P_fail of the world's Lagrangian-optimal policies on [0, ``eta_max``] -- from the P_fail of the
optimum at eta_max (``p_fail_low``) to the largest P_fail of an optimum that reaches the goal with
probability >= ``GOAL_AT_LEAST`` (``p_fail_high``; the optimum at small eta may crash at once) --
so every Delta is feasible and lies where risk and return trade off.

``build(spec, out)`` writes the suite directory (atomically, as every riskrl output):

* ``worlds/NAME.yaml``: the generated experiments;
* ``optima.csv``: one row per (world, Delta): J*(Delta), its multiplier eta*, feasibility, the
  range the Delta was chosen from and the kind of reference (``exact``: the occupancy LP on a
  finite model; ``dp``: the best mixture of the continuous DP reference's policies);
* ``suite.json``: name, **version** (the SHA-256 of every stored world file, every referenced
  experiment file and optima.csv, so changing a world changes the version), riskrl's version and
  the spec.

``check(suite_dir)`` re-derives the version from the files and re-solves every optimum; both must
agree (optima to ``CHECK_TOL``).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

import riskrl
from riskrl import io
from riskrl.base.config import load_experiment
from riskrl.base.config_envs import file_digest
from riskrl.base.errors import BadInput, RiskrlError
from riskrl.base.files import OPTIMA_CSV, SUITE_JSON
from riskrl.base.files import SUITE_WORLDS_DIR as WORLDS_DIR
from riskrl.envs.generate import random_layout
from riskrl.pipelines.common import Progress, quiet
from riskrl.worlds import world_of

GOAL_AT_LEAST = 0.5
CHECK_TOL = 1e-7
ETA_MAX = 1000.0


def _read_spec(path: Path) -> dict[str, Any]:
    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise BadInput(f"{path}: cannot read the suite spec ({e})") from None
    if not isinstance(spec, dict) or not isinstance(spec.get("name"), str):
        raise BadInput(f"{path}: a suite spec is a mapping with a 'name'")
    for key in spec:
        if key not in (
            "name",
            "template",
            "rewards",
            "generated",
            "experiments",
            "delta_fractions",
            "eta_max",
        ):
            raise BadInput(f"{path}: unknown key {key!r}")
    return spec


def _generated_experiment(template: dict[str, Any], item: dict[str, Any], seed: int, rewards: dict) -> dict:
    exp = dict(template)
    rows, cols = int(item["rows"]), int(item["cols"])
    exp["name"] = f"{item['prefix']}-s{seed}"
    exp["env"] = {
        "type": "grid",
        "layout": random_layout(rows, cols, float(item["density"]), seed) + "\n",
        "success_prob": float(item["success_prob"]),
    }
    exp["rewards"] = {**rewards, "goal_reward": float(item.get("goal_reward", 4.0 * (rows + cols)))}
    return exp


def _worlds(spec_path: Path, spec: dict[str, Any]) -> list[tuple[str, dict | Path, dict[str, Any]]]:
    """(name, generated experiment dict or experiment path, its spec entry) per world."""
    out: list[tuple[str, dict | Path, dict[str, Any]]] = []
    template: dict[str, Any] = {}
    if "template" in spec:
        template = yaml.safe_load((spec_path.parent / spec["template"]).read_text())
    rewards = dict(spec.get("rewards", {"step_cost": 1.0, "eta": [15, 50]}))
    for item in spec.get("generated", []):
        for seed in item["seeds"]:
            exp = _generated_experiment(template, item, int(seed), rewards)
            out.append((exp["name"], exp, item))
    for item in spec.get("experiments", []):
        out.append((item["name"], (spec_path.parent / item["experiment"]).resolve(), item))
    names = [n for n, _, _ in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BadInput(f"{spec_path}: world names must be unique: {dup}")
    return out


def delta_range(bp: pd.DataFrame) -> tuple[float, float]:
    """(p_fail_low, p_fail_high) of a breakpoints table (module docstring)."""
    p_lo = float(bp["p_fail"].min())
    reaching = bp[bp["p_goal"] >= GOAL_AT_LEAST] if "p_goal" in bp else bp
    p_hi = float(reaching["p_fail"].max()) if len(reaching) else p_lo
    return p_lo, p_hi


def _optima(name: str, exp_path: Path, deltas, fractions, eta_max: float, progress: Progress) -> list[dict]:
    world = world_of(load_experiment(exp_path))
    bp = world.reference_breakpoints(eta_max)
    p_lo, p_hi = delta_range(bp)
    if deltas is None:
        if p_hi - p_lo < 1e-3:
            raise BadInput(
                f"{exp_path}: P_fail ranges only over [{p_lo:.4g}, {p_hi:.4g}]: no trade-off to pose"
            )
        deltas = sorted({round(p_lo + f * (p_hi - p_lo), 4) for f in fractions})
    ref = world.constrained_reference([float(d) for d in deltas], eta_max)
    progress(f"{name}: P_fail {p_lo:.4f}..{p_hi:.4f}, Deltas {', '.join(f'{d:g}' for d in deltas)}")
    return [
        {
            "world": name,
            "delta": float(d),
            "feasible": bool(ref[float(d)].feasible),
            "j_star": ref[float(d)].travel_return,
            "eta_star": ref[float(d)].eta,
            "p_fail_low": p_lo,
            "p_fail_high": p_hi,
            "reference": world.reference_kind.value,
        }
        for d in deltas
    ]


def _entry(spec: dict[str, Any], name: str) -> dict[str, Any]:
    """The spec entry of world ``name`` (a generated map's: its family's)."""
    for item in spec.get("experiments", []):
        if item["name"] == name:
            return item
    for item in spec.get("generated", []):
        if name.startswith(f"{item['prefix']}-s"):
            return item
    return {}


def _version(files: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()[:16]


def build(spec_path: Path, out: Path, force: bool = False, progress: Progress = quiet) -> Path:
    """Write the suite of ``spec_path`` to ``out`` (module docstring); returns ``out``."""
    spec_path = Path(spec_path)
    spec = _read_spec(spec_path)
    worlds = _worlds(spec_path, spec)
    fractions = [float(f) for f in spec.get("delta_fractions", [0.2, 0.5, 0.8])]
    eta_max = float(spec.get("eta_max", ETA_MAX))
    with io.staged_dir(Path(out), force) as tmp:
        (tmp / WORLDS_DIR).mkdir()
        rows: list[dict] = []
        files: dict[str, str] = {}
        for name, exp, item in worlds:
            if isinstance(exp, dict):
                path = tmp / WORLDS_DIR / f"{name}.yaml"
                path.write_text(yaml.safe_dump(exp, sort_keys=False))
                files[f"{WORLDS_DIR}/{name}.yaml"] = file_digest(path)
            else:
                path = exp
                files[f"experiment:{name}"] = file_digest(path)
            top = float(item.get("eta_max", eta_max))
            rows.extend(_optima(name, path, item.get("deltas"), fractions, top, progress))
        table = pd.DataFrame(rows)
        table.to_csv(tmp / OPTIMA_CSV, index=False, float_format="%.12g")
        files[OPTIMA_CSV] = file_digest(tmp / OPTIMA_CSV)
        header = {
            "suite": spec["name"],
            "version": _version(files),
            "riskrl_version": riskrl.__version__,
            "cells": len(table),
            "worlds": {n: _rel(n, e, Path(out)) for n, e, _ in worlds},
            "files": files,
            "spec": spec,
        }
        (tmp / SUITE_JSON).write_text(json.dumps(header, indent=2) + "\n")
    progress(f"wrote {out}: {len(table)} (world, Delta) cells, version {header['version']}")
    return Path(out)


def _rel(name: str, exp: dict | Path, out: Path) -> str:
    """Where world ``name`` is, relative to the suite directory (a fresh clone elsewhere works)."""
    if isinstance(exp, dict):
        return f"{WORLDS_DIR}/{name}.yaml"
    return Path(os.path.relpath(exp, out.resolve())).as_posix()


def world_path(suite_dir: Path, header: dict[str, Any], name: str) -> Path:
    return (Path(suite_dir) / header["worlds"][name]).resolve()


def read_header(suite_dir: Path) -> tuple[dict[str, Any], pd.DataFrame]:
    """suite.json and optima.csv of the suite at ``suite_dir`` (BadInput: not a suite)."""
    suite_dir = Path(suite_dir)
    try:
        header = json.loads((suite_dir / SUITE_JSON).read_text())
        stored = pd.read_csv(suite_dir / OPTIMA_CSV)
    except (OSError, ValueError) as e:
        raise BadInput(f"{suite_dir}: not a suite ({e})") from None
    if not isinstance(header, dict) or not {"files", "version", "worlds"} <= set(header):
        raise BadInput(f"{suite_dir / SUITE_JSON}: not a suite header (no files / version / worlds)")
    return header, stored


def file_problems(suite_dir: Path, header: dict[str, Any]) -> list[str]:
    """What does not match the version in ``header``, re-derived from the files (no re-solving)."""
    problems = []
    files = {}
    for key in header["files"]:
        path = (
            world_path(suite_dir, header, key.split(":", 1)[1])
            if key.startswith("experiment:")
            else Path(suite_dir) / key
        )
        try:
            files[key] = file_digest(path)
        except OSError:  # a removed world file: a changed suite
            files[key] = "missing"
    if files != header["files"]:
        changed = sorted(k for k in files if files[k] != header["files"].get(k))
        problems.append(f"files changed since the suite was built: {', '.join(changed)}")
    if _version(files) != header["version"]:
        problems.append(f"version {header['version']} != {_version(files)} from the files")
    return problems


def check(suite_dir: Path, progress: Progress = quiet, only: set[str] | None = None) -> list[str]:
    """What does not reproduce in the suite at ``suite_dir``: the version from the files, and
    each optimum re-solved (of the worlds in ``only``, default all). Empty: it reproduces."""
    suite_dir = Path(suite_dir)
    header, stored = read_header(suite_dir)
    problems = file_problems(suite_dir, header)
    eta_max = float(header["spec"].get("eta_max", ETA_MAX))
    for name, group in stored.groupby("world", sort=False):
        if only is not None and name not in only:
            continue
        deltas = [float(d) for d in group["delta"]]
        top = float(_entry(header["spec"], name).get("eta_max", eta_max))
        try:
            fresh = pd.DataFrame(
                _optima(name, world_path(suite_dir, header, name), deltas, [], top, progress)
            )
        except RiskrlError as e:  # a world file no longer an experiment (BadInput, ConfigError)
            problems.append(f"{name}: cannot re-solve ({e})")
            continue
        for col in ("j_star", "eta_star", "p_fail_low", "p_fail_high"):
            a, b = group[col].to_numpy(float), fresh[col].to_numpy(float)
            if not np.allclose(a, b, rtol=CHECK_TOL, atol=CHECK_TOL, equal_nan=True):
                problems.append(f"{name}: {col} stored {a.tolist()} != re-solved {b.tolist()}")
    return problems


__all__ = ["build", "check", "delta_range", "file_problems", "read_header", "world_path"]


def main(argv: list[str] | None = None) -> int:
    """``python -m riskrl.pipelines.suite build SPEC [OUT] [--force]`` / ``check SUITE_DIR``."""
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    say = print
    if len(args) >= 2 and args[0] == "build":
        force = "--force" in args
        rest = [a for a in args[1:] if a != "--force"]
        spec = Path(rest[0])
        build(spec, Path(rest[1]) if len(rest) > 1 else spec.with_suffix(""), force, say)
        return 0
    if len(args) == 2 and args[0] == "check":
        problems = check(Path(args[1]), say)
        for p in problems:
            say(f"not reproduced: {p}")
        say("reproduced" if not problems else f"{len(problems)} problem(s)")
        return 1 if problems else 0
    say(main.__doc__)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
