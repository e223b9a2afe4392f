"""Kernels run in chunks (for progress display) give bit-identical results whatever the chunking."""

from __future__ import annotations

import numpy as np
import pytest

from riskrl.algorithms.common import RewardSpec, TDSpec, TrainSpec
from riskrl.algorithms.mc import mc_continuous, mc_grid
from riskrl.algorithms.q_learning import q_learning
from riskrl.algorithms.sarsa import sarsa
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_continuous, td_grid
from riskrl.base import rng
from riskrl.base.config import load_experiment
from riskrl.worlds import world_of
from tests.conftest import PAPER_GRID, ROOT


class Fixed:
    """Chunks of a fixed size (the kernels round them up to the log interval)."""

    def __init__(self, size: int):
        self.size, self.calls = size, []

    def next(self, done: int, total: int) -> int:
        self.calls.append(done)
        return self.size


class Random:
    """Chunk sizes drawn at random (seed 7): any chunking must give the same bytes."""

    def __init__(self):
        self.rng = np.random.default_rng(7)

    def next(self, done: int, total: int) -> int:
        return int(self.rng.integers(1, max(2, total // 3)))


CHUNKERS = [lambda: Fixed(1), lambda: Fixed(700), Random]


def _equal(a, b):
    for x, y in zip(a, b, strict=True):
        if isinstance(x, tuple):
            _equal(x, y)
        else:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("make", CHUNKERS)
def test_grid_kernels_do_not_depend_on_the_chunking(make):
    exp = load_experiment(PAPER_GRID, ["train.log_every=50"])
    model = world_of(exp).model
    values = schedule_values(exp.train.schedule, 3000)
    streams = rng.stream_states(0, np.arange(3), rng.PHASE_TRAIN)
    rewards, settings = RewardSpec(1.0, 0.5 + 4.75), TrainSpec(1.0, 1000, 50)  # non-integer returns
    etas = np.array([15.0, 50.0, 30.0])
    one = q_learning(model, rewards, etas, values, values, settings, streams)
    chunked = q_learning(model, rewards, etas, values, values, settings, streams, chunker=make())
    _equal(one, chunked)
    policy = one[0].argmax(axis=2)
    td = TDSpec(100, True, 50)
    etas3 = np.array([15.0, 50.0, 15.0])
    _equal(
        td_grid(model, policy, values, td, streams),
        td_grid(model, policy, values, td, streams, group=etas3, chunker=make()),
    )
    rewards = RewardSpec(0.3, 5.0)  # a travel return that is not an integer: sums must keep order
    _equal(
        mc_grid(model, policy, rewards, 3000, 100, streams),
        mc_grid(model, policy, rewards, 3000, 100, streams, group=etas3, chunker=make()),
    )


@pytest.mark.parametrize("make", CHUNKERS)
def test_continuous_kernels_do_not_depend_on_the_chunking(make):
    """Including a run that diverges part way (max_weight small) and must stay stopped."""
    exp = load_experiment(ROOT / "experiments" / "quick-continuous.yaml")
    world = world_of(exp)
    values = schedule_values(exp.train.schedule, 1500)
    streams = rng.stream_states(0, np.arange(3), rng.PHASE_TRAIN)
    rewards, etas = RewardSpec(1.0, 5.0), np.array([15.0, 70.0, 400.0])
    for max_weight in (1e6, 60.0):  # 60: the eta = 400 run diverges
        settings = TrainSpec(1.0, 1000, 50, max_weight)
        one = sarsa(world.model, world.spec, rewards, etas, values, values, settings, streams)
        chunked = sarsa(world.model, world.spec, rewards, etas, values, values, settings, streams, make())
        _equal(one, chunked)
        assert one[2].any() == (max_weight == 60.0)  # the divergence branch is exercised
    w = one[0]
    for max_weight in (1e6, 0.5):  # 0.5: value weights run away, TD stops those runs
        td = TDSpec(100, True, 50, max_weight)
        one_td = td_continuous(world.model, world.spec, w, values, td, streams)
        _equal(one_td, td_continuous(world.model, world.spec, w, values, td, streams, chunker=make()))
        assert one_td[3].any() == (max_weight == 0.5)
    _equal(
        mc_continuous(world.model, world.spec, w, RewardSpec(0.3, 5.0), 1500, 100, streams),
        mc_continuous(world.model, world.spec, w, RewardSpec(0.3, 5.0), 1500, 100, streams, chunker=make()),
    )


def test_a_fixed_chunker_is_asked_before_every_chunk():
    exp = load_experiment(PAPER_GRID, ["train.log_every=100"])
    model = world_of(exp).model
    values = schedule_values(exp.train.schedule, 1000)
    streams = rng.stream_states(0, np.arange(1), rng.PHASE_TRAIN)
    chunker = Fixed(250)  # rounded up to 300: a multiple of log_every
    q_learning(model, RewardSpec(1.0, 5.0), np.array([15.0]), values, values, TrainSpec(1.0, 1000, 100),
               streams, chunker)  # fmt: skip
    assert chunker.calls == [0, 300, 600, 900, 1000]
