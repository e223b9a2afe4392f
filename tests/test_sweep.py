"""`riskrl sweep`: cells, split-and-merge byte-identical to `riskrl run`, resume, failures, and
the dask engines (a LocalCluster of 2 workers, one of them killed mid-sweep)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from benchmarks.golden import hash_tree
from riskrl.base.config import ConfigError, load_experiment
from riskrl.pipelines import sweep as S
from riskrl.pipelines.train import run
from riskrl.worlds import RunResults, world_of
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import runs_of, train
from tests.conftest import ROOT

QUICK = ROOT / "experiments" / "quick-grid.yaml"


def _spec(tmp_path: Path, **kw) -> Path:
    raw = {
        "name": "tiny-sweep",
        "experiment": str(QUICK),
        "grid": {"env.success_prob": [0.85, 0.9]},
        "set": ["train.seeds=4", "train.episodes=4000", "risk.episodes=2000", "risk.mc_episodes=2000"],
        "seeds_per_task": 2,
        **kw,
    }
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _cells(out: Path) -> dict[str, str]:
    return {
        k: v for k, v in hash_tree(out).items() if k.startswith("cells/") or k in ("sweep.csv", "cells.csv")
    }


def test_cells_are_the_product_of_grid_and_zip():
    spec = S.SweepSpec(
        name="x",
        experiment="e.yaml",
        grid={"a": [1, 2], "b": ["u", "v", "w"]},
        zip=[{"c": [10, 20], "d": [0.1, 0.2]}],
    )
    cells = S.cells_of(spec)
    assert len(cells) == 2 * 3 * 2
    assert cells[0].values == {"a": 1, "b": "u", "c": 10, "d": 0.1}
    assert cells[-1].values == {"a": 2, "b": "w", "c": 20, "d": 0.2}


@pytest.mark.parametrize(
    "change, message",
    [
        ({"bogus": 1}, "bogus: unknown key"),
        ({"zip": [{"train.seeds": [1, 2], "train.seed": [1]}]}, "equal lengths"),
        ({"grid": {"env.success_prob": [1.5]}}, "cell c000"),
        ({"command": "frontier"}, "options.eta"),
    ],
)
def test_bad_sweep_files_get_one_line(tmp_path, change, message):
    with pytest.raises(ConfigError, match=message) as err:
        S.sweep(_spec(tmp_path, **change), tmp_path / "out")
    assert "\n" not in str(err.value) and str(tmp_path / "sweep.yaml") in str(err.value)
    assert not (tmp_path / "out").exists()


def test_split_sweep_equals_plain_run_of_each_cell(tmp_path):
    """Seeds in blocks of 2, merged: every file of every cell equals `riskrl run` of the cell."""
    spec = _spec(tmp_path)
    res = S.sweep(spec, tmp_path / "sw")
    assert not res.failed and len(res.statuses) == 4
    raw = yaml.safe_load(spec.read_text())
    for i, p in enumerate([0.85, 0.9]):
        plain = run(QUICK, tmp_path / f"plain{i}", [*raw["set"], f"env.success_prob={p}"])
        assert hash_tree(plain) == hash_tree(tmp_path / "sw" / "cells" / f"c00{i}")
    table = pd.read_csv(tmp_path / "sw" / "sweep.csv")
    assert list(table.columns[:4]) == ["cell", "env.success_prob", "eta", "seed"]
    assert len(table) == 2 * 2 * 4 and set(table["env.success_prob"]) == {0.85, 0.9}
    status = pd.read_csv(tmp_path / "sw" / "sweep_status.csv")
    assert (status["status"] == "done").all() and len(status) == 4


def test_rerun_runs_only_missing_tasks_and_failures_are_recorded(tmp_path, monkeypatch):
    spec = _spec(tmp_path)
    out = tmp_path / "sw"
    S.sweep(spec, out)
    before = _cells(out)
    victim = sorted((out / "tasks").glob("*.npz"))[1]
    victim.unlink()
    res = S.sweep(spec, out, resume=True)
    assert res.skipped == 3 and len(res.statuses) == 1 and not res.failed
    assert _cells(out) == before
    # A task that fails: recorded with its one-line error; the other tasks still run.
    real = S._run_block

    def flaky(task):
        if task.cell == 1:
            raise ZeroDivisionError("injected")
        real(task)

    monkeypatch.setattr(S, "_run_block", flaky)
    for p in (out / "tasks").glob("*.npz"):
        p.unlink()
    res = S.sweep(spec, out)
    assert len(res.failed) == 2 and len(res.statuses) == 4
    status = pd.read_csv(out / "sweep_status.csv").fillna("")
    failed = status[status["status"] == "failed"]
    assert (
        set(failed["cell"]) == {"c001"} and failed["error"].str.contains("ZeroDivisionError: injected").all()
    )


def test_cli_exit_code_says_some_failed(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from riskrl.cli import app

    def broken(task):
        raise ValueError("injected")

    monkeypatch.setattr(S, "_run_block", broken)
    res = CliRunner().invoke(app, ["sweep", str(_spec(tmp_path)), "--out", str(tmp_path / "sw")])
    assert res.exit_code == S.EXIT_SOME_FAILED
    assert "4 tasks failed" in res.output and "sweep_status.csv" in res.output


# --------------------------------------------------------------------------------------------
# dask


def test_local_cluster_gives_the_same_bytes(tmp_path):
    pytest.importorskip("distributed")
    spec = _spec(tmp_path)
    S.sweep(spec, tmp_path / "inproc")
    res = S.sweep(spec, tmp_path / "dask", workers=2)
    assert not res.failed
    assert _cells(tmp_path / "dask") == _cells(tmp_path / "inproc")


def _slow_spec(tmp_path: Path) -> Path:
    # 6 tasks of ~1 s: long enough to kill something while they run.
    return _spec(
        tmp_path,
        experiment=str(ROOT / "experiments" / "paper-grid.yaml"),
        grid={"env.success_prob": [0.85, 0.9, 0.95]},
        set=[
            "train.seeds=4",
            "train.episodes=200000",
            "train.log_every=1000",
            "risk.episodes=50000",
            "risk.mc_episodes=50000",
        ],  # fmt: skip
    )


def _start_sweep(spec: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "riskrl", "sweep", str(spec), "--out", str(out), *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _finished(out: Path) -> list[Path]:
    """The finished task files (``KEY.npz``; a worker's temporary ``.KEY.tmp-PID.npz`` is not
    one: pathlib's glob matches dot-files)."""
    return sorted(p for p in (out / "tasks").glob("*.npz") if not p.name.startswith("."))


def _wait_for_tasks(out: Path, n: int, timeout: float = 120) -> None:
    t0 = time.time()
    while len(_finished(out)) < n if (out / "tasks").exists() else True:
        assert time.time() - t0 < timeout, "no task finished in time"
        time.sleep(0.05)


@pytest.mark.slow
def test_killing_a_worker_still_completes_the_sweep(tmp_path):
    psutil = pytest.importorskip("psutil")
    pytest.importorskip("distributed")
    spec, out = _slow_spec(tmp_path), tmp_path / "sw"
    proc = _start_sweep(spec, out, "--workers", "2")
    _wait_for_tasks(out, 1)
    workers = [
        p for p in psutil.Process(proc.pid).children(recursive=True) if "spawn" in " ".join(p.cmdline())
    ]
    assert workers, "no worker process found"
    workers[0].send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    status = pd.read_csv(out / "sweep_status.csv")
    assert (status["status"] == "done").all() and len(status) == 6


@pytest.mark.slow
def test_killing_the_sweep_and_rerunning_finishes_only_the_missing_tasks(tmp_path):
    spec, out = _slow_spec(tmp_path), tmp_path / "sw"
    proc = _start_sweep(spec, out)
    _wait_for_tasks(out, 2)
    proc.kill()
    proc.wait()
    done = len(_finished(out))
    assert 2 <= done < 6
    res = subprocess.run(
        [sys.executable, "-m", "riskrl", "sweep", str(spec), "--out", str(out), "--resume"],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert f"{done} already done, {6 - done} to run" in res.stderr
    assert len(pd.read_csv(out / "sweep.csv")) == 3 * 2 * 4


@pytest.mark.parametrize(
    "command, options, table",
    [("frontier", {"eta": "0:50:3"}, "frontier.csv"), ("tune-eta", {"delta": 0.45}, "tune.csv")],
)
def test_frontier_and_tune_cells_equal_the_command(tmp_path, command, options, table):
    """Every entry of the cell-command registry: a cell's directory holds the table the command
    itself writes for that cell's experiment, byte for byte, and sweep.csv gathers it."""
    from riskrl.pipelines.frontier import frontier
    from riskrl.pipelines.tune import TuneSettings, tune_eta

    sets = ["train.seeds=2", "train.episodes=2000", "risk.episodes=500", "risk.mc_episodes=500"]
    spec = _spec(tmp_path, command=command, options=options, set=sets, seeds_per_task=None,
                 grid={"env.success_prob": [0.9]})  # fmt: skip
    outcome = S.sweep(spec, tmp_path / "sw")
    assert not outcome.failed, outcome.failed
    over = [*sets, "env.success_prob=0.9"]
    direct = tmp_path / "direct"
    if command == "frontier":
        frontier(QUICK, options["eta"], direct, over)
    else:
        tune_eta(QUICK, TuneSettings(**options), direct, over)
    assert (tmp_path / "sw" / "cells" / "c000" / table).read_bytes() == (direct / table).read_bytes()
    swept = pd.read_csv(tmp_path / "sw" / "sweep.csv")
    assert len(swept) == len(pd.read_csv(direct / table)) and (swept["cell"] == "c000").all()


SMALL = ["train.episodes=3000", "risk.episodes=1000", "risk.mc_episodes=1000"]
ONLINE = ["rewards.eta=null", "constraint.delta=[0.35, 0.5]", "constraint.update_every=1000"]


@pytest.mark.parametrize("overrides", [SMALL, [*SMALL, *ONLINE]], ids=["fixed-eta", "online"])
def test_run_results_stored_in_seed_blocks_join_to_the_results_of_all_seeds(overrides):
    """The one stored form of training + risk results (``RunResults``, a sweep's task file): seeds
    {0, 1} and {2} stored apart and joined give exactly the arrays of seeds {0, 1, 2} computed
    together (work summed; only the timings differ), and reading the stored form back gives it
    again. Fixed etas (2 groups) and eta learned online (2 Deltas: the multiplier's log)."""
    world = world_of(load_experiment(QUICK, overrides))

    def results(seeds: list[int]) -> RunResults:
        trained = train(world, runs_of(world.exp, np.array(seeds)))
        return RunResults(trained, estimate_risk(world, trained.runs, trained.policy))

    whole = results([0, 1, 2]).arrays()
    joined = RunResults.joined(world, [results([0, 1]).arrays(), results([2]).arrays()]).arrays()
    assert list(joined) == list(whole) and len(runs_of(world.exp, whole["seeds"]).groups) == 2
    assert ("online_eta" in whole) == (overrides is not SMALL) and "mc_counts" in whole
    for name, a in whole.items():
        if name != "kernel_seconds":
            np.testing.assert_array_equal(joined[name], a, err_msg=name)
    again = RunResults.from_arrays(world, whole).arrays()
    for name, a in whole.items():
        np.testing.assert_array_equal(again[name], a, err_msg=name)
    assert again["params"].dtype == whole["params"].dtype
