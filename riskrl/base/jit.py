"""Numba options, set in one place.

Every kernel is compiled with ``cache=True`` (the JIT cache lives in ``__pycache__`` beside the
module) and ``fastmath=False``: risk estimates are compared against thresholds, so we keep IEEE
semantics. Parallel kernels use ``prange`` over independent (eta, seed) runs only.

``OMP_WAIT_POLICY=passive`` unless the user set it: with the OpenMP threading layer's default
(active) wait, each parallel region costs ~8-16 ms on a machine whose cores are busy with other
work (the waiting threads spin against the one doing work), ~0.02 ms passive -- a certify of
100-episode batches spent most of its time there. It must be set before the OpenMP runtime
starts, i.e. before the first parallel kernel runs; it changes timing only, never results.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "passive")

import numba  # noqa: E402
from numba.extending import overload

_OPTIONS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}


def jit(fn):
    """Serial kernel or helper (LLVM may inline it into callers)."""
    return numba.njit(**_OPTIONS)(fn)


def jit_inline(fn):
    """Helper called in a hot loop: inlined into the caller by Numba itself (``inline="always"``).

    A call to a plain ``jit`` helper that takes arrays costs reference counting (~15-25 ns, as
    much as a grid step) unless LLVM happens to inline it; Numba-level inlining never leaves a
    call. Compile time of every caller grows with the helper's size: keep these small.
    """
    return numba.njit(inline="always", **_OPTIONS)(fn)


def overload_inline(py_func):
    """Type-dispatched helper: ``@overload_inline(f)`` on a function that receives the argument
    *types* and returns the implementation for them, inlined into the caller. Lets one kernel
    body compile to specialised code for differently shaped inputs (``envs.grid.slip_cdf``)."""
    return overload(py_func, inline="always", jit_options={"fastmath": False, "error_model": "numpy"})


def jit_parallel(fn):
    """Kernel parallel over runs with ``numba.prange``."""
    return numba.njit(parallel=True, **_OPTIONS)(fn)
