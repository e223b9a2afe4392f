"""riskrl.base.rng against NumPy's SFC64 (bit for bit) and the normal sampler statistically."""

import numpy as np
import pytest
from scipy import stats

from riskrl.base import rng


def _numpy_gen(master, seed, phase):
    return np.random.Generator(np.random.SFC64(rng.seed_sequence(master, seed, phase)))


@pytest.mark.parametrize("master,seed,phase", [(0, 0, 0), (12345, 7, 2), (2**40 + 1, 999, 1)])
def test_raw_and_uniform_match_numpy_sfc64(master, seed, phase):
    state = rng.stream_states(master, [seed], phase)[0]
    bitgen = np.random.SFC64(rng.seed_sequence(master, seed, phase))
    expected = bitgen.random_raw(1000)
    got = np.array([rng.next_u64(state) for _ in range(1000)], dtype=np.uint64)
    np.testing.assert_array_equal(got, expected)
    gen = _numpy_gen(master, seed, phase)
    state = rng.stream_states(master, [seed], phase)[0]
    np.testing.assert_array_equal([rng.uniform(state) for _ in range(1000)], gen.random(1000))


def test_streams_depend_only_on_seed_index():
    alone = rng.stream_states(5, [3], 0)
    inside = rng.stream_states(5, range(10), 0)
    np.testing.assert_array_equal(alone[0], inside[3])
    assert not np.array_equal(inside[0], inside[1])
    assert not np.array_equal(rng.stream_states(5, [3], 1)[0], alone[0])


def test_normal_pair_is_standard_normal():
    """Seed 0, n = 200,000 pairs; KS p-value > 1e-3, |mean| < 0.01, |var - 1| < 0.015, |corr| < 0.01."""
    state = rng.stream_states(0, [0], 0)[0]
    pairs = np.array([rng.normal_pair(state) for _ in range(200_000)])
    for col in (0, 1):
        x = pairs[:, col]
        assert abs(x.mean()) < 0.01
        assert abs(x.var() - 1.0) < 0.015
        assert stats.kstest(x, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(pairs.T)[0, 1]) < 0.01


def test_stream_states_are_numpys_seedsequence_and_sfc64_bit_for_bit():
    """``stream_states`` hashes SeedSequence in its own kernel: against NumPy's objects for 300
    random (master, seed index, phase, part) draws (seed 0) -- masters of 1 to 5 uint32 words,
    seed indices up to 2**32 - 1 and beyond (NumPy's path), parts of 0-3 words."""
    gen = np.random.default_rng(0)
    for _ in range(300):
        master = int(gen.integers(0, 2**63)) >> int(gen.integers(0, 63))
        if gen.random() < 0.2:
            master = master * 2**70 + 1
        seeds = gen.integers(0, 2**32, size=3).tolist() + [0, 2**32 + int(gen.integers(0, 9))]
        phase = int(gen.integers(0, 8))
        part = tuple(int(x) for x in gen.integers(0, 2**32, size=int(gen.integers(0, 4))))
        want = [
            np.random.SFC64(rng.seed_sequence(master, s, phase, part)).state["state"]["state"] for s in seeds
        ]
        assert (rng.stream_states(master, seeds, phase, part) == np.array(want, dtype=np.uint64)).all()
        assert (
            rng.stream_states(master, seeds[:3], phase, part) == np.array(want[:3], dtype=np.uint64)
        ).all()
