"""The memory guard: an oversized run is refused before anything is allocated or written."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from riskrl.base.config import load_experiment
from riskrl.base.resources import ResourceError, check_memory
from riskrl.worlds import world_of
from tests.conftest import PAPER_GRID, ROOT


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
    needs = world.memory_needs()
    runs = len(paper_grid.rewards.eta) * paper_grid.train.seeds
    assert needs["params"] == 2 * runs * 64 * 4 * 8
    finer = world_of(load_experiment(PAPER_GRID, ["train.log_every=10"])).memory_needs()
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
