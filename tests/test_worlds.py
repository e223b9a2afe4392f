"""The World interface: one world per env.type, the same policy whichever file it is read from,
and the command line's error handling (one line, exit codes, --debug)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from riskrl import io
from riskrl.base.config import load_experiment, validate
from riskrl.envs.grid import ACTIONS
from riskrl.pipelines import train as train_pipeline
from riskrl.worlds import WORLDS, ContinuousWorld, GridWorld, ReferenceKind, Runs, world_of
from riskrl.worlds.base import World
from riskrl.worlds.risk import NAMES as RISK_METHODS
from riskrl.worlds.risk import estimate_risk, parse_methods
from riskrl.worlds.training import runs_of, train
from tests.conftest import ROOT, grid_raw

QUICK_CONTINUOUS = ROOT / "experiments" / "quick-continuous.yaml"


def test_world_of_picks_the_world_by_env_type(paper_grid):
    grid, cont = world_of(paper_grid), world_of(load_experiment(QUICK_CONTINUOUS))
    assert isinstance(grid, GridWorld) and isinstance(cont, ContinuousWorld)
    assert grid.reference_kind is ReferenceKind.EXACT and cont.reference_kind is ReferenceKind.DP
    assert grid.risk_methods == RISK_METHODS and "exact" not in cont.risk_methods
    assert {w.name for w in WORLDS.values()} == set(WORLDS)
    for cls in WORLDS.values():  # every abstract method of the interface is implemented
        assert not cls.__abstractmethods__, cls.__abstractmethods__


def test_parse_methods_names_what_is_wrong(paper_grid):
    cont = world_of(load_experiment(QUICK_CONTINUOUS))
    assert parse_methods(cont, None) == ["td", "mc"]
    with pytest.raises(ValueError, match="--method exact: does not apply"):
        parse_methods(cont, "mc,exact")
    with pytest.raises(ValueError, match="--method bogus: unknown method"):
        parse_methods(world_of(paper_grid), "bogus")


def test_grid_policy_from_q_npz_equals_policy_csv(tmp_path, write_yaml):
    """The policy estimate-risk reads (argmax of q.npz) is the one policy.csv lists, cell by cell."""
    out = train_pipeline.train(write_yaml(grid_raw(layout="######\n#S..G#\n#....#\n######")), tmp_path / "r")
    world = world_of(io.read_config(out))
    policy = io.read_policy(out, world)
    runs = io.read_runs(out, world)
    df = pd.read_csv(out / "policy.csv")
    row_of = {(e, s): r for r, (e, s) in enumerate(zip(runs.eta, runs.seed, strict=True))}
    rows = [row_of[(float(e), int(s))] for e, s in zip(df["eta"], df["seed"], strict=True)]
    cells = (df["row"] * world.shape.n_cols + df["col"]).to_numpy()
    assert len(df) > 0
    assert (np.asarray(ACTIONS)[policy[rows, cells]] == df["action"].to_numpy()).all()


def test_continuous_policy_is_the_weights(tmp_path):
    exp = load_experiment(QUICK_CONTINUOUS, ["train.episodes=300", "train.seeds=2", "train.log_every=100"])
    world = world_of(exp)
    trained = train(world)
    assert trained.policy.shape == (4, 4, world.spec.n_features)
    np.testing.assert_array_equal(trained.policy, trained.params)
    with pytest.raises(ValueError, match="weights must be"):
        world.check_policy(trained.policy[:1], trained.runs)


class _Toy(GridWorld):
    """A third world only by subclassing: the interface needs nothing else to run a command."""

    name = "toy"


def test_a_new_world_is_one_class(monkeypatch, corridor):
    monkeypatch.setitem(WORLDS, "grid", _Toy)
    world = world_of(corridor)
    assert isinstance(world, _Toy) and isinstance(world, World)
    res = estimate_risk(world, runs_of(world.exp), train(world).policy, ["exact"])
    assert res.exact["p_fail_exact"].shape == (2,)


# --------------------------------------------------------------------------------------------
# The command line


def _riskrl(*args, **env):
    return subprocess.run(
        [sys.executable, "-m", "riskrl", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**__import__("os").environ, **env},
    )


def test_python_m_riskrl():
    res = _riskrl("--version")
    assert res.returncode == 0 and res.stdout.startswith("riskrl ")


def test_unexpected_exception_is_one_line_exit_1(tmp_path, write_yaml, monkeypatch):
    """An injected bug (World.train raising) prints one line and exits 1; --debug shows it."""
    from typer.testing import CliRunner

    from riskrl.cli import app

    def broken(*args, **kwargs):
        raise ZeroDivisionError("injected\nfault")

    monkeypatch.setattr("riskrl.pipelines.train.train_runs", broken)
    monkeypatch.setenv("RISKRL_DEBUG", "0")  # restored afterwards (--debug sets it to 1)
    exp = write_yaml(grid_raw())
    res = CliRunner().invoke(app, ["train", str(exp), "--out", str(tmp_path / "run")])
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert lines == [
        "riskrl: internal error: ZeroDivisionError: injected fault; rerun with --debug for the traceback"
    ]
    assert not (tmp_path / "run").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".run")]  # no partial left
    res = CliRunner().invoke(app, ["--debug", "train", str(exp), "--out", str(tmp_path / "run")])
    assert isinstance(res.exception, ZeroDivisionError)


def test_bad_input_is_still_exit_2(tmp_path, write_yaml):
    raw = grid_raw()
    raw["train"]["episodes"] = 0
    res = _riskrl("train", write_yaml(raw), "--out", tmp_path / "run")
    assert res.returncode == 2
    assert res.stderr.startswith("riskrl: error: ") and res.stderr.count("\n") == 1, res.stderr
    assert validate(grid_raw(), "x").train.episodes == 200


def test_manifest_separates_kernel_time_from_loading(tmp_path, write_yaml):
    """kernel_seconds is the kernel's execution; the one-episode call that loads the JIT cache is
    load_seconds, and it leaves the results untouched (the same arrays as without it)."""
    import json

    out = train_pipeline.run(write_yaml(grid_raw()), tmp_path / "run")
    phases = json.loads((out / "manifest.json").read_text())["phases"]
    for phase in ("train", "risk"):
        assert {"kernel_seconds", "load_seconds", "wall_seconds"} <= set(phases[phase])
    world = world_of(io.read_config(out))
    trained = train(world)
    np.testing.assert_array_equal(trained.params, io.read_params(out, world))


@pytest.mark.parametrize("path", ["grid", QUICK_CONTINUOUS])
def test_one_world_trains_the_runs_it_is_given_as_its_own_experiment_would(path, paper_grid):
    """``train(world, runs, train=section)`` (a tune's eta, a benchmark replica's master seed and
    budget) gives bit for bit what a world built from that experiment trains."""
    exp = paper_grid if path == "grid" else load_experiment(path)
    exp = exp.model_copy(update={"train": exp.train.model_copy(update={"episodes": 400, "seeds": 2})})
    section = exp.train.model_copy(update={"seed": 7, "episodes": 300, "log_every": 100})
    etas = exp.rewards.model_copy(update={"eta": [3.0, 40.0]})
    own = exp.model_copy(update={"rewards": etas, "train": section})
    runs = Runs(np.array([3.0, 40.0]), np.arange(2))
    shared = train(world_of(exp), runs, train=section)
    alone = train(world_of(own))
    np.testing.assert_array_equal(shared.params, alone.params)
    np.testing.assert_array_equal(shared.log.steps, alone.log.steps)
    assert shared.runs.groups.tolist() == [3.0, 40.0] and shared.log.steps.shape == alone.log.steps.shape
    assert not np.array_equal(shared.params, train(world_of(exp), runs).params)  # the section is used


def test_the_learner_registry_drives_training(paper_grid, monkeypatch):
    """``worlds.training.train`` asks the registry entry of ``train.algorithm`` for its kernel."""
    from riskrl.worlds import learners

    calls = []
    entry = learners.LEARNERS["q_learning"]

    def learn(*args, **kwargs):
        calls.append(args[1].n)
        return entry.learn(*args, **kwargs)

    monkeypatch.setitem(learners.LEARNERS, "q_learning", replace(entry, learn=learn))
    short = paper_grid.train.model_copy(update={"episodes": 200, "seeds": 1})
    exp = paper_grid.model_copy(update={"train": short})
    train(world_of(exp))
    assert calls == [1, len(exp.rewards.eta)]  # the one-episode load, then every run
