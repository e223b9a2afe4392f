"""pipelines.suite: a suite's stored optima re-solve, its version follows its files, and its
Deltas are feasible trade-offs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from riskrl.base.config import load_experiment
from riskrl.base.errors import BadInput
from riskrl.envs.grid import build_grid
from riskrl.exact.constrained import solve_constrained
from riskrl.pipelines import suite

ROOT = Path(__file__).resolve().parent.parent
V1 = ROOT / "experiments" / "suites" / "riskrl-bench-v1"


def test_v1_is_versioned_by_its_files_and_its_small_worlds_re_solve():
    """The committed suite: the version re-derived from its files, and every world of at most
    1,024 cells re-solved to its stored optima (all: `python -m riskrl.pipelines.suite check`)."""
    header = json.loads((V1 / suite.SUITE_JSON).read_text())
    table = pd.read_csv(V1 / suite.OPTIMA_CSV)
    assert header["cells"] == len(table) >= 30 and table["feasible"].all()

    def cells(name: str) -> int:  # grids only: racetrack and continuous re-solve in the full check
        env = load_experiment(suite.world_path(V1, header, name)).env
        return len(env.rows) * len(env.rows[0]) if env.type == "grid" else 10**9

    small = {n for n in header["worlds"] if cells(n) <= 1024}
    assert {"gen16-s0", "paper"} <= small
    assert suite.check(V1, only=small) == []


def test_v1_optima_are_the_lp_of_the_stored_world_and_inside_the_range():
    header = json.loads((V1 / suite.SUITE_JSON).read_text())
    table = pd.read_csv(V1 / suite.OPTIMA_CSV)
    row = table[table["world"] == "gen16-s1"].iloc[1]
    exp = load_experiment(suite.world_path(V1, header, "gen16-s1"))
    model, _ = build_grid(exp.env)
    sol = solve_constrained(model, exp.rewards.step_cost, exp.rewards.goal_reward, row["delta"], method="lp")
    assert sol.feasible and sol.p_fail == pytest.approx(row["delta"], abs=1e-9)  # the constraint binds
    assert sol.travel_return == pytest.approx(row["j_star"], rel=1e-9)
    generated = table[table["world"].str.startswith("gen")]
    assert (generated["delta"] > generated["p_fail_low"]).all()
    assert (generated["delta"] < generated["p_fail_high"]).all()


def _tiny_spec(tmp: Path) -> Path:
    shutil.copy(ROOT / "experiments" / "grids" / "room.yaml", tmp / "room.yaml")
    spec = {
        "name": "tiny",
        "template": "room.yaml",
        "rewards": {"step_cost": 1.0, "eta": [15]},
        "generated": [
            {"prefix": "g8", "rows": 8, "cols": 8, "density": 0.2, "success_prob": 0.8, "seeds": [3]}
        ],
        "experiments": [{"name": "room", "experiment": "room.yaml", "deltas": [0.25]}],
    }
    (tmp / "tiny.yaml").write_text(yaml.safe_dump(spec))
    return tmp / "tiny.yaml"


def test_changing_a_world_changes_the_version_and_check_says_which(tmp_path):
    spec = _tiny_spec(tmp_path)
    out = suite.build(spec, tmp_path / "tiny")
    header = json.loads((out / suite.SUITE_JSON).read_text())
    assert suite.check(out) == []
    again = suite.build(spec, tmp_path / "again")
    assert json.loads((again / suite.SUITE_JSON).read_text())["version"] == header["version"]
    room = tmp_path / "room.yaml"  # a referenced experiment changes: its slip
    room.write_text(room.read_text().replace("success_prob: 0.9", "success_prob: 0.85"))
    problems = suite.check(out)
    assert any("experiment:room" in p for p in problems)
    assert any(p.startswith("version") for p in problems)
    assert any(p.startswith("room: j_star") for p in problems)
    rebuilt = suite.build(spec, tmp_path / "rebuilt")
    assert json.loads((rebuilt / suite.SUITE_JSON).read_text())["version"] != header["version"]
    world = out / "worlds" / "g8-s3.yaml"  # a stored world edited by hand
    world.write_text(world.read_text() + "\n")
    assert any("worlds/g8-s3.yaml" in p for p in suite.check(out))


def test_bad_specs_are_refused_naming_file_and_key(tmp_path):
    spec = tmp_path / "bad.yaml"
    spec.write_text("name: bad\ndeltas: [0.1]\n")
    with pytest.raises(BadInput, match=r"bad.yaml: unknown key 'deltas'"):
        suite.build(spec, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    spec.write_text("- just a list\n")
    with pytest.raises(BadInput, match="bad.yaml: a suite spec is a mapping"):
        suite.build(spec, tmp_path / "out")


def test_delta_range_ignores_optima_that_do_not_reach_the_goal():
    bp = pd.DataFrame({"p_fail": [1.0, 0.4, 0.2], "p_goal": [0.0, 0.6, 0.8]})
    assert suite.delta_range(bp) == (0.2, 0.4)
    assert np.isclose(suite.delta_range(bp.iloc[1:])[1], 0.4)


def test_the_cli_builds_and_checks_with_exit_codes(tmp_path):
    """`riskrl suite build SPEC` / `check DIR` as a user runs them: 0 when it reproduces, 1 (and a
    line naming the file) when a world changed, 2 and one line for a bad action."""
    import subprocess
    import sys

    spec = _tiny_spec(tmp_path)

    def cli(*args):
        return subprocess.run(
            [sys.executable, "-m", "riskrl", "suite", *args], capture_output=True, text=True
        )

    built = cli("build", str(spec))
    assert built.returncode == 0 and (tmp_path / "tiny" / "suite.json").exists(), built.stderr
    assert cli("check", str(tmp_path / "tiny")).returncode == 0
    assert cli("build", str(spec)).returncode == 2  # exists: not replaced without --force
    (tmp_path / "tiny" / "worlds" / "g8-s3.yaml").write_text("name: changed\n")
    changed = cli("check", str(tmp_path / "tiny"))
    assert changed.returncode == 1 and "worlds/g8-s3.yaml" in changed.stderr
    bad = cli("frob", str(spec))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "ACTION is build or check" in bad.stderr
