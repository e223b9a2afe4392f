"""The registry of online multiplier methods: each declared once, in ``METHODS``.

An entry holds the method's name (the value of ``constraint.method``, a benchmark method), the
gains it reads with their defaults and bounds (``base.config.Multiplier`` and
``algorithms.multipliers.MultiplierSpec`` are both built from them), its update rule and initial
state, and the gains named in figure titles. Nothing outside this module compares a method's
name (``tests/test_layout.py`` checks it).

The table sits in ``base`` because config validation reads it; the update rules are plain NumPy
on (R,) arrays, once per chunk of episodes, not kernels. The rules, the defaults and where they
come from are described in ``algorithms.multipliers``.

Adding a method: write its update rule (and, if its state starts differently, its initial
state) below and add one ``MultiplierMethod`` line to ``METHODS``; new gains are declared in its
``gains`` (they become keys of ``constraint:`` and of the benchmark's gains sections).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np


@dataclass(frozen=True)
class Gain:
    """One setting of a multiplier: its name, default and bounds (``ge`` / ``gt`` / ``lt``)."""

    name: str
    default: float | int
    ge: float | None = None
    gt: float | None = None
    lt: float | None = None

    @property
    def integer(self) -> bool:
        return isinstance(self.default, int)


class MultiplierState(NamedTuple):
    eta: np.ndarray  # (R,)
    integral: np.ndarray  # (R,) PID I
    p_error: np.ndarray  # (R,) PID EMA of the error
    cost_ema: np.ndarray  # (R,) PID EMA of the cost
    history: list  # the cost EMAs of the last d_delay updates (each (R,))


# spec: an ``algorithms.multipliers.MultiplierSpec`` (every gain of every method, by name).
Update = Callable[[Any, MultiplierState, np.ndarray, np.ndarray], MultiplierState]


def _state(spec: Any, n_runs: int, integral_from_eta: bool) -> MultiplierState:
    eta = np.full(n_runs, float(spec.eta_init))
    zeros = np.zeros(n_runs)
    integral = eta.copy() if integral_from_eta else zeros.copy()
    return MultiplierState(eta, integral, zeros.copy(), zeros.copy(), [])


def zero_state(spec: Any, n_runs: int) -> MultiplierState:
    """eta at ``eta_init``, everything else zero."""
    return _state(spec, n_runs, False)


def dual_update(spec: Any, state: MultiplierState, cost: np.ndarray, delta: np.ndarray) -> MultiplierState:
    """Dual ascent: ``eta <- clip(eta + lr * (c - Delta), 0, eta_max)``."""
    eta = np.clip(state.eta + spec.lr * (cost - delta), 0.0, spec.eta_max)
    return state._replace(eta=eta)


def pid_state(spec: Any, n_runs: int) -> MultiplierState:
    """The PID's integral starts at ``eta_init`` (eta = I while the error is zero)."""
    return _state(spec, n_runs, True)


def pid_update(spec: Any, state: MultiplierState, cost: np.ndarray, delta: np.ndarray) -> MultiplierState:
    """The PID Lagrangian (Stooke, Achiam & Abbeel 2020)."""
    error = cost - delta
    integral = np.maximum(0.0, state.integral + spec.ki * error)
    p_error = spec.ema * state.p_error + (1.0 - spec.ema) * error
    cost_ema = spec.ema * state.cost_ema + (1.0 - spec.ema) * cost
    history = [*state.history, cost_ema][-(spec.d_delay + 1) :]
    derivative = np.maximum(0.0, cost_ema - history[0])
    eta = np.clip(spec.kp * p_error + integral + spec.kd * derivative, 0.0, spec.eta_max)
    return MultiplierState(eta, integral, p_error, cost_ema, history)


@dataclass(frozen=True)
class MultiplierMethod:
    name: str
    gains: tuple[Gain, ...]  # the method's own settings, in config order
    update: Update
    initial: Callable[[Any, int], MultiplierState] = zero_state
    title_gains: tuple[str, ...] | None = None  # named in figure titles (default: all gains)

    def gains_text(self, gains: Any) -> str:
        """``lr = 5`` / ``kp = 20, ki = 2, kd = 0``: the figure title's part (``gains`` a config
        section or a spec)."""
        names = self.title_gains if self.title_gains is not None else [g.name for g in self.gains]
        return ", ".join(f"{n} = {getattr(gains, n):g}" for n in names)

    @property
    def rows(self) -> tuple[str, str]:
        """The benchmark's two rows: the last iterate and the snapshot mixture."""
        return self.name, f"{self.name}-mix"


# Settings every method has: these before the methods' gains, SHARED_TAIL after (config order).
SHARED_HEAD = (
    Gain("update_every", 1000, gt=0),
    Gain("eta_init", 0.0, ge=0.0),
    Gain("eta_max", 1000.0, gt=0.0),
)
SHARED_TAIL = (Gain("snapshots", 20, gt=0),)

PID_GAINS = (
    Gain("kp", 20.0, ge=0.0),
    Gain("ki", 2.0, ge=0.0),
    Gain("kd", 0.0, ge=0.0),
    Gain("ema", 0.95, ge=0.0, lt=1.0),  # weight of the old value in the EMAs
    Gain("d_delay", 10, gt=0),  # updates back for the derivative
)

# The registry: one line per method (the first is the default of constraint.method).
_METHODS = (
    MultiplierMethod("dual", (Gain("lr", 5.0, ge=0.0),), dual_update),
    MultiplierMethod("pid", PID_GAINS, pid_update, pid_state, title_gains=("kp", "ki", "kd")),
)
METHODS: dict[str, MultiplierMethod] = {m.name: m for m in _METHODS}
NAMES: tuple[str, ...] = tuple(METHODS)
DEFAULT = NAMES[0]


def all_gains() -> tuple[Gain, ...]:
    """Every setting, in config order: the shared head, each method's gains, the shared tail
    (a gain two methods share is declared by the first)."""
    out: dict[str, Gain] = {}
    for g in (*SHARED_HEAD, *(g for m in _METHODS for g in m.gains), *SHARED_TAIL):
        out.setdefault(g.name, g)
    return tuple(out.values())


def method_of(name: str) -> MultiplierMethod:
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown multiplier method {name!r}; choose from {', '.join(NAMES)}") from None
