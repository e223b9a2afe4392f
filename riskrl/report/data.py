"""Report data: a run directory read once, and the quantities the figures and tables show.

Everything here is computation (no plotting): seed bands of the logged curves, greedy-policy
agreement across seeds, noise-free and noisy rollouts of the saved policies, exact references.
Runs are flattened eta-major as everywhere in riskrl: run ``r = e * N + i``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from riskrl import io
from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT, OUTCOMES
from riskrl.base import rng as rngmod
from riskrl.base.config import Experiment
from riskrl.report import figures as F
from riskrl.worlds import Runs, World, world_of

ESTIMATE_RISK = "riskrl estimate-risk {run}"
N_TRAJECTORIES = 100


@dataclass(frozen=True)
class Missing:
    """A file (or module) a figure needs and the command that makes it."""

    what: str
    command: str


class MissingInput(Exception):
    def __init__(self, missing: Missing):
        super().__init__(missing.what)
        self.missing = missing


@dataclass
class RunData:
    """The files of one run directory (None where absent)."""

    path: Path
    exp: Experiment
    world: World
    runs: Runs | None = None
    train: pd.DataFrame | None = None  # train.csv
    risk: pd.DataFrame | None = None  # risk.csv (TD traces)
    risk_summary: pd.DataFrame | None = None  # risk_summary.csv
    policy: np.ndarray | None = None  # each run's policy (what the world acts on)
    params: np.ndarray | None = None  # what the learner learned (Q tables or weights)
    diverged: np.ndarray | None = None  # (R,) bool
    multiplier: pd.DataFrame | None = None  # multiplier.csv (constrained runs)
    multiplier_summary: pd.DataFrame | None = None  # multiplier_summary.csv (constrained runs)
    missing: list[Missing] = field(default_factory=list)
    progress: Callable[[str], None] | None = None  # a line per slow step of a figure (the CLI's)

    @property
    def key(self) -> str:
        """The column that tells the run groups apart: ``eta``, or ``delta`` (constrained)."""
        return self.exp.run_key

    @property
    def groups(self) -> np.ndarray:
        """(E,) the eta (or Delta) of each run group."""
        return np.asarray(self.exp.run_groups, dtype=float)

    @property
    def symbol(self) -> str:
        """η or Δ."""
        return "η" if self.key == "eta" else "Δ"

    def label(self, value: float) -> str:
        """``η = 15`` or ``Δ = 0.4``: how a figure names a group."""
        return F.group_label(self.key, value)

    def frame(self, df: pd.DataFrame, value: float) -> pd.DataFrame:
        """The rows of ``df`` of one group."""
        return df[np.isclose(df[self.key].to_numpy(float), value)]

    @property
    def n_seeds(self) -> int:
        return len(self.runs.seeds) if self.runs is not None else self.exp.train.seeds

    @functools.cached_property
    def optimal(self) -> dict:
        """``World.optimal_at_start()`` (per eta: Q*(I, .) and the optimal P_fail), computed once
        for every figure and table of the report."""
        return self.world.optimal_at_start()

    def need(self, name: str):
        """The attribute ``name``, or raise MissingInput naming the file and command."""
        value = getattr(self, name)
        if value is None:
            raise MissingInput(_MISSING[name](self))
        return value

    def rows(self, eta_index: int) -> slice:
        """Runs of one group (group-major flattening)."""
        n = self.n_seeds
        return slice(eta_index * n, (eta_index + 1) * n)


_MISSING = {
    "train": lambda d: Missing(io.TRAIN_CSV, f"riskrl train EXPERIMENT --out {d.path} --force"),
    "runs": lambda d: Missing(d.world.params_file, f"riskrl train EXPERIMENT --out {d.path} --force"),
    "params": lambda d: Missing(d.world.params_file, f"riskrl train EXPERIMENT --out {d.path} --force"),
    "policy": lambda d: Missing(d.world.params_file, f"riskrl train EXPERIMENT --out {d.path} --force"),
    "risk": lambda d: Missing(io.RISK_CSV, ESTIMATE_RISK.format(run=d.path)),
    "multiplier": lambda d: Missing(io.MULTIPLIER_CSV, f"riskrl train EXPERIMENT --out {d.path} --force"),
    "risk_summary": lambda d: Missing(io.RISK_SUMMARY_CSV, ESTIMATE_RISK.format(run=d.path)),
}


def load_run(path: Path | str) -> RunData:
    """Read a run directory; absent phases are recorded in ``missing``, never an error.

    Raises io.RunDirError / ConfigError when ``path`` is not a run directory at all.
    """
    path = io.check_run_dir(Path(path))
    exp = io.read_config(path)
    world = world_of(exp)
    data = RunData(path, exp, world)
    data.train = io.read_csv(path, io.TRAIN_CSV)
    _check_groups(path, exp, data.train, io.TRAIN_CSV)
    try:
        data.runs = io.read_runs(path, world)
        data.params = io.read_params(path, world)
        data.diverged = io.read_diverged(path, world)
        data.policy = world.policy_from_params(data.params)
    except io.RunDirError:
        data.runs = data.params = None
    data.risk = io.read_csv(path, io.RISK_CSV)
    data.risk_summary = io.read_csv(path, io.RISK_SUMMARY_CSV)
    _check_groups(path, exp, data.risk, io.RISK_CSV)
    _check_groups(path, exp, data.risk_summary, io.RISK_SUMMARY_CSV)
    data.multiplier = io.read_csv(path, io.MULTIPLIER_CSV)
    data.multiplier_summary = io.read_csv(path, io.MULTIPLIER_SUMMARY_CSV)
    _check_groups(path, exp, data.multiplier, io.MULTIPLIER_CSV)
    _check_groups(path, exp, data.multiplier_summary, io.MULTIPLIER_SUMMARY_CSV)
    for name in ("train", "runs", "policy", "risk", "risk_summary"):
        if getattr(data, name) is None:
            m = _MISSING[name](data)
            if m not in data.missing:
                data.missing.append(m)
    return data


def _check_groups(path: Path, exp: Experiment, df: pd.DataFrame | None, name: str) -> None:
    """Raise io.RunDirError naming ``name`` when it lacks an eta (or Delta) of config.yaml (a
    stale file)."""
    if df is None:
        return
    key = exp.run_key
    if key not in df:
        raise io.RunDirError(
            f"{path / name}: no {key} column; remake it with `riskrl train` / `estimate-risk`"
        )
    have = np.unique(df[key].to_numpy(float))
    absent = [float(e) for e in exp.run_groups if not np.isclose(have, float(e)).any()]
    if absent:
        values = ", ".join(f"{e:g}" for e in absent)
        raise io.RunDirError(
            f"{path / name}: no rows for {key} = {values} of {io.CONFIG}; the file is from another "
            "configuration: remake it (`riskrl train` / `riskrl estimate-risk`)"
        )


# --------------------------------------------------------------------------------------------
# Curves over episodes


def seed_band(df: pd.DataFrame, column: str, key: str = "eta") -> pd.DataFrame:
    """Mean and sd over seeds of ``column`` at each (group, episode); ``key`` names the group
    column (``eta``, or ``delta`` for constrained runs).

    df: long table with columns ``key``, seed, episode, ``column``. Returns columns ``key``,
    episode, mean, sd (ddof=1; 0 for a single seed), n (seeds with a finite value).
    """
    g = df.groupby([key, "episode"])[column]
    out = pd.DataFrame({"mean": g.mean(), "sd": g.std(ddof=1), "n": g.count()}).reset_index()
    out["sd"] = out["sd"].fillna(0.0)
    return out


def final_values(train: pd.DataFrame, column: str, key: str = "eta") -> pd.DataFrame:
    """Each (group, seed)'s last finite value of ``column`` (diverged runs stop early)."""
    finite = train[np.isfinite(train[column])]
    last = finite.sort_values("episode").groupby([key, "seed"], as_index=False).last()
    return last[[key, "seed", column]]


# --------------------------------------------------------------------------------------------
# Grid geometry and policies


def policy_agreement(policy: np.ndarray, n_actions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Majority action per state over seeds and how many seeds choose it.

    policy: (N, S) actions of one eta's seeds. Returns (S,) majority action (ties to the lowest
    index) and (S,) count.
    """
    counts = np.stack([(policy == a).sum(axis=0) for a in range(n_actions)], axis=1)
    majority = counts.argmax(axis=1)
    return majority, counts[np.arange(counts.shape[0]), majority]


@dataclass
class NoiseFreePath:
    cells: np.ndarray  # (T, 2) row, col (grid) or (T, 2) x, y (continuous)
    outcome: int
    seeds: list[int]  # seed indices following it


def distinct_paths(paths: list[tuple[np.ndarray, int]], seeds: np.ndarray) -> list[NoiseFreePath]:
    """Group equal noise-free paths; most common first."""
    groups: dict[bytes, NoiseFreePath] = {}
    for (cells, outcome), seed in zip(paths, seeds, strict=True):
        key = np.round(cells, 9).tobytes()
        if key not in groups:
            groups[key] = NoiseFreePath(cells, outcome, [])
        groups[key].seeds.append(int(seed))
    return sorted(groups.values(), key=lambda p: -len(p.seeds))


def trajectory_split(n_total: int, n_seeds: int) -> np.ndarray:
    """How many of ``n_total`` sampled trajectories each seed contributes (as equal as possible)."""
    return np.array([n_total // n_seeds + (i < n_total % n_seeds) for i in range(n_seeds)])


@dataclass
class Trajectories:
    """Noisy episodes of one eta's greedy policies, from every seed."""

    points: list[np.ndarray]  # each (T_j, 2): (row, col) for grids, (x, y) for continuous
    outcomes: np.ndarray  # (n,) OUTCOME_GOAL / OUTCOME_FAIL / OUTCOME_TIMEOUT
    seeds: np.ndarray  # (n,) seed index of each

    def counts(self) -> dict[str, int]:
        return {name: int((self.outcomes == k).sum()) for k, name in enumerate(OUTCOMES)}


def split_trajectories(
    data: RunData,
    runs: Runs,
    eta_index: int,
    n_total: int,
    sample: Callable[[int, int, np.ndarray], tuple[list[np.ndarray], np.ndarray]],
) -> Trajectories:
    """``n_total`` episodes of eta's runs, ``trajectory_split`` over seeds.

    ``sample(r, k, stream)`` gives run r's k episodes (points, outcomes) from seed i's
    PHASE_VALIDATE stream (independent of training, TD and MC).
    """
    streams = rngmod.stream_states(data.exp.train.seed, runs.seeds, rngmod.PHASE_VALIDATE)
    pts, outs, seeds = [], [], []
    rows = range(*data.rows(eta_index).indices(runs.n))
    for i, (r, k) in enumerate(zip(rows, trajectory_split(n_total, len(runs.seeds)), strict=True)):
        if k == 0:
            continue
        points, outcomes = sample(r, int(k), streams[i])
        pts += points
        outs.append(np.asarray(outcomes))
        seeds.extend([int(runs.seeds[i])] * int(k))
    return Trajectories(pts, np.concatenate(outs), np.array(seeds))


def start_actions(data: RunData) -> np.ndarray | None:
    """(R,) greedy action name at I of each run (risk_summary, else the saved policy)."""
    if data.risk_summary is not None and "start_action" in data.risk_summary:
        rs = data.risk_summary
        if data.runs is None:
            return rs["start_action"].to_numpy(dtype=str)
        col = data.key
        key = {(float(e), int(s)): a for e, s, a in zip(rs[col], rs["seed"], rs["start_action"], strict=True)}
        return np.array(
            [key[(float(e), int(s))] for e, s in zip(data.runs.group, data.runs.seed, strict=True)]
        )
    if data.policy is not None:
        return np.asarray(data.world.action_names)[data.world.start_actions(data.policy)]
    return None


__all__ = [
    "OUTCOME_FAIL",
    "OUTCOME_GOAL",
    "OUTCOME_TIMEOUT",
    "Missing",
    "MissingInput",
    "RunData",
    "Trajectories",
    "distinct_paths",
    "final_values",
    "load_run",
    "policy_agreement",
    "seed_band",
    "split_trajectories",
    "start_actions",
    "trajectory_split",
]
