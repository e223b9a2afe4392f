"""Numba options, set in one place.

Every kernel is compiled with ``cache=True`` (the JIT cache lives in ``__pycache__`` beside the
module) and ``fastmath=False``: risk estimates are compared against thresholds, so we keep IEEE
semantics. Parallel kernels use ``prange`` over independent (eta, seed) runs only.
"""

from __future__ import annotations

import contextlib

import numba

_OPTIONS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}


def jit(fn):
    """Serial kernel or helper (LLVM may inline it into callers)."""
    return numba.njit(**_OPTIONS)(fn)


def jit_parallel(fn):
    """Kernel parallel over runs with ``numba.prange``."""
    return numba.njit(parallel=True, **_OPTIONS)(fn)


@contextlib.contextmanager
def one_run_per_chunk():
    """Schedule the next parallel kernel's ``prange`` iterations one at a time.

    Runs differ in length (eta changes the route), so the default static split of the runs
    into one block per thread can leave a thread idle for most of the call. Results do not
    depend on the schedule: each run owns its outputs and its random stream.
    """
    previous = numba.set_parallel_chunksize(1)
    try:
        yield
    finally:
        numba.set_parallel_chunksize(previous)
