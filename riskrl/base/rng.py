"""Per-run random streams for Numba kernels.

Each run (one eta, one seed) owns an SFC64 generator whose 4-word state is a row of a
``uint64`` array; kernels advance it in place. The generator is NumPy's SFC64, bit for bit, so
``tests/test_rng.py`` checks it against ``numpy.random.SFC64`` -- an independent truth.

Streams derive from the master seed with ``numpy.random.SeedSequence``: seed ``i`` of phase
``p`` uses ``SeedSequence(master, spawn_key=(i, p))``. Seed ``i`` therefore gets the same stream
whether 1 or 1000 seeds run, on 1 thread or many, and every eta of a run shares it (common random
numbers make the etas directly comparable). A content (a policy ``riskrl evaluate`` judges)
gets streams of its own through a seed index derived from its hash (``content_seed``).
"""

from __future__ import annotations

import math

import numpy as np

from riskrl.base.jit import jit

# Phases of a run, each with its own independent stream per seed.
PHASE_TRAIN = 0
PHASE_TD = 1
PHASE_MC = 2
PHASE_VALIDATE = 3
PHASE_SEARCH = 4  # tune-eta: search-time rollouts (never used to certify)
PHASE_TRACK = 5  # online multipliers: rollouts of each update's greedy policy (one stream per update)
PHASE_JUDGE = 6  # riskrl benchmark: Monte Carlo judging of a returned policy (never seen by a method)

_U11 = np.uint64(11)
_U3 = np.uint64(3)
_U24 = np.uint64(24)
_U40 = np.uint64(40)
_U1 = np.uint64(1)
_U255 = np.uint64(255)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def seed_sequence(master: int, seed: int, phase: int, part: tuple[int, ...] = ()) -> np.random.SeedSequence:
    """The SeedSequence of seed index ``seed`` in ``phase`` (``part``: a sub-stream of it,
    e.g. one per multiplier update)."""
    return np.random.SeedSequence(master, spawn_key=(seed, phase, *part))


# Seed indices of content-derived streams (``content_seed``) start here; runs' seed indices lie below.
CONTENT_SEEDS = 1 << 62


def content_seed(digest: bytes) -> int:
    """The seed index of a content's own streams (``riskrl evaluate``'s default: ``digest`` the
    SHA-256 of a policy): ``CONTENT_SEEDS`` plus the digest's first 62 bits. It is used as any
    seed index (``seed_sequence(master, content_seed(d), phase)``), fits an int64, never
    equals a run's seed index, and two different contents share it with probability 2**-62."""
    return CONTENT_SEEDS | (int.from_bytes(digest[:8], "big") >> 2)


def stream_states(
    master: int, seeds: np.ndarray | range, phase: int, part: tuple[int, ...] = ()
) -> np.ndarray:
    """Initial SFC64 states, shape ``(len(seeds), 4)`` uint64, one row per seed index."""
    out = np.empty((len(seeds), 4), dtype=np.uint64)
    for row, i in enumerate(seeds):
        bitgen = np.random.SFC64(seed_sequence(master, int(i), phase, part))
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


# --------------------------------------------------------------------------------------------
# Fast standard normals: a 256-layer ziggurat (Marsaglia & Tsang 2000, in the double-precision
# form of Doornik 2005) on the register-tuple state. One 64-bit draw per normal ~99% of the time:
# bits 0-7 pick the layer, bits 11-63 give u in [-1, 1). About 4x cheaper than Box-Muller,
# whose log, sqrt, sin and cos dominated the continuous world's step cost.

ZIG_LAYERS = 256
ZIG_R = 3.6541528853610088  # start of the tail for 256 layers


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray]:
    """Layer edges x (257,) (x[0] = V / f(R) for the base layer with the tail, x[256] = 0)
    and the ratios x[i + 1] / x[i] (256,) under which a point is inside layer i's rectangle."""
    f = lambda x: math.exp(-0.5 * x * x)  # noqa: E731
    area = ZIG_R * f(ZIG_R) + math.sqrt(math.pi / 2.0) * math.erfc(ZIG_R / math.sqrt(2.0))
    x = np.zeros(ZIG_LAYERS + 1)
    x[0] = area / f(ZIG_R)
    x[1] = ZIG_R
    for i in range(2, ZIG_LAYERS):
        x[i] = math.sqrt(-2.0 * math.log(area / x[i - 1] + f(x[i - 1])))
    return x, x[1:] / x[:-1]


ZIG_X, ZIG_RATIO = _ziggurat_tables()
# Both tables in one array for the kernels: ZIG[0] = x (257,), ZIG[1, :256] = ratios.
ZIG = np.stack([ZIG_X, np.append(ZIG_RATIO, 0.0)])


@jit
def normal_slow(rs, u, i, zig):
    """The rare cases of ``normal`` after the rectangle test failed for (u, layer i)."""
    while True:
        if i == 0:  # the tail beyond R (Marsaglia's method)
            while True:
                rs, u1 = draw(rs)
                rs, u2 = draw(rs)
                xt = math.log(1.0 - u1) / ZIG_R
                yt = math.log(1.0 - u2)
                if -2.0 * yt >= xt * xt:
                    return rs, (xt - ZIG_R) if u < 0.0 else (ZIG_R - xt)
        x = u * zig[0, i]  # the wedge of layer i: accept under the density
        f0 = math.exp(-0.5 * (zig[0, i] * zig[0, i] - x * x))
        f1 = math.exp(-0.5 * (zig[0, i + 1] * zig[0, i + 1] - x * x))
        rs, u3 = draw(rs)
        if f1 + u3 * (f0 - f1) < 1.0:
            return rs, x
        rs, bits = advance(rs)  # rejected: start over with a fresh draw
        i, u = zig_split(bits)
        if abs(u) < zig[1, i]:
            return rs, u * zig[0, i]


@jit
def zig_split(bits):
    """Layer index (bits 0-7) and u in [-1, 1) (bits 11-63) of one 64-bit draw, for ``normal``."""
    return np.int64(bits & _U255), 2.0 * (np.float64(bits >> _U11) * _TO_UNIT) - 1.0


@jit
def normal(rs, zig):
    """``(new state, z)`` with z ~ N(0, 1), on a register state; ``zig`` is ``ZIG``.

    The table is an argument (kernels bind ``zig = ZIG`` once, outside their loops): reading a
    global array inside a hot helper is slow in Numba. Hot kernels write this body out (draw,
    ``zig_split``, rectangle test, ``normal_slow`` otherwise): a call that passes an array costs
    reference counting, ~15 ns here, three times the fast path itself.
    """
    rs, bits = advance(rs)
    i, u = zig_split(bits)
    if abs(u) < zig[1, i]:
        return rs, u * zig[0, i]
    return normal_slow(rs, u, i, zig)
