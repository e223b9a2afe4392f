"""What a world's commands return: the runs an array holds and the results of training and
risk estimation, with their one stored form each.

``TrainResult`` and ``RiskResult`` write and read themselves: as named arrays (``arrays`` /
``from_arrays``: a sweep's seed-block files, through ``RunResults``) and as the run directory's
tables (``train_table``, ``multiplier_tables``, ``params_arrays``, ``RiskResult.tables``: what
``io.write_train`` / ``io.write_risk`` write). A sweep's blocks merged back give the same
results, so the same bytes, as one run of all seeds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from riskrl.algorithms.common import OUTCOMES, EpisodeLog
from riskrl.algorithms.mc import MCCounts
from riskrl.algorithms.multipliers import last_trained_eta
from riskrl.base import rng as rngmod
from riskrl.base.config import Experiment
from riskrl.base.files import MULTIPLIER_CSV, MULTIPLIER_SUMMARY_CSV
from riskrl.base.risk_methods import EXACT, MC, RISK_OUTPUTS
from riskrl.base.stats import wilson_interval

if TYPE_CHECKING:  # pandas (~0.4 s) only where a table is made: import riskrl.gym does without it
    import pandas as pd

World = Any  # a ``worlds.base.World`` (which imports this module: not imported here)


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

    # The stored form (a sweep's seed-block file): run arrays in run order under fixed names.

    def arrays(self) -> dict[str, np.ndarray]:
        """``seeds`` (N,), ``params``, ``diverged`` and ``log_*`` (R, ...); with an online
        multiplier ``online_*`` (``online_episode`` (U,), ``online_eta_star`` / ``online_j_star``
        (E,), the others (R, ...)) and ``mixture_*`` (R,). The work done is ``RunResults``'."""
        out = {"seeds": self.runs.seeds, "params": self.params, "diverged": self.diverged}
        out |= {f"log_{name}": a for name, a in self.log._asdict().items()}
        on = self.online
        if on is not None:
            out |= {
                "online_episode": on.episode, "online_eta_star": on.eta_star, "online_j_star": on.j_star,
                "online_eta": on.eta, "online_fail_frac": on.fail_frac, "online_p_fail": on.p_fail,
                "online_final_eta": on.final_eta, "online_snapshots": on.snapshots,
                **{f"mixture_{k}": v for k, v in on.mixture.items()},
            }  # fmt: skip
        return out

    @classmethod
    def from_arrays(
        cls, world: World, a: dict[str, np.ndarray], env_steps: int, kernel_seconds: float
    ) -> TrainResult:
        """The result ``arrays`` stored (the policy and start actions asked of ``world``)."""
        runs = runs_of(world.exp, a["seeds"])
        policy = world.policy_from_params(a["params"])
        log = EpisodeLog(*(a[f"log_{name}"] for name in EpisodeLog._fields))
        res = cls(
            runs, a["params"], policy, world.start_actions(policy), log, a["diverged"], int(env_steps),
            float(kernel_seconds), action_names=world.action_names,
        )  # fmt: skip
        if "online_eta" in a:
            res.online = OnlineLog(
                a["online_episode"], a["online_eta"], a["online_fail_frac"], a["online_p_fail"],
                a["online_final_eta"], a["online_snapshots"],
                {k.removeprefix("mixture_"): v for k, v in a.items() if k.startswith("mixture_")},
                a["online_eta_star"],
                a.get("online_j_star", np.full(len(runs.groups), np.nan)),  # older blocks: none
                world.track_label,
            )  # fmt: skip
        return res

    # The run directory's form (``io.write_train``)

    def train_table(self, log_every: int, episodes: int) -> pd.DataFrame:
        """train.csv: one row per (group, seed, logged block): outcome fractions, mean steps and
        return, Q(I, a) of each start action; ``eta`` per block when learned online."""
        import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

        runs, log = self.runs, self.log
        n_blocks = log.counts.shape[1]
        episode = np.minimum((np.arange(n_blocks) + 1) * log_every, episodes)
        n_ep = log.counts.sum(axis=2)
        cols: dict[str, Any] = {
            runs.key: np.repeat(runs.group, n_blocks),
            "seed": np.repeat(runs.seed, n_blocks),
            "episode": np.tile(episode, runs.n),
        }
        if self.online is not None:  # the eta each block was trained at (blocks never straddle updates)
            update_every = int(self.online.episode[0])
            cols["eta"] = self.online.eta[:, (episode - 1) // update_every].ravel()
        for name, frac in outcome_fractions(log).items():
            cols[name] = frac.ravel()
        with np.errstate(invalid="ignore", divide="ignore"):
            cols["mean_steps"] = (log.steps / n_ep).ravel()
            cols["mean_return"] = (log.ret / n_ep).ravel()
        names = self.action_names
        for a, name in enumerate(names):
            cols[f"q_start_{name}"] = log.q_start[:, :, a].ravel()
        df = pd.DataFrame(cols)
        # A diverged run stops early: its later blocks hold no episodes (NaN, never zeros).
        empty = (n_ep == 0).ravel()
        if empty.any():
            df.loc[empty, [f"q_start_{name}" for name in names]] = np.nan
        df["diverged"] = np.repeat(self.diverged, n_blocks)
        return df

    def params_arrays(self, params_key: str) -> dict[str, np.ndarray]:
        """The run directory's params file (``World.params_file``): the params under
        ``params_key``, each run's group and seed index, diverged; learned online also the eta
        of the last chunk and the snapshots."""
        runs = self.runs
        out = {params_key: self.params, runs.key: runs.group, "seed": runs.seed, "diverged": self.diverged}
        if self.online is not None:
            out |= {"eta": self.online.last_eta, "snapshots": self.online.snapshots}
        return out

    def multiplier_tables(self) -> dict[str, pd.DataFrame]:
        """multiplier.csv (per update: the eta of the chunk, its failure fraction, the greedy
        policy's P_fail after it) and multiplier_summary.csv (per run: eta_last, the eta of the
        last chunk, which the final policy was trained at; eta_final, after the last update; eta*
        of the constrained optimum; the last snapshot's and the snapshot mixture's values)."""
        import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

        runs, on = self.runs, self.online
        n_up = len(on.episode)
        per_update = pd.DataFrame(
            {
                "delta": np.repeat(runs.group, n_up),
                "seed": np.repeat(runs.seed, n_up),
                "update": np.tile(np.arange(1, n_up + 1), runs.n),
                "episode": np.tile(on.episode, runs.n),
                "eta": on.eta.ravel(),
                "fail_frac": on.fail_frac.ravel(),
                "p_fail_greedy": on.p_fail.ravel(),
            }
        )
        eta_star = np.repeat(on.eta_star, len(runs.seeds))
        j_star = np.repeat(on.j_star, len(runs.seeds))
        summary = pd.DataFrame(
            {
                "delta": runs.group,
                "seed": runs.seed,
                "eta_last": on.last_eta,
                "eta_final": on.final_eta,
                "eta_star": eta_star,
                "j_star": j_star,
                "snapshots": on.snapshots.shape[1],
                **on.mixture,
                "diverged": self.diverged,
            }
        )
        for which in ("last", "mixture"):
            if f"p_fail_{which}" in summary:
                summary[f"feasible_{which}"] = summary[f"p_fail_{which}"] <= summary["delta"]
        return {MULTIPLIER_CSV: per_update, MULTIPLIER_SUMMARY_CSV: summary}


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

    # The stored form (a sweep's seed-block file)

    def arrays(self) -> dict[str, np.ndarray]:
        """``td_trace`` / ``p_fail_td``, ``mc_*`` (the counts) and ``exact_*``, those computed."""
        out: dict[str, np.ndarray] = {}
        if self.td_trace is not None:
            out |= {"td_trace": self.td_trace, "p_fail_td": self.p_fail_td}
        if self.mc is not None:
            out |= {f"mc_{name}": a for name, a in self.mc._asdict().items()}
        out |= {f"exact_{name}": a for name, a in (self.exact or {}).items()}
        return out

    @classmethod
    def from_arrays(
        cls, runs: Runs, start_action: np.ndarray, a: dict[str, np.ndarray], methods: list[str],
        env_steps: int, kernel_seconds: float,
    ) -> RiskResult:  # fmt: skip
        """The result ``arrays`` stored, for ``runs`` (whose start actions are given)."""
        res = cls(runs, start_action, methods=list(methods))
        res.env_steps, res.kernel_seconds = int(env_steps), float(kernel_seconds)
        if "td_trace" in a:
            res.td_trace, res.p_fail_td = a["td_trace"], a["p_fail_td"]
        if "mc_counts" in a:
            res.mc = MCCounts(*(a[f"mc_{name}"] for name in MCCounts._fields))
        exact = {k.removeprefix("exact_"): v for k, v in a.items() if k.startswith("exact_")}
        res.exact = exact or None
        return res

    # The run directory's form (``io.write_risk``)

    def tables(
        self, log_every: int, episodes: int, action_names: tuple[str, ...]
    ) -> tuple[pd.DataFrame | None, pd.DataFrame]:
        """(risk.csv: the TD(0) trace per (group, seed, block), None without TD;
        risk_summary.csv: one row per (group, seed), the ``METHOD_COLUMNS`` of every method,
        blank where not computed). ``log_every`` / ``episodes``: the experiment's ``risk.*``."""
        import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

        runs = self.runs
        trace = None
        if self.td_trace is not None:
            n_blocks = self.td_trace.shape[1]
            episode = np.minimum((np.arange(n_blocks) + 1) * log_every, episodes)
            trace = pd.DataFrame(
                {
                    runs.key: np.repeat(runs.group, n_blocks),
                    "seed": np.repeat(runs.seed, n_blocks),
                    "episode": np.tile(episode, runs.n),
                    "p_fail_td": self.td_trace.ravel(),
                }
            )
        blank = np.full(runs.n, np.nan)
        summary: dict[str, Any] = {
            runs.key: runs.group,
            "seed": runs.seed,
            "start_action": np.asarray(action_names)[self.start_action],
            "p_fail_td": self.p_fail_td if self.p_fail_td is not None else blank,
        }
        mc = self.mc_table() if self.mc is not None else {}
        for c in METHOD_COLUMNS[MC]:
            summary[c] = mc.get(c, blank)
        exact = self.exact or {}
        for c in METHOD_COLUMNS[EXACT]:
            summary[c] = exact.get(c, blank)
        df = pd.DataFrame(summary)
        if self.diverged is not None:  # worlds whose learner can diverge: the training run diverged
            df["diverged"] = np.asarray(self.diverged, dtype=bool)
            if trace is not None:
                trace["diverged"] = np.repeat(np.asarray(self.diverged, dtype=bool), n_blocks)
        if "mc_episodes" in mc:
            df["mc_episodes"] = df["mc_episodes"].astype("Int64")
        return trace, df


# The risk_summary.csv columns of each risk method, and the risk.* settings its results depend on
# (``base.risk_methods``, the registry's outputs half).
METHOD_COLUMNS = {name: o.columns for name, o in RISK_OUTPUTS.items()}
METHOD_SETTINGS = {name: o.settings for name, o in RISK_OUTPUTS.items()}

# Arrays of a stored block that are not per run: the same in every seed block of a cell.
_SHARED = ("online_episode", "online_eta_star", "online_j_star")
_WORK = ("env_steps", "kernel_seconds")  # (2,): training's, then risk estimation's


@dataclass
class RunResults:
    """A world's training and risk results of some seeds, stored as one set of named arrays
    (``TrainResult.arrays``, ``RiskResult.arrays`` and the work done, ``env_steps`` and
    ``kernel_seconds`` as (train, risk) pairs): a sweep's seed-block file."""

    train: TrainResult
    risk: RiskResult

    def arrays(self) -> dict[str, np.ndarray]:
        t, r = self.train, self.risk
        stored = self.train.arrays()
        head = {k: stored.pop(k) for k in ("seeds", "params", "diverged")}
        work = {
            "env_steps": np.array([t.env_steps, r.env_steps]),
            "kernel_seconds": np.array([t.kernel_seconds, r.kernel_seconds]),
        }
        online = {k: stored.pop(k) for k in list(stored) if not k.startswith("log_")}
        return {**head, **work, **stored, **r.arrays(), **online}

    @classmethod
    def from_arrays(cls, world: World, a: dict[str, np.ndarray]) -> RunResults:
        """The results stored in ``a``; their risk methods: all of ``world``'s."""
        steps, secs = a["env_steps"], a["kernel_seconds"]
        train = TrainResult.from_arrays(world, a, int(steps[0]), float(secs[0]))
        risk = RiskResult.from_arrays(
            train.runs, train.start_action, a, list(world.risk_methods), int(steps[1]), float(secs[1])
        )
        return cls(train, risk)

    @classmethod
    def joined(cls, world: World, blocks: list[dict[str, np.ndarray]]) -> RunResults:
        """The results of consecutive seed blocks (in seed order) as one: run arrays
        concatenated group-major (run ``r = e * N + i`` over all N seeds), work summed."""
        n_groups = len(runs_of(world.exp, blocks[0]["seeds"]).groups)
        joined: dict[str, np.ndarray] = {}
        for name in blocks[0]:
            parts = [b[name] for b in blocks]
            if name in _SHARED:
                joined[name] = parts[0]
            elif name == "seeds":
                joined[name] = np.concatenate(parts)
            elif name in _WORK:
                joined[name] = np.sum(parts, axis=0)
            else:
                joined[name] = _group_major(parts, n_groups)
        return cls.from_arrays(world, joined)


def _group_major(blocks: list[np.ndarray], n_groups: int) -> np.ndarray:
    """Per-block run arrays (group-major within each block) concatenated group-major."""
    parts = [b.reshape(n_groups, -1, *b.shape[1:]) for b in blocks]
    merged = np.concatenate(parts, axis=1)
    return merged.reshape(-1, *merged.shape[2:])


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


def runs_of(exp: Experiment, seeds: np.ndarray | None = None) -> Runs:
    """The runs of an experiment: its etas (or Deltas) x ``seeds`` (default: all its seeds)."""
    seeds = np.arange(exp.train.seeds) if seeds is None else np.asarray(seeds)
    return Runs(np.asarray(exp.run_groups, dtype=float), seeds, exp.run_key)


def outcome_fractions(log: EpisodeLog) -> dict[str, np.ndarray]:
    """(R, L) fractions of each outcome per logged block."""
    n = log.counts.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):  # empty blocks after a divergence: NaN
        return {f"{name}_frac": log.counts[:, :, i] / n for i, name in enumerate(OUTCOMES)}
