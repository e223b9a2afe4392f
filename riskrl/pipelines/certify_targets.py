"""What ``riskrl certify`` rolls out, in batches: a riskrl world's policy or a Gymnasium env's.

``make_target(text, policy, settings)`` -> a ``Target``; ``target.batches(first, sizes, batch)``
runs batches first, first + 1, ... (sizes (K,)) and returns their counts (``Batches``).

* ``WorldTarget`` (an experiment file or a run directory): the policy read by the world
  (``World.foreign.read_policy``: policy.csv, solve's tables, .npy, lattice CSVs of actions or
  of heading angles, callables).
  Batch j of B episodes is the Monte Carlo stream of seed index j, phase MC, under master
  ``seed`` -- the episodes ``riskrl evaluate --seed j`` rolls out with ``train.seed`` = seed and
  ``risk.mc_episodes`` = B. Policies a kernel takes as an array (``ROW_KERNELS``) run many
  batches in one parallel kernel call, one row per batch; others (a continuous world's callable)
  go through the world's own ``foreign.evaluate_policy``, one batch per call. The kernels return
  totals, so episodes.csv has one row per *batch* (goal / fail / timeout counts, mean length,
  mean travel return), not per episode.
* ``GymTarget`` (``gym:ID``, ``gym:MODULE:ID``): ``riskrl.gym.episodes``; one row per episode.

Either takes a Stable-Baselines3 zip, ``sb3:[ALGO:][stochastic:]PATH.zip`` (``worlds.sb3``): in
a riskrl world as a policy table (or the continuous world's callable), in a gym env as the
callable ``model.predict``; the zip is the policy file recorded (path, SHA-256).
"""

from __future__ import annotations

import importlib.metadata
import math
import re
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numba
import numpy as np

from riskrl import io
from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT, OUTCOMES, RewardSpec
from riskrl.algorithms.mc import MCCounts, mc_grid_stochastic, mc_lattice, mc_lattice_angles
from riskrl.base import rng as rngmod
from riskrl.base.config import load_experiment
from riskrl.base.config_envs import file_digest
from riskrl.base.errors import BadInput
from riskrl.worlds import World, sb3, world_of
from riskrl.worlds.angle_eval import ANGLE_LATTICE
from riskrl.worlds.foreign import ForeignPolicy, Selection, load_callable, source_of

GYM_PREFIX = "gym:"
GYM_MAX_STEPS = 10_000  # gym targets' step cap beside the env's own time limit (--max-steps)
MAX_AHEAD = 256  # batches per kernel call at most
AHEAD_BYTES = 64 << 20  # ... and at most this many bytes of policy rows


@dataclass(frozen=True)
class CertifySettings:
    """The options of ``riskrl certify`` (each recorded in certificate.json)."""

    delta: float
    alpha: float = 0.05
    max_episodes: int = 100_000
    batch: int = 100
    seed: int = 0
    timeout: str = "fail"
    failure_key: str = "cost"  # gym targets
    max_steps: int | None = None  # gym targets: the step cap beside the env's own [10,000]
    env_kwargs: dict[str, Any] = field(default_factory=dict)  # gym targets
    select: dict[str, float] = field(default_factory=dict)  # riskrl worlds: eta / seed / delta columns
    overrides: list[str] = field(default_factory=list)  # riskrl worlds: --set
    method: str = "mc"  # the estimator: pipelines.certify.METHODS
    is_eps: float = 0.1  # --method is: the defensive mixture's share of nominal episodes

    def check(self) -> None:
        """BadInput naming the first bad option."""
        for name, value in (("--delta", self.delta), ("--alpha", self.alpha)):
            if not (isinstance(value, int | float) and math.isfinite(value) and 0.0 < value < 1.0):
                raise BadInput(f"{name} {value}: must be a probability strictly between 0 and 1")
        for name, value, low in (
            ("--batch", self.batch, 1), ("--max-episodes", self.max_episodes, 1), ("--seed", self.seed, 0),
        ):  # fmt: skip
            if not isinstance(value, int) or value < low:
                raise BadInput(f"{name} {value}: must be an integer >= {low}")
        if self.max_steps is not None and self.max_steps < 1:
            raise BadInput(f"--max-steps {self.max_steps}: must be an integer >= 1")
        if self.timeout not in TIMEOUTS:
            raise BadInput(f"--timeout {self.timeout}: choose one of {', '.join(TIMEOUTS)}")
        if not self.failure_key:
            raise BadInput("--failure-key: must not be empty")


@dataclass
class Batches:
    """Counts of K consecutive batches from ``first``: episodes ``run``, ``fail`` (failed) and
    ``timeout`` (truncated without failing), each (K,) int64; ``rows``: their episodes.csv rows,
    column name -> array (a ``batch`` column; one DataFrame is made at the end, not one a batch)
    (a ``batch`` column)."""

    first: int
    run: np.ndarray
    fail: np.ndarray
    timeout: np.ndarray
    rows: dict[str, np.ndarray]

    def take(self, k: int) -> Batches:
        """The first k of them."""
        keep = np.asarray(self.rows["batch"]) < self.first + k
        rows = {name: np.asarray(col)[keep] for name, col in self.rows.items()}
        return Batches(self.first, self.run[:k], self.fail[:k], self.timeout[:k], rows)


@dataclass
class Outcome:
    """What a certification found; ``rows``: episodes.csv (up to the deciding batch)."""

    verdict: str
    lower: float
    upper: float
    episodes: int  # counted
    failures: int
    timeouts: int
    episodes_run: int
    batches: int
    seconds: float
    rows: dict[str, np.ndarray]  # episodes.csv's columns
    details: dict[str, Any] = field(default_factory=dict)  # the method's own (certificate's method)

    def counts(self) -> dict[str, Any]:
        keys = ("verdict", "episodes", "failures", "timeouts", "episodes_run", "batches")
        return {k: getattr(self, k) for k in keys}


# What a truncated episode (a timeout: no failure, not terminated) counts as, by --timeout:
# batches -> (episodes counted, failures) per batch.
TIMEOUT_RULES: dict[str, Callable[[Batches], tuple[np.ndarray, np.ndarray]]] = {
    "fail": lambda b: (b.run, b.fail + b.timeout),  # a failure: P(fail or truncated)
    "exclude": lambda b: (b.run - b.timeout, b.fail),  # not counted: P(fail | not truncated)
    "ok": lambda b: (b.run, b.fail),  # a success: P(fail before the end), e.g. a horizon of 1000 steps
}
TIMEOUTS = tuple(TIMEOUT_RULES)


class Target(ABC):
    """Something whose episodes ``certify`` counts; see the module docstring."""

    name: str  # for the default output directory
    ahead: int = 1  # batches worth computing in one call
    recorded_target: str  # what certificate.json's inputs record (a file: its absolute path)
    recorded_policy: str

    @abstractmethod
    def batches(self, first: int, sizes: np.ndarray, batch: int) -> Batches:
        """Batches first .. first + len(sizes) - 1 (nominal size ``batch``: batch j's episodes are
        j * batch onwards), of ``sizes`` episodes each."""

    @abstractmethod
    def summary(self) -> str:
        """One phrase for progress lines."""

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """certificate.json's ``target``."""

    @abstractmethod
    def describe_policy(self) -> dict[str, Any]:
        """certificate.json's ``policy``."""

    def versions(self) -> dict[str, str]:
        return {}

    def close(self) -> None:  # noqa: B027 (most targets hold nothing to close)
        return None


def make_target(text: str | Path, policy: str | Path, settings: CertifySettings) -> Target:
    """The target named by ``text`` with its policy, every input checked (BadInput)."""
    text, policy = str(text), str(policy)
    if text.startswith(GYM_PREFIX):
        return GymTarget(text, policy, settings)
    return WorldTarget(text, policy, settings)


def module_file(entry: Any) -> Path | None:
    """The file of the module holding ``entry`` (``module:attr`` text, a function or a class),
    None where there is none (a built-in, an interactive definition)."""
    name = entry.split(":")[0] if isinstance(entry, str) else getattr(entry, "__module__", None)
    path = getattr(sys.modules.get(name or ""), "__file__", None)
    return Path(path) if path is not None and Path(path).is_file() else None


def _file_record(source: str, path: Path | None) -> dict[str, Any]:
    if path is None:
        return {"source": source, "path": None, "sha256": None}
    return {"source": source, "path": str(path.resolve()), "sha256": file_digest(path)}


# --------------------------------------------------------------------------------------------
# riskrl worlds


def _rows_deterministic(world: World, pol: ForeignPolicy, streams: np.ndarray, episodes: int) -> MCCounts:
    return world.mc(np.repeat(pol.data[None], len(streams), axis=0), streams, episodes)


def _rows_stochastic(world: World, pol: ForeignPolicy, streams: np.ndarray, episodes: int) -> MCCounts:
    rewards, cap = RewardSpec.from_config(world.exp.rewards), world.exp.risk.max_steps
    return mc_grid_stochastic(
        world.model, np.repeat(pol.data[None], len(streams), axis=0), rewards, episodes, cap, streams
    )


def _rows_lattice(world: World, pol: ForeignPolicy, streams: np.ndarray, episodes: int) -> MCCounts:
    table, lattice = pol.data
    rewards, cap = RewardSpec.from_config(world.exp.rewards), world.exp.risk.max_steps
    tables = np.repeat(table[None], len(streams), axis=0)
    return mc_lattice(world.model, tables, lattice, rewards, episodes, cap, streams)


def _rows_angle_lattice(world: World, pol: ForeignPolicy, streams: np.ndarray, episodes: int) -> MCCounts:
    table, lattice = pol.data
    rewards, cap = RewardSpec.from_config(world.exp.rewards), world.exp.risk.max_steps
    tables = np.repeat(table[None], len(streams), axis=0)
    return mc_lattice_angles(world.model, tables, lattice, rewards, episodes, cap, streams)


# Foreign-policy kinds (``ForeignPolicy.kind``) whose data a Monte Carlo kernel takes as one row
# per run: (world, policy, streams (K, 4), episodes) -> MCCounts with a row per batch, the same
# kernels and streams as the world's ``foreign.evaluate_policy``. Kinds not listed use that.
ROW_KERNELS: dict[str, Callable[[World, ForeignPolicy, np.ndarray, int], MCCounts]] = {
    "deterministic": _rows_deterministic,
    "stochastic": _rows_stochastic,
    "lattice": _rows_lattice,
    ANGLE_LATTICE: _rows_angle_lattice,
}


class WorldTarget(Target):
    def __init__(self, text: str, policy: str, s: CertifySettings):
        for given, name, hint in (
            (s.env_kwargs, "--env-kwargs", "--set KEY=VALUE"),
            (s.failure_key != "cost", "--failure-key", "the world's unsafe cells / regions"),
            (s.max_steps is not None, "--max-steps", "--set risk.max_steps=N"),
        ):
            if given:
                raise BadInput(f"{name}: applies to gym: targets; a riskrl world takes {hint}")
        path = Path(text)
        exp = io.read_config(path, s.overrides) if path.is_dir() else load_experiment(path, s.overrides)
        self.path, self.exp, self.seed, self.overrides = path, exp, s.seed, list(s.overrides)
        self.world = world_of(exp)
        sel = s.select
        chosen = Selection(sel.get("eta"), int(sel["seed"]) if "seed" in sel else None, sel.get("delta"))
        try:
            self.pol = sb3.read_policy(self.world, policy, chosen, s.seed)
        except BadInput as e:  # the readers name evaluate's options --eta / --seed / --delta
            raise BadInput(re.sub(r"--(eta|seed|delta)\b", r"--select \1=VALUE", str(e))) from None
        self.rows_kernel = ROW_KERNELS.get(self.pol.kind)
        self._worlds: dict[int, World] = {}
        if self.rows_kernel is not None:
            data = self.pol.data if isinstance(self.pol.data, tuple) else (self.pol.data,)
            row_bytes = sum(np.asarray(a).nbytes for a in data)
            self.ahead = int(np.clip(AHEAD_BYTES // max(row_bytes, 1), 1, MAX_AHEAD))
        self.name = exp.name
        self.recorded_target = str(path.resolve())
        policy_path = Path(self.pol.name) if Path(self.pol.name).is_file() else None
        self.recorded_policy = str(policy_path.resolve()) if policy_path is not None else policy
        self._sb3 = sb3.record(policy) if sb3.is_sb3(policy) else None
        if self._sb3 is not None:  # the zip is the policy's file
            policy_path, self.recorded_policy = self._sb3.pop("path"), self._sb3.pop("spec")
        self._policy_source, self._policy_path = policy, policy_path

    def batches(self, first: int, sizes: np.ndarray, batch: int) -> Batches:
        ids = first + np.arange(len(sizes))
        parts = [self._counts(ids[sizes == size], int(size)) for size in dict.fromkeys(sizes.tolist())]
        counts = np.concatenate([p.counts for p in parts])
        steps = np.concatenate([p.steps for p in parts])
        travel = np.concatenate([p.travel[:, 0] for p in parts])
        n = counts.sum(axis=1)
        rows = (
            {"batch": ids, "episodes": n}
            | {OUTCOMES[o]: counts[:, o] for o in (OUTCOME_GOAL, OUTCOME_FAIL, OUTCOME_TIMEOUT)}
            | {"mean_length": steps / n, "mean_return": travel / n}
        )
        return Batches(first, n, counts[:, OUTCOME_FAIL], counts[:, OUTCOME_TIMEOUT], rows)

    def _counts(self, ids: np.ndarray, episodes: int) -> MCCounts:
        if self.rows_kernel is not None:
            streams = rngmod.stream_states(self.seed, ids, rngmod.PHASE_MC)
            return self.rows_kernel(self.world, self.pol, streams, episodes)
        world = self._world_for(episodes)
        out = []
        for j in ids:  # the world's evaluate path: batch j is seed index j's Monte Carlo
            row = world.foreign.evaluate_policy(replace(self.pol, seed=int(j)), ["mc"])
            n = int(row["mc_episodes"])
            fail, timeout = round(row["p_fail_mc"] * n), round(row["p_timeout_mc"] * n)
            out.append(
                ([n - fail - timeout, fail, timeout], round(row["steps_mc"] * n), row["travel_return_mc"] * n)
            )
        return MCCounts(
            np.array([o[0] for o in out], dtype=np.int64).reshape(-1, 3),
            np.array([o[1] for o in out], dtype=np.int64),
            np.array([[o[2], np.nan] for o in out], dtype=float).reshape(-1, 2),
        )

    def _world_for(self, episodes: int) -> World:
        """The world with ``risk.mc_episodes`` = episodes and ``train.seed`` = the seed."""
        if episodes not in self._worlds:
            exp = self.exp
            exp = exp.model_copy(
                update={
                    "risk": exp.risk.model_copy(update={"mc_episodes": episodes}),
                    "train": exp.train.model_copy(update={"seed": self.seed}),
                }
            )
            self._worlds[episodes] = world_of(exp)
        return self._worlds[episodes]

    def summary(self) -> str:
        return f"policy {self.pol.name} ({self.pol.kind}) in {self.path} ({self.world.name} world)"

    def describe(self) -> dict[str, Any]:
        config = self.path / io.CONFIG if self.path.is_dir() else self.path
        return {
            "kind": "riskrl",
            "source": str(self.path),
            "path": str(config.resolve()),
            "sha256": file_digest(config),
            "experiment": self.exp.name,
            "world": self.world.name,
            "overrides": self.overrides,
            "max_steps": self.exp.risk.max_steps,
            "rollouts": "riskrl's Monte Carlo kernels; batch j = seed index j's Monte Carlo stream",
        }

    def describe_policy(self) -> dict[str, Any]:
        p = self.pol
        nan = lambda v: None if isinstance(v, float) and np.isnan(v) else v  # noqa: E731
        rec = _file_record(self._policy_source, self._policy_path)
        if self._policy_path is None and p.kind == "callable":
            file = module_file(p.data)
            rec |= {"path": str(file) if file else None, "sha256": file_digest(file) if file else None}
        rec |= {"sb3": self._sb3} if self._sb3 is not None else {}
        return rec | {"kind": p.kind, "eta": nan(p.eta), "seed": p.seed, "delta": nan(p.delta)}

    def versions(self) -> dict[str, str]:
        return {"numba": numba.__version__}


# --------------------------------------------------------------------------------------------
# Gymnasium envs


class GymTarget(Target):
    def __init__(self, text: str, policy: str, s: CertifySettings):
        for given, name in ((s.overrides, "--set"), (s.select, "--select")):
            if given:
                raise BadInput(f"{name}: applies to riskrl worlds, not to a gym: target")
        env_id = text[len(GYM_PREFIX) :]
        if not env_id:
            raise BadInput(f"target {text}: give an env id, gym:ID or gym:MODULE:ID")
        try:
            # Deferred: gymnasium is the optional extra riskrl[gym]; riskrl worlds certify without it.
            from riskrl.gym.episodes import OUTCOME_NAMES, GymEpisodes, episode_seeds
        except ModuleNotFoundError as e:
            if (e.name or "").split(".")[0] != "gymnasium":
                raise
            raise BadInput(f"target {text}: needs gymnasium (pip install 'riskrl[gym]')") from None
        self._sb3 = None
        if sb3.is_sb3(policy):  # a Stable-Baselines3 zip: its predict, seeded from --seed if sampled
            fn = sb3.load(policy, s.seed)
            self._sb3 = sb3.record(policy)
        else:
            source = source_of(policy, callables=True)
            if not isinstance(source, tuple):
                raise BadInput(
                    f"policy {policy}: a gym: target takes a callable module:function (batched observations "
                    "-> actions) or an sb3:PATH.zip; policy files apply to riskrl worlds"
                )
            fn = load_callable(*source)
        self._seeds, self._names = episode_seeds, np.asarray(OUTCOME_NAMES)
        self.fail_code, self.timeout_code = OUTCOME_FAIL, OUTCOME_TIMEOUT
        self.gym = GymEpisodes(env_id, s.env_kwargs, fn, policy, s.failure_key, s.max_steps or GYM_MAX_STEPS)
        self.fn, self.policy_text, self.seed = fn, policy, s.seed
        self.name = env_id.split(":")[-1].replace("/", "-")
        self.recorded_target, self.recorded_policy = text, policy
        if self._sb3 is not None:
            self._zip, self.recorded_policy = self._sb3.pop("path"), self._sb3.pop("spec")

    def batches(self, first: int, sizes: np.ndarray, batch: int) -> Batches:
        run, fail, timeout, frames = [], [], [], []
        for j, size in zip(first + np.arange(len(sizes)), sizes.tolist(), strict=True):
            start = int(j) * batch
            seeds = self._seeds(self.seed, start, size)
            ep = self.gym.run(seeds)
            run.append(size)
            fail.append(int((ep.outcome == self.fail_code).sum()))
            timeout.append(int((ep.outcome == self.timeout_code).sum()))
            frames.append(
                {
                    "episode": start + np.arange(size), "batch": np.full(size, int(j)), "seed": seeds,
                    "return": ep.ret, "cost": ep.cost, "length": ep.length,
                    "outcome": self._names[ep.outcome],
                }
            )  # fmt: skip
        arr = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
        rows = {name: np.concatenate([f[name] for f in frames]) for name in frames[0]}
        return Batches(first, arr(run), arr(fail), arr(timeout), rows)

    def summary(self) -> str:
        return f"policy {self.policy_text} in gymnasium env {self.gym.env_id}"

    def describe(self) -> dict[str, Any]:
        d = self.gym.describe()
        file = module_file(d["entry_point"]) if isinstance(d["entry_point"], str) else None
        return {"kind": "gym", **d, "entry_point_sha256": file_digest(file) if file else None}

    def describe_policy(self) -> dict[str, Any]:
        if self._sb3 is not None:
            return _file_record(self.policy_text, self._zip) | {"kind": "sb3", "sb3": self._sb3}
        file = module_file(self.fn)
        return _file_record(self.policy_text, file) | {"kind": "callable"}

    def versions(self) -> dict[str, str]:
        return {"gymnasium": importlib.metadata.version("gymnasium")}

    def close(self) -> None:
        self.gym.close()
