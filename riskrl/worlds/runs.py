"""What a world's commands return: the runs an array holds and the results of training and
risk estimation (the arrays the run directory's files are written from)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from riskrl.algorithms.common import OUTCOMES, EpisodeLog
from riskrl.algorithms.mc import MCCounts
from riskrl.algorithms.multipliers import last_trained_eta
from riskrl.base import rng as rngmod
from riskrl.base.stats import wilson_interval


@dataclass
class Runs:
    """Which (group, seed) pairs an array's first axis holds.

    A group is one eta of ``rewards.eta`` (``key == "eta"``) or, for an experiment with a
    ``constraint`` section, one Delta (``key == "delta"``; each run then learns its own eta).
    """

    groups: np.ndarray  # (E,) the eta or Delta of each group
    seeds: np.ndarray  # (N,) seed indices
    key: str = "eta"

    @property
    def n(self) -> int:
        return len(self.groups) * len(self.seeds)

    @property
    def etas(self) -> np.ndarray:
        """(E,) the fixed etas; ValueError for runs keyed by Delta (their eta is learned)."""
        if self.key != "eta":
            raise ValueError(f"runs keyed by {self.key} have no fixed eta")
        return self.groups

    @property
    def eta(self) -> np.ndarray:
        """(R,) the fixed eta of each run (see ``etas``)."""
        return np.repeat(self.etas, len(self.seeds))

    @property
    def group(self) -> np.ndarray:
        """(R,) the group value (eta or Delta) of each run."""
        return np.repeat(self.groups, len(self.seeds))

    @property
    def seed(self) -> np.ndarray:
        """(R,) seed index of each run."""
        return np.tile(self.seeds, len(self.groups))

    def streams(self, master: int, phase: int, part: tuple[int, ...] = ()) -> np.ndarray:
        """(R, 4) SFC64 states: run r gets seed[r]'s stream of ``phase`` (shared across groups)."""
        per_seed = rngmod.stream_states(master, self.seeds, phase, part)
        return np.tile(per_seed, (len(self.groups), 1))

    def first(self) -> Runs:
        """The first run alone (the one-episode call that loads a kernel)."""
        return Runs(self.groups[:1], self.seeds[:1], self.key)

    def describe(self, mask: np.ndarray) -> str:
        """``eta=15 seeds [0, 3]; eta=50 seeds [1]``: the runs selected by ``mask``."""
        parts = []
        for value in self.groups:
            seeds = self.seed[mask & (self.group == value)]
            if seeds.size:
                parts.append(f"{self.key}={value:g} seeds {seeds.tolist()}")
        return "; ".join(parts)


@dataclass
class OnlineLog:
    """What an online multiplier did in each run (``algorithms.multipliers``), U updates."""

    episode: np.ndarray  # (U,) the training episode that ends each chunk
    eta: np.ndarray  # (R, U) eta used in each chunk
    fail_frac: np.ndarray  # (R, U) the chunk's failure fraction (the cost signal)
    p_fail: np.ndarray  # (R, U) P_fail of the greedy policy after each chunk (``track_label``)
    final_eta: np.ndarray  # (R,) eta after the last update (where the multiplier would go on)
    snapshots: np.ndarray  # (R, K, ...) policies after the last K chunks
    mixture: dict[str, np.ndarray]  # worlds.training.mixture_values of the snapshots: name -> (R,)
    eta_star: np.ndarray  # (E,) the constrained optimum's multiplier per Delta (NaN: unknown)
    j_star: np.ndarray  # (E,) the constrained optimum's travel return per Delta (NaN: unknown)
    track_label: str = ""  # how ``p_fail`` was computed

    @property
    def last_eta(self) -> np.ndarray:
        """(R,) the eta of each run's last chunk with episodes: the one its final policy was
        trained at (a run that diverged stopped in an earlier chunk than the others)."""
        return last_trained_eta(self.eta, self.fail_frac)


@dataclass
class TrainResult:
    runs: Runs
    params: np.ndarray  # what the learner learned: (R, S, A) Q tables or (R, A, F) weights
    policy: np.ndarray  # what the world acts on (see the module docstring)
    start_action: np.ndarray  # (R,)
    log: EpisodeLog
    diverged: np.ndarray  # (R,) bool
    env_steps: int
    kernel_seconds: float  # the kernel's execution only
    load_seconds: float = 0.0  # loading (or compiling) the kernel from the JIT cache
    online: OnlineLog | None = None  # constrained experiments: the multiplier's log
    action_names: tuple[str, ...] = ()  # the world's, to name start_action

    def single(self, row: int) -> TrainResult:
        """The TrainResult of one run (one eta, one seed)."""
        sl = slice(row, row + 1)
        n = len(self.runs.seeds)
        return TrainResult(
            runs=Runs(self.runs.groups, self.runs.seeds[sl], self.runs.key),
            params=self.params[sl],
            policy=self.policy[sl],
            start_action=self.start_action[sl],
            log=EpisodeLog(*(a[sl] for a in self.log)),
            diverged=self.diverged[sl],
            env_steps=int(self.log.steps[row].sum()) if self.log.steps.size else self.env_steps // n,
            kernel_seconds=self.kernel_seconds / n,
            action_names=self.action_names,
        )


@dataclass
class RiskResult:
    runs: Runs
    start_action: np.ndarray  # (R,)
    td_trace: np.ndarray | None = None  # (R, L) V(I) after each block
    p_fail_td: np.ndarray | None = None  # (R,)
    mc: MCCounts | None = None
    exact: dict[str, np.ndarray] | None = None  # name -> (R,)
    env_steps: int = 0
    kernel_seconds: float = 0.0  # the kernels' execution only
    load_seconds: float = 0.0  # loading (or compiling) them from the JIT cache
    methods: list[str] = field(default_factory=list)
    diverged: np.ndarray | None = None  # (R,) bool, training diverged (worlds whose learner can)

    def timed(self, kernel: Callable, *args, **kwargs):
        """Call a kernel wrapper, adding its wall time to ``kernel_seconds``; returns its result."""
        t0 = time.perf_counter()
        out = kernel(*args, **kwargs)
        self.kernel_seconds += time.perf_counter() - t0
        return out

    def loaded(self, kernel: Callable, *args, **kwargs) -> None:
        """Call a kernel wrapper on a tiny problem of the same types first, adding its wall time
        to ``load_seconds``: the JIT cache is loaded there, so ``kernel_seconds`` is execution."""
        t0 = time.perf_counter()
        kernel(*args, **kwargs)
        self.load_seconds += time.perf_counter() - t0

    def mc_table(self, confidence: float = 0.95) -> dict[str, np.ndarray]:
        return mc_table(self.mc, confidence)


def mc_table(mc: MCCounts, confidence: float = 0.95) -> dict[str, np.ndarray]:
    """Monte Carlo columns of risk_summary.csv from the counts (Wilson interval on P_fail)."""
    n = mc.episodes
    fail = mc.counts[:, 1]
    low, high = wilson_interval(fail, n, confidence)
    return {
        "p_fail_mc": fail / n,
        "p_fail_mc_low": low,
        "p_fail_mc_high": high,
        "p_timeout_mc": mc.counts[:, 2] / n,
        "mc_episodes": n,
        "travel_return_mc": mc.travel[:, 0] / n,
        "steps_mc": mc.steps / n,
    }


def outcome_fractions(log: EpisodeLog) -> dict[str, np.ndarray]:
    """(R, L) fractions of each outcome per logged block."""
    n = log.counts.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):  # empty blocks after a divergence: NaN
        return {f"{name}_frac": log.counts[:, :, i] / n for i, name in enumerate(OUTCOMES)}
