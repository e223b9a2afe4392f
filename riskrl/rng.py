"""Per-run random streams for Numba kernels.

Each run (one eta, one seed) owns an SFC64 generator whose 4-word state is a row of a
``uint64`` array; kernels advance it in place. The generator is NumPy's SFC64, bit for bit, so
``tests/test_rng.py`` checks it against ``numpy.random.SFC64`` -- an independent truth.

Streams derive from the master seed with ``numpy.random.SeedSequence``: seed ``i`` of phase
``p`` uses ``SeedSequence(master, spawn_key=(i, p))``. Seed ``i`` therefore gets the same stream
whether 1 or 1000 seeds run, on 1 thread or many, and every eta of a run shares it (common random
numbers make the etas directly comparable).
"""

from __future__ import annotations

import math

import numpy as np

from riskrl._numba import jit

# Phases of a run, each with its own independent stream per seed.
PHASE_TRAIN = 0
PHASE_TD = 1
PHASE_MC = 2
PHASE_VALIDATE = 3
PHASE_SEARCH = 4  # tune-eta: search-time rollouts (never used to certify)

_U11 = np.uint64(11)
_U3 = np.uint64(3)
_U24 = np.uint64(24)
_U40 = np.uint64(40)
_U1 = np.uint64(1)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def seed_sequence(master: int, seed: int, phase: int) -> np.random.SeedSequence:
    """The SeedSequence of seed index ``seed`` in ``phase``."""
    return np.random.SeedSequence(master, spawn_key=(seed, phase))


def stream_states(master: int, seeds: np.ndarray | range, phase: int) -> np.ndarray:
    """Initial SFC64 states, shape ``(len(seeds), 4)`` uint64, one row per seed index."""
    out = np.empty((len(seeds), 4), dtype=np.uint64)
    for row, i in enumerate(seeds):
        bitgen = np.random.SFC64(seed_sequence(master, int(i), phase))
        out[row] = bitgen.state["state"]["state"]
    return out


def seed_fingerprint(master: int, seed: int) -> int:
    """A 64-bit integer that identifies seed ``seed``'s streams (recorded in the manifest)."""
    return int(np.random.SeedSequence(master, spawn_key=(seed,)).generate_state(1, np.uint64)[0])


@jit
def advance(rs):
    """One SFC64 step on a state held in registers: ``(a, b, c, w) -> (new state, output)``.

    Hot kernels keep their run's state as a local tuple (``load``/``store``), which lets LLVM
    keep it in registers instead of re-reading memory after every table write.
    """
    a, b, c, w = rs
    tmp = a + b + w
    return (b ^ (b >> _U11), c + (c << _U3), ((c << _U24) | (c >> _U40)) + tmp, w + _U1), tmp


@jit
def load(rng, r):
    """Row r of a (R, 4) state array as a register tuple."""
    return (rng[r, 0], rng[r, 1], rng[r, 2], rng[r, 3])


@jit
def store(rng, r, rs):
    rng[r, 0], rng[r, 1], rng[r, 2], rng[r, 3] = rs


@jit
def draw(rs):
    """``(new state, u)`` with u in [0, 1): the tuple form of ``uniform``, same numbers."""
    rs, x = advance(rs)
    return rs, np.float64(x >> _U11) * _TO_UNIT


@jit
def next_u64(state):
    """Advance an SFC64 state (uint64[4] array) in place and return the next 64-bit output."""
    rs, out = advance((state[0], state[1], state[2], state[3]))
    state[0], state[1], state[2], state[3] = rs
    return out


@jit
def uniform(state):
    """A double in [0, 1), exactly ``numpy.random.Generator(SFC64).random()``."""
    return np.float64(next_u64(state) >> _U11) * _TO_UNIT


@jit
def normal_pair(state):
    """Two independent standard normals by the Box-Muller transform (two uniforms).

    ``1 - u`` lies in (0, 1], so the logarithm is always finite.
    """
    u1 = 1.0 - uniform(state)
    u2 = uniform(state)
    r = math.sqrt(-2.0 * math.log(u1))
    theta = 2.0 * math.pi * u2
    return r * math.cos(theta), r * math.sin(theta)
