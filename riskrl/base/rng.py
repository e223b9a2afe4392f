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

from riskrl.base.jit import jit, jit_inline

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
    """Initial SFC64 states, shape ``(len(seeds), 4)`` uint64, one row per seed index: the
    state of ``numpy.random.SFC64(seed_sequence(master, i, phase, part))``, bit for bit.

    Computed by ``_seeded_states`` (SeedSequence's hash and SFC64's seeding in one kernel,
    ~0.1 us a stream instead of ~20 us through NumPy's objects: certify makes one stream per
    batch); spawn-key words of 2**32 or more take NumPy's own path.
    """
    keys = np.asarray(seeds, dtype=np.int64).reshape(-1)
    extra = [int(phase), *(int(x) for x in part)]
    if keys.size and (keys.min() < 0 or keys.max() >= 1 << 32 or min(extra) < 0 or max(extra) >= 1 << 32):
        out = np.empty((keys.size, 4), dtype=np.uint64)
        for row, i in enumerate(keys.tolist()):
            out[row] = np.random.SFC64(seed_sequence(master, i, phase, part)).state["state"]["state"]
        return out
    words = np.zeros((keys.size, 1 + len(extra)), dtype=np.uint64)
    words[:, 0] = keys.astype(np.uint64)
    words[:, 1:] = np.asarray(extra, dtype=np.uint64)
    return _seeded_states(_entropy_words(master), words)


def _entropy_words(master: int) -> np.ndarray:
    """The master seed as SeedSequence's uint32 words (least significant first; 0 -> [0]),
    padded with zeros to the pool size of 4, as SeedSequence does when a spawn key follows."""
    if master < 0:
        raise ValueError(f"seed: must be >= 0, got {master}")
    words = [0] if master == 0 else []
    while master > 0:
        words.append(master & _MASK32)
        master >>= 32
    words += [0] * (_POOL - len(words))
    return np.asarray(words, dtype=np.uint64)


# numpy.random.SeedSequence's constants (numpy/random/bit_generator.pyx; O'Neill's seed_seq).
_POOL = 4
_MASK32 = 0xFFFFFFFF
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715


@jit
def _seeded_states(run_words, keys):
    """SFC64 states (R, 4) uint64 from SeedSequence(entropy = run_words, spawn_key = keys[r]).

    The pool of 4 uint32 words is mixed from the entropy (run words, then the key's words) as
    SeedSequence's ``mix_entropy`` does, 3 uint64 words are drawn as its
    ``generate_state(3, uint64)`` does, and SFC64 seeds (a, b, c, 1) then discards 12 outputs.
    uint32 arithmetic is done in uint64 and masked to 32 bits after every product.
    """
    m32 = np.uint64(_MASK32)
    n_run, n_key = run_words.shape[0], keys.shape[1]
    out = np.empty((keys.shape[0], 4), dtype=np.uint64)
    entropy = np.empty(n_run + n_key, dtype=np.uint64)
    pool = np.empty(_POOL, dtype=np.uint64)
    for r in range(keys.shape[0]):
        entropy[:n_run] = run_words
        entropy[n_run:] = keys[r]
        h = np.uint64(_INIT_A)
        for i in range(_POOL):
            v = entropy[i] if i < entropy.shape[0] else np.uint64(0)
            v, h = _hashmix(v, h)
            pool[i] = v
        for i_src in range(_POOL):
            for i_dst in range(_POOL):
                if i_src != i_dst:
                    v, h = _hashmix(pool[i_src], h)
                    pool[i_dst] = _mix(pool[i_dst], v)
        for i_src in range(_POOL, entropy.shape[0]):
            for i_dst in range(_POOL):
                v, h = _hashmix(entropy[i_src], h)
                pool[i_dst] = _mix(pool[i_dst], v)
        hb = np.uint64(_INIT_B)
        half = np.empty(6, dtype=np.uint64)
        for i in range(6):
            v = pool[i % _POOL] ^ hb
            hb = (hb * np.uint64(_MULT_B)) & m32
            v = (v * hb) & m32
            half[i] = v ^ (v >> np.uint64(16))
        rs = (
            half[0] | (half[1] << np.uint64(32)),
            half[2] | (half[3] << np.uint64(32)),
            half[4] | (half[5] << np.uint64(32)),
            np.uint64(1),
        )
        for _ in range(12):
            rs, _x = advance(rs)
        store(out, r, rs)
    return out


@jit
def _hashmix(value, h):
    m32 = np.uint64(_MASK32)
    value = value ^ h
    h = (h * np.uint64(_MULT_A)) & m32
    value = (value * h) & m32
    return value ^ (value >> np.uint64(16)), h


@jit
def _mix(x, y):
    m32 = np.uint64(_MASK32)
    result = ((np.uint64(_MIX_L) * x) - (np.uint64(_MIX_R) * y)) & m32
    return result ^ (result >> np.uint64(16))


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


@jit_inline
def normal(rs, zig):
    """``(new state, z)`` with z ~ N(0, 1), on a register state; ``zig`` is ``ZIG``.

    The table is an argument (kernels bind ``zig = ZIG`` once, outside their loops): reading a
    global array inside a hot helper is slow in Numba. Inlined by Numba (``jit_inline``): a
    call that passes an array costs reference counting, ~15 ns here, three times the fast path
    itself; inlined, the kernels call it instead of writing its body out. ``normal_slow`` (the
    rare cases, ~1% of draws) stays a call.
    """
    rs, bits = advance(rs)
    i, u = zig_split(bits)
    if abs(u) < zig[1, i]:
        return rs, u * zig[0, i]
    return normal_slow(rs, u, i, zig)
