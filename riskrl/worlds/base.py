"""The World interface: everything that differs between a grid and a continuous world.

A ``World`` is built from a validated experiment (``worlds.world_of(exp)``) and knows

* its model (``model``: the arrays the kernels read) and its learner's name (``learner``: the
  registry ``worlds.learners``; ``worlds.training.train`` trains the runs it is given);
* its estimators (``td``, ``mc`` and, where the model is known, ``exact_values``), which the
  registry ``worlds.risk`` runs (``estimate_risk``), and ``online_values`` / ``judge``;
* its *policy*: one array per run, whatever the world acts on -- greedy actions (R, S) on a
  grid, SARSA weights (R, A, F) in the continuous world -- always called ``policy``, made from
  the learned ``params`` by ``policy_from_params``; and the greedy action at the start
  (``start_actions``);
* its reference (``reference_kind``: exact solver or DP approximation; ``reference_breakpoints``,
  ``solve``, ``tune_reference``);
* what ``riskrl evaluate`` can do with foreign policies (``foreign``);
* its labels and its run-directory extras (``params_file``, ``extra_tables``).

Everything above this package (io, report, pipelines, cli) asks the world and never branches on
the world's type. Runs are the (eta, seed) pairs of an experiment, flattened eta-major: run
``r = e * N + i`` is eta ``etas[e]`` and seed index ``seeds[i]``; seed index ``i`` uses the
random streams of ``riskrl.base.rng`` for that index whatever else runs beside it.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from riskrl.algorithms.common import Chunker
from riskrl.algorithms.mc import MCCounts
from riskrl.base.config import Experiment
from riskrl.base.errors import BadInput
from riskrl.base.stats import wilson_interval
from riskrl.worlds.runs import Runs, TrainResult, mc_table

if TYPE_CHECKING:  # pandas (~0.4 s) only where a table is made: import riskrl.gym does without it
    import pandas as pd

Progress = Callable[[str], None]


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
    def exact(self) -> bool:
        """Whether the model is known exactly (exact per-policy values, exact optimum)."""
        return self is ReferenceKind.EXACT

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


@dataclass(frozen=True)
class ForeignMethods:
    """What ``riskrl evaluate`` can do with a policy riskrl did not learn, in one world: the
    methods it computes (``methods``, ``defaults``), reading and checking a policy (``read``:
    text, selection -> ``worlds.foreign.ForeignPolicy``), one row of evaluation.csv
    (``evaluate``: policy, methods, progress), the SHA-256 of what a policy does (``digest``,
    from which its default streams are derived: ``base.rng.content_seed``) and its interval-model
    P_fail (``robust``: policy, low, high; None where the model is not finite); the Monte Carlo
    of its lattice or callable policies (``rollouts``) and the check of a callable's output
    (``check_callable``): what ``riskrl benchmark`` judges an external method's policy by."""

    world: str  # the world's name, for messages
    methods: tuple[str, ...] = ()
    defaults: tuple[str, ...] = ()
    read: Callable[[str, Any], Any] | None = None
    evaluate: Callable[..., dict[str, Any]] | None = None
    digest: Callable[[Any], bytes] | None = None
    robust: Callable[[Any, float, float], dict[str, Any]] | None = None
    # Monte Carlo of a lattice or callable policy (policy, master, seed index, phase, episodes ->
    # MCCounts) and the check of a callable's output at the start (policy, what -> None).
    rollouts: Callable[[Any, int, int, int, int], Any] | None = None
    check_callable: Callable[[Any, str], None] | None = None

    def _refuse(self) -> None:
        raise BadInput(f"evaluate: the {self.world} world does not evaluate foreign policies")

    def read_policy(self, text: str, selection: Any) -> Any:
        """The policy named by ``text`` (a file or a callable), checked; BadInput naming what is wrong."""
        if self.read is None:
            self._refuse()
        return self.read(text, selection)

    def evaluate_policy(self, policy: Any, methods: list[str], progress: Progress = quiet) -> dict[str, Any]:
        """One row of evaluation.csv (risk_summary.csv column names), its estimates from the
        streams of seed index ``policy.seed``."""
        if self.evaluate is None:
            self._refuse()
        return self.evaluate(policy, methods, progress)

    def policy_digest(self, policy: Any) -> bytes:
        if self.digest is None:
            self._refuse()
        return self.digest(policy)

    def robust_values(self, policy: Any, low: float, high: float) -> dict[str, Any]:
        """Worst- and best-case P_fail when the success probability (the intended move's) is
        only known to lie in [low, high] (``evaluate --robust``)."""
        if self.robust is None:
            raise BadInput(
                f"--robust: applies to worlds with a known finite model, not the {self.world} world"
            )
        return self.robust(policy, low, high)

    def parse_methods(self, method: str | None) -> list[str]:
        """``--method exact,mc`` of ``riskrl evaluate``; BadInput for one that does not apply."""
        if method is None:
            return list(self.defaults)
        methods = [m.strip() for m in method.split(",") if m.strip()]
        for m in methods:
            if m not in self.methods:
                raise BadInput(
                    f"--method {m}: not a method of evaluate in this world "
                    f"(choose from {', '.join(self.methods)})"
                )
        if not methods:
            raise BadInput(f"--method: give at least one of {', '.join(self.methods)}")
        return methods


class World(ABC):
    """One kind of world; see the module docstring. Subclasses set the class attributes.

    The interface is small on purpose (``tests/test_layout.py`` counts it): learning lives in
    ``worlds.training`` and ``worlds.learners``, risk estimation in ``worlds.risk``, the memory
    estimate in ``memory_needs`` below; what is left is what differs between worlds."""

    name: ClassVar[str]  # the experiment's env.type
    learner: ClassVar[str]  # the experiment's train.algorithm (``worlds.learners.LEARNERS``)
    action_names: tuple[str, ...]  # how tables and figures name the actions (class attribute or property)
    # The actions whose Q(I, a) the report follows while learning (the routes worth comparing).
    report_actions: tuple[str, ...]
    reference_kind: ClassVar[ReferenceKind]
    risk_methods: ClassVar[tuple[str, ...]]  # the estimate-risk methods that apply (``worlds.risk``)
    td_label: ClassVar[str]  # how progress lines name the TD estimator
    params_file: ClassVar[str]  # run-directory file of the learned params (npz)
    params_key: ClassVar[str]  # their array name in it
    can_diverge: ClassVar[bool]  # whether the learner flags runs that diverged
    track_label: str  # how a constrained training computes each update's P_fail (``online_values``)
    # The risk.* keys that the training of a constrained run reads, and what for (the
    # multiplier's cost rule, its tracking): config.yaml must keep them as trained.
    online_risk_keys: ClassVar[dict[str, str]]

    def __init__(self, exp: Experiment):
        self.exp = exp

    # ----------------------------------------------------------------------------------------
    # The policy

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
    # Estimators (``worlds.risk.estimate_risk`` runs the ones asked for)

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

    @abstractmethod
    def online_values(
        self, policy: np.ndarray, runs: Runs, part: tuple[int, ...]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(R,) P_fail and travel return of the greedy policies a constrained training tracks
        (``track_label`` says how): exact and uncapped where the model is known, else Monte Carlo
        from the PHASE_TRACK stream ``part`` ((0, k): update k; (1, j): the mixture's member j)."""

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

    # ----------------------------------------------------------------------------------------
    # Policies riskrl did not learn (`riskrl evaluate`)

    @property
    def foreign(self) -> ForeignMethods:
        """What ``riskrl evaluate`` can do in this world (none by default)."""
        return ForeignMethods(self.name)

    # ----------------------------------------------------------------------------------------
    # Memory (``memory_needs`` below)

    @abstractmethod
    def param_shape(self) -> tuple[int, ...]:
        """The shape of one run's params (Q table (S, A) or weights (A, F))."""

    def model_bytes(self) -> int:
        """Bytes of the model's arrays where they grow with the world (a grid's, per cell);
        counted before the model is built. 0: negligible."""
        return 0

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

    def robust_tables(self, etas: list[float], low: float, high: float) -> dict[str, pd.DataFrame]:
        """robust_optimal.csv and robust_policy.csv of ``solve --robust`` (as ``robust_values``)."""
        raise BadInput(f"--robust: applies to worlds with a known finite model, not the {self.name} world")

    @abstractmethod
    def tune_reference(self, delta: float, eta_top: float, progress: Progress = quiet) -> TuneReference:
        """The reference ``tune-eta`` reports beside its certified policy."""

    def constrained_reference(
        self, deltas: list[float], eta_max: float, progress: Progress = quiet
    ) -> dict[float, ConstrainedReference]:
        """The reference optimum of every Delta (``eta_max``: the top of an eta sweep, where one
        is needed)."""
        raise BadInput(f"the {self.name} world has no constrained reference")


# --------------------------------------------------------------------------------------------
# What every world computes the same way from its interface


def default_eta_max(exp: Experiment) -> float:
    """Twice the largest eta of the config, at least 100."""
    return float(max(100.0, 2.0 * max(exp.rewards.eta or [0.0])))


def trained_risk_keys(world: World) -> dict[str, str]:
    """``risk.KEY`` -> what for, of the risk keys this experiment's training reads
    (``online_risk_keys`` with a constraint section; none with fixed etas)."""
    if world.exp.constraint is None:
        return {}
    return {f"risk.{k}": why for k, why in world.online_risk_keys.items()}


def memory_needs(
    world: World, train: bool = True, risk: bool = True, n_etas: int | None = None
) -> dict[str, int]:
    """Bytes the arrays of a command hold at once (``base.resources.check_memory``): the
    model, the params with the wrapper's reordered copy, the logs and the CSV frames made
    from them. Computed from the config alone (nothing is built or allocated)."""
    exp = world.exp
    tr, rk = exp.train, exp.risk
    runs = (len(exp.run_groups) if n_etas is None else n_etas) * tr.seeds
    per_run = int(np.prod(world.param_shape())) * 8
    needs: dict[str, int] = {"params": 2 * runs * per_run}
    if world.model_bytes():
        needs["model"] = world.model_bytes()
    n_actions = 4
    if train:
        blocks = -(-tr.episodes // tr.log_every)
        # counts (3), steps, return, Q(I, .) (A) per block, reordered copy; train.csv frame.
        needs["training log"] = 2 * runs * blocks * (5 + n_actions) * 8
        needs["train.csv frame"] = 2 * runs * blocks * (10 + n_actions) * 8
        needs["schedules"] = 4 * tr.episodes * 8
        if exp.constraint is not None:  # the last K greedy policies (at most a param's size)
            needs["policy snapshots"] = runs * exp.constraint.snapshots * per_run
    if risk and rk.episodes:
        blocks = -(-rk.episodes // rk.log_every)
        needs["TD(0) values and trace"] = runs * (per_run // n_actions + blocks * 8)
        needs["risk.csv frame"] = 2 * runs * blocks * 5 * 8
    return needs
