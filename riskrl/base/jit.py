"""Numba options, set in one place.

Every kernel is compiled with ``cache=True`` (the JIT cache lives in ``__pycache__`` beside the
module) and ``fastmath=False``: risk estimates are compared against thresholds, so we keep IEEE
semantics. Parallel kernels use ``prange`` over independent (eta, seed) runs only.
"""

from __future__ import annotations

import numba

_OPTIONS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}


def jit(fn):
    """Serial kernel or helper (LLVM may inline it into callers)."""
    return numba.njit(**_OPTIONS)(fn)


def jit_parallel(fn):
    """Kernel parallel over runs with ``numba.prange``."""
    return numba.njit(parallel=True, **_OPTIONS)(fn)
