"""The World interface: everything that differs between a grid and a continuous world.

A ``World`` is built from a validated experiment (``worlds.world_of(exp)``) and knows

* its model (``model``: the arrays the kernels read) and its learner (``train``);
* its estimators (``td``, ``mc`` and, where the model is known, ``exact_values``) and the generic
  ``estimate_risk`` that runs the ones asked for;
* its *policy*: one array per run, whatever the world acts on -- greedy actions (R, S) on a
  grid, SARSA weights (R, A, F) in the continuous world -- always called ``policy``, made from
  the learned ``params`` by ``policy_from_params``; and the greedy action at the start
  (``start_actions``);
* its reference (``reference_kind``: exact solver or DP approximation; ``reference_breakpoints``,
  ``solve``, ``tune_reference``);
* its labels and its run-directory extras (``params_file``, ``extra_tables``).

Everything above this package (io, report, pipelines, cli) asks the world and never branches on
the world's type. Runs are the (eta, seed) pairs of an experiment, flattened eta-major: run
``r = e * N + i`` is eta ``etas[e]`` and seed index ``seeds[i]``; seed index ``i`` uses the
random streams of ``riskrl.base.rng`` for that index whatever else runs beside it.
"""

from __future__ import annotations

import enum
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from riskrl.algorithms.common import Chunker, EpisodeLog, RewardSpec, TrainSpec
from riskrl.algorithms.mc import MCCounts
from riskrl.algorithms.multipliers import MultiplierSpec, OnlineResult
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import progress as progress_display
from riskrl.base import rng as rngmod
from riskrl.base.config import Experiment
from riskrl.base.errors import BadInput
from riskrl.base.stats import wilson_interval
from riskrl.worlds.runs import OnlineLog, RiskResult, Runs, TrainResult, mc_table

if TYPE_CHECKING:  # pandas (~0.4 s) only where a table is made: import riskrl.gym does without it
    import pandas as pd

Progress = Callable[[str], None]

RISK_METHODS = ("td", "mc", "exact")


def quiet(_: str) -> None:
    pass


class ReferenceKind(enum.Enum):
    """What a world's reference solution is: exact (known finite model) or a DP approximation."""

    EXACT = "exact"
    DP = "DP reference"

    @property
    def label(self) -> str:
        """How figures and tables name it."""
        return self.value

    @property
    def optimum_label(self) -> str:
        """How a figure legend names the reference's optimum."""
        return "exact optimum" if self is ReferenceKind.EXACT else self.value

    @property
    def optimal_label(self) -> str:
        """How a figure legend names the reference's optimal policies."""
        return "exact optimal" if self is ReferenceKind.EXACT else self.value

    @property
    def certificate_key(self) -> str:
        """The key of ``certificate.json`` that holds the reference values."""
        return "exact" if self is ReferenceKind.EXACT else "reference"


@dataclass(frozen=True)
class OptimalAtStart:
    """The optimal policy of one eta seen from I: Q*(I, a) per action name, its exact P_fail."""

    q_start: dict[str, float]
    p_fail: float


@dataclass
class SolveResult:
    """Tables of ``riskrl solve`` (file name -> frame)."""

    tables: dict[str, pd.DataFrame]


@dataclass
class TuneReference:
    """What an optimal policy could reach, for ``tune-eta`` to report (never to decide).

    table: breakpoints.csv-style frame; summary: JSON-ready values for certificate.json
    (an exact world also gives ``optimum_travel_return`` and ``best_eta_policy_travel_return``,
    from which the gaps of the chosen policy are computed); breakpoints: the exact breakpoints,
    or None where they are not known exactly.
    """

    table: pd.DataFrame
    summary: dict[str, Any]
    breakpoints: list[float] | None = None


@dataclass(frozen=True)
class ConstrainedReference:
    """The reference optimum of Problem 1 at one Delta: exact (the LP) on grids, the best mixture
    of the DP reference's policies (DP-model values) in continuous worlds."""

    delta: float
    feasible: bool
    travel_return: float  # J*(Delta); NaN when infeasible
    eta: float  # its multiplier (the LP's dual; the hull's slope); NaN when infeasible
    min_p_fail: float  # the smallest P_fail of the reference (NaN where the solver did not need it)


class World(ABC):
    """One kind of world; see the module docstring. Subclasses set the class attributes."""

    name: ClassVar[str]  # the experiment's env.type
    learner: ClassVar[str]  # the experiment's train.algorithm
    action_names: tuple[str, ...]  # how tables and figures name the actions (class attribute or property)
    # The actions whose Q(I, a) the report follows while learning (the routes worth comparing).
    report_actions: tuple[str, ...]
    reference_kind: ClassVar[ReferenceKind]
    risk_methods: ClassVar[tuple[str, ...]]  # the estimate-risk methods that apply
    td_label: ClassVar[str]  # how progress lines name the TD estimator
    params_file: ClassVar[str]  # run-directory file of the learned params (npz)
    params_key: ClassVar[str]  # their array name in it
    can_diverge: ClassVar[bool]  # whether the learner flags runs that diverged
    evaluate_methods: ClassVar[tuple[str, ...]] = ()  # what `riskrl evaluate` can compute
    evaluate_defaults: ClassVar[tuple[str, ...]] = ()

    def __init__(self, exp: Experiment):
        self.exp = exp

    @property
    def has_exact(self) -> bool:
        """Whether the model is known exactly (exact per-policy values, exact optimum)."""
        return self.reference_kind is ReferenceKind.EXACT

    # ----------------------------------------------------------------------------------------
    # Learning

    def runs(self, seeds: np.ndarray | None = None) -> Runs:
        seeds = np.arange(self.exp.train.seeds) if seeds is None else np.asarray(seeds)
        return Runs(np.asarray(self.exp.run_groups, dtype=float), seeds, self.exp.run_key)

    def train(self, seeds: np.ndarray | None = None, progress: Progress = quiet) -> TrainResult:
        """Train every (eta, seed) run of the experiment with the world's learner."""
        runs = self.runs(seeds)
        tr = self.exp.train
        if self.exp.constraint is not None:
            return self.train_online(runs, progress)
        progress(
            f"train: {self.learner_text()}, {len(runs.etas)} eta x {len(runs.seeds)} seeds x "
            f"{tr.episodes:,} episodes"
        )
        values = schedule_values(tr.schedule, tr.episodes)
        rewards, settings = RewardSpec.from_config(self.exp.rewards), TrainSpec.from_config(tr)
        streams = runs.streams(tr.seed, rngmod.PHASE_TRAIN)
        # One episode of one run first (same types, copies of the streams): loads the kernel
        # from the JIT cache, so the timing below is the kernel's execution only.
        t0 = time.perf_counter()
        self._learn(runs.first(), rewards, settings, values[:1], streams[:1])
        load = time.perf_counter() - t0
        t0 = time.perf_counter()
        chunker = progress_display.ticker("train", runs.n)
        params, log, diverged = self._learn(runs, rewards, settings, values, streams, chunker)
        seconds = time.perf_counter() - t0
        steps = int(log.steps.sum())
        progress(f"train: {steps:,} env steps in {seconds:.2f} s ({steps / seconds / 1e6:.1f} M steps/s)")
        self._warn_diverged(runs, diverged, progress)
        policy = self.policy_from_params(params)
        start = self.start_actions(policy)
        return TrainResult(
            runs, params, policy, start, log, diverged, steps, seconds, load, action_names=self.action_names
        )

    def _warn_diverged(self, runs: Runs, diverged: np.ndarray, progress: Progress) -> None:
        if diverged.any():
            progress(
                f"WARNING: {int(diverged.sum())} of {runs.n} runs diverged (a weight non-finite or "
                f"|w| > train.max_weight = {self.exp.train.max_weight:g}) and stopped early: "
                f"{runs.describe(diverged)}; they are flagged diverged in train.csv and "
                "risk_summary.csv"
                + ("" if self.exp.constraint is None else " (their eta is held from then on)")
            )

    def train_online(self, runs: Runs, progress: Progress = quiet) -> TrainResult:
        """Train every (Delta, seed) run with eta learned online (``exp.constraint``): the
        multiplier's log, each update's greedy P_fail (``track``) and the last snapshots."""
        tr, con = self.exp.train, self.exp.constraint
        spec = MultiplierSpec.from_config(con, con.method, self.exp.risk.timeout == "fail")
        progress(
            f"train: {self.learner_text()} with eta learned online ({con.method}, an update every "
            f"{con.update_every:,} episodes), {len(runs.groups)} Delta x {len(runs.seeds)} seeds x "
            f"{tr.episodes:,} episodes; P_fail of each update's greedy policy: {self.track_label}"
        )
        values = schedule_values(tr.schedule, tr.episodes)
        rewards, settings = RewardSpec.from_config(self.exp.rewards), TrainSpec.from_config(tr)
        streams = runs.streams(tr.seed, rngmod.PHASE_TRAIN)
        n_updates = -(-tr.episodes // con.update_every)
        ticker = progress_display.ticker("train", runs.n)

        def track(policy: np.ndarray, k: int) -> np.ndarray:
            if ticker is not None:
                ticker.next(min((k + 1) * con.update_every, tr.episodes), tr.episodes)
            return self.track_p_fail(policy, runs, k)

        # One episode of one run first (as ``train``): loads the kernel from the JIT cache.
        t0 = time.perf_counter()
        self.load_online(runs.group[:1], rewards, settings, values, streams, spec)
        load = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = self.learn_online(runs.group, rewards, settings, values, streams, spec, track)
        seconds = time.perf_counter() - t0  # the kernel's execution and the tracking
        steps = int(res.log.steps.sum())
        progress(
            f"train: {steps:,} env steps in {seconds:.2f} s, with the P_fail of {n_updates} "
            "greedy policies per run"
        )
        self._warn_diverged(runs, res.diverged, progress)
        episode = np.minimum((np.arange(n_updates) + 1) * con.update_every, tr.episodes)
        mixture = self.mixture_values(res.snapshots, runs)
        ref = self.online_reference([float(d) for d in runs.groups])
        eta_star = np.array([r.eta for r in ref.values()])
        j_star = np.array([r.travel_return for r in ref.values()])
        online = OnlineLog(
            episode, res.eta, res.fail_frac, res.tracked, res.final_eta, res.snapshots, mixture, eta_star,
            j_star, self.track_label,
        )  # fmt: skip
        policy = self.policy_from_params(res.params)
        start = self.start_actions(policy)
        return TrainResult(
            runs, res.params, policy, start, res.log, res.diverged, steps, seconds, load, online,
            self.action_names,
        )  # fmt: skip

    track_label: ClassVar[str] = "exact"
    # The risk.* keys that the training of a constrained run reads, and what for (the
    # multiplier's cost rule, its tracking): config.yaml must keep them as trained.
    online_risk_keys: ClassVar[dict[str, str]] = {"timeout": "the multiplier's cost rule"}

    def risk_keys_trained(self) -> dict[str, str]:
        """``risk.KEY`` -> what for, of the risk keys this experiment's training reads
        (``online_risk_keys`` with a constraint section; none with fixed etas)."""
        if self.exp.constraint is None:
            return {}
        return {f"risk.{k}": why for k, why in self.online_risk_keys.items()}

    def learn_online(self, delta, rewards, settings, values, streams, spec, track=None) -> OnlineResult:
        """The learner with an online multiplier (``algorithms.multipliers``)."""
        raise BadInput(f"the {self.name} world has no learner with an online multiplier")

    def load_online(self, delta, rewards, settings, values, streams, spec) -> None:
        """One episode of the first run with an online multiplier: loads (or compiles) the
        kernels from the JIT cache, so that what is timed next is their execution."""
        one = settings._replace(log_every=1)
        self.learn_online(delta[:1], rewards, one, values[:1], streams[:1], spec._replace(update_every=1))

    def track_p_fail(self, policy: np.ndarray, runs: Runs, k: int) -> np.ndarray:
        """(R,) P_fail of the greedy policies after update ``k`` (``track_label`` says how)."""
        return np.full(runs.n, np.nan)

    def mixture_values(self, snapshots: np.ndarray, runs: Runs) -> dict[str, np.ndarray]:
        """Per run, the values of the uniform mixture of its K snapshots and of the last one
        (name -> (R,)): p_fail_last / p_fail_mixture, travel_return_last / _mixture."""
        return {}

    def online_reference(self, deltas: list[float]) -> dict[float, ConstrainedReference]:
        """The optimum of every Delta a constrained training reports beside its runs (J* and
        eta*): the exact one where it is cheap (grids: the LP), else NaN (the continuous DP sweep
        runs in ``benchmark`` and ``solve``, not at train time)."""
        nan = float("nan")
        return {d: ConstrainedReference(float(d), False, nan, nan, nan) for d in deltas}

    # ----------------------------------------------------------------------------------------
    # Judging a returned policy (`riskrl benchmark`)

    def constrained_reference(
        self, deltas: list[float], eta_max: float, progress: Progress = quiet
    ) -> dict[float, ConstrainedReference]:
        """The reference optimum of every Delta (``eta_max``: the top of an eta sweep, where one
        is needed)."""
        raise BadInput(f"the {self.name} world has no constrained reference")

    def judge(
        self, policy: np.ndarray, streams: np.ndarray, episodes: int, mixture: bool = False
    ) -> dict[str, np.ndarray]:
        """travel_return, p_fail, p_fail_low, p_fail_high (each (K,)) of K policies: exact where
        the model is known (low = high), else ``episodes`` Monte Carlo rollouts each from
        ``streams`` (K, 4) with a 95% Wilson interval. ``mixture``: the values (each (1,)) of the
        uniform mixture of the K policies (one drawn per episode): the mean of theirs; by Monte
        Carlo the episodes are split evenly over them and the interval is of the pooled counts."""
        k = len(policy)
        n = max(1, episodes // k) if mixture else episodes
        mc = self.mc(policy, streams, n)
        if not mixture:
            t = mc_table(mc)
            return {
                "travel_return": t["travel_return_mc"],
                "p_fail": t["p_fail_mc"],
                "p_fail_low": t["p_fail_mc_low"],
                "p_fail_high": t["p_fail_mc_high"],
            }
        fails = int(mc.counts[:, 1].sum())
        low, high = wilson_interval(fails, n * k)
        return {
            "travel_return": np.array([mc.travel[:, 0].sum() / (n * k)]),
            "p_fail": np.array([fails / (n * k)]),
            "p_fail_low": np.atleast_1d(low),
            "p_fail_high": np.atleast_1d(high),
        }

    def learner_text(self) -> str:
        """The learner as progress lines name it."""
        return self.learner

    @abstractmethod
    def _learn(
        self,
        runs: Runs,
        rewards: RewardSpec,
        settings: TrainSpec,
        values: np.ndarray,
        streams: np.ndarray,
        chunker: Chunker | None = None,
    ) -> tuple[np.ndarray, EpisodeLog, np.ndarray]:
        """Run the learner kernel: (params, log, diverged (R,) bool); values: per-episode
        epsilon = alpha; ``chunker``: progress display (results do not depend on it)."""

    @abstractmethod
    def policy_from_params(self, params: np.ndarray) -> np.ndarray:
        """The policy the world acts on, from the learned params (see the module docstring)."""

    @abstractmethod
    def start_actions(self, policy: np.ndarray) -> np.ndarray:
        """(R,) the greedy action at I of each run's policy."""

    def check_policy(self, policy: np.ndarray, runs: Runs) -> np.ndarray:
        """The policy as the kernels take it; ValueError if its shape does not fit ``runs``."""
        return policy

    # ----------------------------------------------------------------------------------------
    # Risk estimation

    @abstractmethod
    def td(
        self,
        policy: np.ndarray,
        runs: Runs,
        progress: Progress,
        episodes: int | None = None,
        chunker: Chunker | None = None,
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """TD(0) of each run's policy: the V(I) trace (R, L), the final P_fail (R,), env steps.
        ``episodes`` overrides ``risk.episodes`` (the one-episode call that loads the kernel)."""

    @abstractmethod
    def mc(
        self,
        policy: np.ndarray,
        streams: np.ndarray,
        episodes: int,
        group: np.ndarray | None = None,
        chunker: Chunker | None = None,
    ) -> MCCounts:
        """``episodes`` Monte Carlo rollouts from I of each policy row (row r: ``streams[r]``),
        capped at ``risk.max_steps``; ``group`` only balances threads."""

    def exact_values(self, policy: np.ndarray, travel: bool = False) -> dict[str, np.ndarray]:
        """Exact values of each policy from I (name -> (R,)); empty where the model is unknown.

        p_fail_exact (within the cap), p_timeout_exact, p_fail_exact_uncapped and, with
        ``travel``, travel_return_exact (uncapped) and travel_return_exact_capped,
        steps_exact_capped (within the cap).
        """
        return {}

    def estimate_risk(
        self,
        runs: Runs,
        policy: np.ndarray,
        methods: list[str] | None = None,
        progress: Progress = quiet,
    ) -> RiskResult:
        """P_fail of each run's policy by TD(0), Monte Carlo and (known models) exactly."""
        methods = methods or list(self.risk_methods)
        policy = self.check_policy(policy, runs)
        rk = self.exp.risk
        master = self.exp.train.seed
        res = RiskResult(runs, self.start_actions(policy), methods=methods)
        one = runs.first()  # one run, one episode: loads the kernel
        if "td" in methods and rk.episodes > 0:
            progress(f"risk: {self.td_label}, {runs.n} policies x {rk.episodes:,} episodes")
            res.loaded(self.td, policy[:1], one, quiet, episodes=1)
            ticker = progress_display.ticker("risk: TD(0)", runs.n)
            res.td_trace, res.p_fail_td, steps = res.timed(self.td, policy, runs, progress, chunker=ticker)
            res.env_steps += steps
        if "mc" in methods and rk.mc_episodes > 0:
            progress(f"risk: Monte Carlo, {runs.n} policies x {rk.mc_episodes:,} episodes")
            streams = runs.streams(master, rngmod.PHASE_MC)
            res.loaded(self.mc, policy[:1], streams[:1], 1, group=runs.group[:1])
            ticker = progress_display.ticker("risk: Monte Carlo", runs.n)
            res.mc = res.timed(self.mc, policy, streams, rk.mc_episodes, group=runs.group, chunker=ticker)
            res.env_steps += int(res.mc.steps.sum())
        if "exact" in methods:
            res.exact = self.exact_values(policy)
        return res

    def parse_methods(self, method: str | None) -> list[str]:
        """``--method td,mc`` -> ["td", "mc"]; BadInput for an unknown or inapplicable method."""
        if method is None:
            return list(self.risk_methods)
        methods = [m.strip() for m in method.split(",") if m.strip()]
        for m in methods:
            if m not in RISK_METHODS:
                raise BadInput(f"--method {m}: unknown method; choose from {', '.join(RISK_METHODS)}")
            if m not in self.risk_methods:
                raise BadInput(
                    f"--method {m}: does not apply to this world (applicable: {', '.join(self.risk_methods)})"
                )
        if not methods:
            raise BadInput(f"--method: give at least one of {', '.join(RISK_METHODS)}")
        return methods

    # ----------------------------------------------------------------------------------------
    # Policies riskrl did not learn (`riskrl evaluate`)

    def parse_evaluate_methods(self, method: str | None) -> list[str]:
        """``--method exact,mc`` of ``riskrl evaluate``; BadInput for one that does not apply."""
        if method is None:
            return list(self.evaluate_defaults)
        methods = [m.strip() for m in method.split(",") if m.strip()]
        for m in methods:
            if m not in self.evaluate_methods:
                raise BadInput(
                    f"--method {m}: not a method of evaluate in this world "
                    f"(choose from {', '.join(self.evaluate_methods)})"
                )
        if not methods:
            raise BadInput(f"--method: give at least one of {', '.join(self.evaluate_methods)}")
        return methods

    def read_foreign_policy(self, text: str, selection: Any) -> Any:
        """The policy named by ``text`` (a file or a callable), checked: a
        ``worlds.foreign.ForeignPolicy``; BadInput naming what is wrong."""
        raise BadInput(f"evaluate: the {self.name} world does not evaluate foreign policies")

    def evaluate_foreign(self, policy: Any, methods: list[str], progress: Progress = quiet) -> dict[str, Any]:
        """One row of evaluation.csv for a ``ForeignPolicy`` (risk_summary.csv column names),
        its estimates from the streams of seed index ``policy.seed``."""
        raise BadInput(f"evaluate: the {self.name} world does not evaluate foreign policies")

    def foreign_digest(self, policy: Any) -> bytes:
        """SHA-256 of what a ``ForeignPolicy`` does (not of its file), from which ``riskrl
        evaluate`` derives the policy's own default streams (``base.rng.content_seed``)."""
        raise BadInput(f"evaluate: the {self.name} world does not evaluate foreign policies")

    def robust_tables(self, etas: list[float], low: float, high: float) -> dict[str, pd.DataFrame]:
        """robust_optimal.csv and robust_policy.csv of ``solve --robust`` (as ``robust_values``)."""
        raise BadInput(f"--robust: applies to worlds with a known finite model, not the {self.name} world")

    def robust_values(self, policy: Any, low: float, high: float) -> dict[str, Any]:
        """Worst- and best-case P_fail of a ``ForeignPolicy`` when the success probability (the
        intended move's) is only known to lie in [low, high] (``evaluate --robust``)."""
        raise BadInput(f"--robust: applies to worlds with a known finite model, not the {self.name} world")

    # ----------------------------------------------------------------------------------------
    # Memory

    @abstractmethod
    def param_shape(self) -> tuple[int, ...]:
        """The shape of one run's params (Q table (S, A) or weights (A, F))."""

    def model_bytes(self) -> int:
        """Bytes of the model's arrays where they grow with the world (a grid's, per cell);
        counted before the model is built. 0: negligible."""
        return 0

    def memory_needs(
        self, train: bool = True, risk: bool = True, n_etas: int | None = None
    ) -> dict[str, int]:
        """Bytes the arrays of a command hold at once (``base.resources.check_memory``): the
        model, the params with the wrapper's reordered copy, the logs and the CSV frames made
        from them. Computed from the config alone (nothing is built or allocated)."""
        tr, rk = self.exp.train, self.exp.risk
        runs = (len(self.exp.run_groups) if n_etas is None else n_etas) * tr.seeds
        per_run = int(np.prod(self.param_shape())) * 8
        needs: dict[str, int] = {"params": 2 * runs * per_run}
        if self.model_bytes():
            needs["model"] = self.model_bytes()
        n_actions = 4
        if train:
            blocks = -(-tr.episodes // tr.log_every)
            # counts (3), steps, return, Q(I, .) (A) per block, reordered copy; train.csv frame.
            needs["training log"] = 2 * runs * blocks * (5 + n_actions) * 8
            needs["train.csv frame"] = 2 * runs * blocks * (10 + n_actions) * 8
            needs["schedules"] = 4 * tr.episodes * 8
            if self.exp.constraint is not None:  # the last K greedy policies (at most a param's size)
                needs["policy snapshots"] = runs * self.exp.constraint.snapshots * per_run
        if risk and rk.episodes:
            blocks = -(-rk.episodes // rk.log_every)
            needs["TD(0) values and trace"] = runs * (per_run // n_actions + blocks * 8)
            needs["risk.csv frame"] = 2 * runs * blocks * 5 * 8
        return needs

    # ----------------------------------------------------------------------------------------
    # Run-directory extras

    def extra_tables(self, result: TrainResult) -> dict[str, pd.DataFrame]:
        """Tables a training run writes besides train.csv (file name -> frame)."""
        return {}

    # ----------------------------------------------------------------------------------------
    # References

    def optimal_at_start(self) -> dict[float, OptimalAtStart]:
        """Per eta of the experiment, Q*(I, .) and the optimal policy's P_fail; empty where the
        model is not known exactly."""
        return {}

    @abstractmethod
    def reference_breakpoints(self, eta_max: float, progress: Progress = quiet) -> pd.DataFrame:
        """breakpoints.csv of the reference on [0, max(1, eta_max)]: eta -> optimal policy."""

    @abstractmethod
    def check_solve(self, deltas: list[float], resolution: int | None) -> None:
        """BadInput for ``riskrl solve`` options that do not apply to this world."""

    @abstractmethod
    def solve(
        self,
        deltas: list[float],
        eta_max: float | None,
        resolution: int | None,
        progress: Progress = quiet,
    ) -> SolveResult:
        """The tables of ``riskrl solve``."""

    @abstractmethod
    def tune_reference(self, delta: float, eta_top: float, progress: Progress = quiet) -> TuneReference:
        """The reference ``tune-eta`` reports beside its certified policy."""

    def default_eta_max(self) -> float:
        """Twice the largest eta of the config, at least 100."""
        return float(max(100.0, 2.0 * max(self.exp.rewards.eta or [0.0])))
