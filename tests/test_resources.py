"""The memory guard: an oversized run is refused before anything is allocated or written."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from riskrl.base import config
from riskrl.base.config import dump_yaml, load_experiment
from riskrl.base.resources import ResourceError, check_memory
from riskrl.pipelines import frontier as frontier_pipeline
from riskrl.pipelines import train as train_pipeline
from riskrl.worlds import grid as worlds_grid
from riskrl.worlds import world_of
from riskrl.worlds.base import memory_needs
from tests.conftest import PAPER_GRID, ROOT, grid_raw

PAPER_GRID_DUAL = ROOT / "experiments" / "paper-grid-dual.yaml"
QUICK_CONTINUOUS = ROOT / "experiments" / "quick-continuous.yaml"


def test_check_memory_names_size_available_and_keys():
    check_memory({"a": 10}, ["train.seeds"], available=100)  # fits: no error
    with pytest.raises(ResourceError) as err:
        check_memory(
            {"Q tables": 3 * 2**30, "log": 2**30}, ["train.seeds", "train.log_every"], available=2**30
        )
    msg = str(err.value)
    assert "4.0 GiB" in msg and "1.0 GiB is available" in msg and "train.seeds, train.log_every" in msg
    assert "--no-memory-check" in msg and "\n" not in msg


def test_estimate_scales_with_the_arrays(paper_grid):
    """Q tables: 2 copies x runs x S x A x 8 bytes, exactly; the log grows with the blocks."""
    world = world_of(paper_grid)
    needs = memory_needs(world)
    runs = len(paper_grid.rewards.eta) * paper_grid.train.seeds
    assert needs["params"] == 2 * runs * 64 * 4 * 8
    finer = memory_needs(world_of(load_experiment(PAPER_GRID, ["train.log_every=10"])))
    assert finer["training log"] == pytest.approx(10 * needs["training log"], rel=1e-9)
    # A real allocation of the Q tables is within the estimate.
    q = np.zeros((runs, 64, 4))
    assert q.nbytes <= needs["params"]


def test_oversized_train_is_refused_before_allocating(tmp_path):
    out = tmp_path / "big"
    res = subprocess.run(
        [sys.executable, "-m", "riskrl", "train", str(PAPER_GRID), "--out", str(out),
         "--set", "train.seeds=2000000"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith("riskrl: error: needs about ") and res.stderr.count("\n") == 1
    assert "train.seeds" in res.stderr and "--no-memory-check" in res.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


def _big_layout(n: int) -> str:
    rows = ["." * n for _ in range(n)]
    rows[0] = "S" + "." * (n - 2) + "G"
    return "\n".join(rows)


def test_a_grid_model_is_counted_before_it_is_built(paper_grid):
    """The guard sees the model's arrays without building them; built, they are that size."""
    world = world_of(paper_grid)
    needs = memory_needs(world)
    assert "model" not in vars(world)  # not built by world_of or memory_needs
    m = world.model
    assert needs["model"] == m.next_state.nbytes + m.cdf.nbytes + m.prob.nbytes + m.kind.nbytes
    assert (
        needs["params"]
        == 2 * len(paper_grid.rewards.eta) * paper_grid.train.seeds * m.next_state[:, :, 0].nbytes
    )


@pytest.fixture
def no_model_build(monkeypatch):
    """Building a grid model (or parsing a long --set value) fails the test: a refusal must come
    before either."""

    def build(*_):
        raise AssertionError("the grid model was built before the memory guard")

    real_parse = config.parse_override

    def parse(item):
        assert len(item) < 1000, "a long value went through YAML"
        return real_parse(item)

    monkeypatch.setattr(worlds_grid, "build_grid", build)
    monkeypatch.setattr(config, "parse_override", parse)


def test_train_on_a_big_map_is_refused_before_its_model_is_built(tmp_path, no_model_build):
    raw = grid_raw(layout=_big_layout(300), seeds=10**6)
    path = tmp_path / "big.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ResourceError, match="train.seeds"):
        train_pipeline.train(path, tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.yaml"]


@pytest.mark.parametrize(
    "option", ["--eta 0:1e9:1000000", "--eta 0:1:100000000000", "--delta 0.1:0.9:100000000"]
)
def test_a_huge_frontier_range_is_refused_before_it_is_expanded(tmp_path, no_model_build, option):
    """1,000,000 etas went through YAML as one --set item (89 s before the refusal); 10^11 are
    refused from their count, never expanded."""
    flag, spec = option.split()
    eta, delta = (spec, None) if flag == "--eta" else (None, spec)
    with pytest.raises(ResourceError, match="the number of rewards.eta"):
        frontier_pipeline.frontier(PAPER_GRID, eta, tmp_path / "out", delta=delta)
    assert list(tmp_path.iterdir()) == []


def test_frontier_range_refused_by_the_cli_in_one_line(tmp_path):
    out = tmp_path / "f"
    res = subprocess.run(
        [sys.executable, "-m", "riskrl", "frontier", str(PAPER_GRID), "--eta", "0:1e9:1000000",
         "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith("riskrl: error: needs about ") and res.stderr.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize(
    "experiment, eta, delta, overrides",
    [
        (PAPER_GRID, "0:200:41", None, []),
        (PAPER_GRID, "5,10,0.25,12.5", None, ["train.seeds=2"]),
        (PAPER_GRID, None, "0.3:0.5:3", ["constraint.method=pid"]),
        (PAPER_GRID_DUAL, "7", None, []),
        (PAPER_GRID_DUAL, None, "0.25,0.4", ["constraint.lr=2"]),
        (QUICK_CONTINUOUS, "0:100:3", None, []),
    ],
)
def test_frontier_experiment_equals_loading_it_through_yaml(experiment, eta, delta, overrides):
    """Values set directly, as --set items written and parsed back as YAML set them."""
    spec = frontier_pipeline.frontier_spec(eta, delta)
    direct = frontier_pipeline.frontier_experiment(experiment, overrides, spec, memory_check=True)
    via_yaml = load_experiment(experiment, [*overrides, *frontier_pipeline.frontier_overrides(eta, delta)])
    assert direct == via_yaml and dump_yaml(direct) == dump_yaml(via_yaml)


def test_frontier_values_are_not_read_back_as_yaml():
    """1e-05 and 1e+16 are strings to YAML 1.1 (no dot): set directly, they stay the floats."""
    spec = frontier_pipeline.frontier_spec("1e-05,1e+16", None)
    exp = frontier_pipeline.frontier_experiment(PAPER_GRID, [], spec)
    assert exp.rewards.eta == [1e-05, 1e16] and exp.constraint is None


def test_openmp_threads_wait_passively_unless_the_user_says_otherwise():
    """riskrl.base.jit sets OMP_WAIT_POLICY=passive before any parallel kernel runs (active
    waiting costs ~8-16 ms a parallel region on busy cores); a user's own setting is kept."""
    import os

    code = "import os, riskrl.base.jit; print(os.environ['OMP_WAIT_POLICY'])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert got.stdout.strip() == "passive"
    env["OMP_WAIT_POLICY"] = "active"
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert got.stdout.strip() == "active"
