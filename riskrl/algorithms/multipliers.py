"""Online Lagrange multipliers learned beside the policy: dual ascent and the PID Lagrangian.

The learner (grid Q-learning, Algorithm 1, the continuous world's semi-gradient SARSA,
Algorithm 3, or its actor-critic for a free heading: ``QLearner`` / ``SarsaLearner`` /
``ActorCriticLearner``, their kernels kept in place) runs in chunks of
``update_every`` episodes; after each chunk every run's eta is updated from the chunk's
failure fraction ``c`` (the per-episode cost 1{entered an unsafe state}; with
``timeout_fails`` a capped episode counts as a failure too) against its threshold Delta:

* **dual ascent** (OmniSafe ``common/lagrange.py`` with direct assignment):
  ``eta <- clip(eta + lr * (c - Delta), 0, eta_max)``;
* **PID Lagrangian** (Stooke, Achiam & Abbeel, ICML 2020; rlpyt ``cppo_pid.py``): with
  ``e = c - Delta``, ``I <- max(0, I + ki * e)``, ``P <- ema * P + (1 - ema) * e``, the cost EMA
  ``C <- ema * C + (1 - ema) * c`` and ``D = max(0, C - C from d_delay updates ago)`` (the
  oldest kept while fewer updates have been made; it reacts to rising cost only),
  ``eta = clip(kp * P + I + kd * D, 0, eta_max)``.

The methods, their gains with defaults and bounds, and these rules are declared once, in the
registry ``base.multiplier_methods.METHODS`` (config validation, ``MultiplierSpec`` and ``update``
read it). Defaults and where they come from: ``update_every = 1000`` episodes (the paper's schedule block:
epsilon = alpha is constant within it, and each update sees 1,000 episodes, a P_fail error of
~0.015); dual ``lr = 5``, ``eta_init = 0``; PID ``kp = 20, ki = 2, kd = 0, ema = 0.95,
d_delay = 10``: the rlpyt structure with its EMA and delay defaults, the gains scaled up because
riskrl's eta prices a 0/1 failure against step costs of 1 (OmniSafe's Kp 0.1 / Ki 0.01 are for
costs summed over hundreds of steps); ``eta_max = 1000``. On the paper grid at Delta = 0.40
(LP eta* = 26.5) these end within a factor 2 of eta* in most seeds (``tests/test_multipliers.py``);
larger steps overshoot: the cost is the behaviour policy's, inflated by exploration early on, and
eta comes down slowly once the policy is safe (dual ``lr = 20`` ends near 65).

Chunking changes nothing else: with the multiplier held fixed the chunked run is bit-identical
to one call of the kernel (tested), because the kernel keeps each run's Q table and random
stream in place between calls and ``update_every`` is a multiple of ``log_every``.

Known behaviour, shown rather than hidden: a greedy policy's P_fail is a step function of eta,
so near eta* the last iterate alternates between the routes on either side of the breakpoint;
the constrained optimum is their mixture. ``OnlineResult.snapshots`` keeps the greedy policies
after the last ``snapshots`` updates; their uniform mixture (its exact values are the average of
theirs) is reported beside the last iterate.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np

from riskrl.algorithms.actor_critic import ActorCriticLearner, ActorCriticSpec
from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_TIMEOUT, EpisodeLog, RewardSpec, TrainSpec
from riskrl.algorithms.features import FeatureSpec
from riskrl.algorithms.q_learning import QLearner
from riskrl.algorithms.sarsa import SarsaLearner
from riskrl.base import multiplier_methods
from riskrl.base.multiplier_methods import MultiplierState, method_of
from riskrl.envs.continuous import ContinuousModel
from riskrl.envs.grid import GridModel


def _spec_class():
    """The NamedTuple of every setting of ``base.multiplier_methods`` (the registry, where the
    defaults are declared), with ``method`` first and ``timeout_fails`` after the gains."""
    gains = multiplier_methods.all_gains()
    names = ["method", *(g.name for g in gains[:-1]), "timeout_fails", gains[-1].name, "greedy_cost"]
    defaults = [multiplier_methods.DEFAULT, *(g.default for g in gains[:-1]), True, gains[-1].default, False]
    return namedtuple("MultiplierSpec", names, defaults=defaults)


class MultiplierSpec(_spec_class()):
    """How eta is learned (see the module docstring for the update rules and defaults): the
    ``method`` (a name of ``base.multiplier_methods.METHODS``), every method's gains,
    ``update_every`` (episodes per update, a multiple of train.log_every), ``timeout_fails`` (a
    capped episode counts as a failure: risk.timeout: fail), ``snapshots`` (greedy policies
    kept from the last updates) and ``greedy_cost`` (the update's cost is ``track``'s value of
    the chunk's greedy policy, not the training episodes' failure fraction: constraint.cost)."""

    __slots__ = ()

    @classmethod
    def from_config(
        cls, gains, method: str, timeout_fails: bool, greedy_cost: bool = False
    ) -> MultiplierSpec:
        """From a validated gains section (``base.config.Multiplier``, or an experiment's
        ``Constraint``, whose other keys are not the kernel's)."""
        kernel = ("method", "timeout_fails", "greedy_cost")
        own = {k: getattr(gains, k) for k in cls._fields if k not in kernel}
        return cls(method=method, timeout_fails=timeout_fails, greedy_cost=greedy_cost, **own)


def initial_state(spec: MultiplierSpec, n_runs: int) -> MultiplierState:
    return method_of(spec.method).initial(spec, n_runs)


def update(
    spec: MultiplierSpec, state: MultiplierState, cost: np.ndarray, delta: np.ndarray
) -> MultiplierState:
    """One multiplier update from the chunk's failure fractions ``cost`` (R,) against ``delta``."""
    return method_of(spec.method).update(spec, state, cost, delta)


def last_trained_eta(eta: np.ndarray, fail_frac: np.ndarray) -> np.ndarray:
    """(R,) the eta of each run's last chunk with episodes (``fail_frac`` finite): what its final
    policy was trained at. A run that diverged stopped in an earlier chunk than the others."""
    trained = np.isfinite(fail_frac)
    last = np.where(trained.any(axis=1), trained.shape[1] - 1 - np.argmax(trained[:, ::-1], axis=1), -1)
    return eta[np.arange(len(eta)), last]


def hold(new: MultiplierState, old: MultiplierState, mask: np.ndarray) -> MultiplierState:
    """``new`` with the runs of ``mask`` kept at ``old`` (every (R,) array of the state: eta, I,
    P and the cost EMA; the history of cost EMAs goes on)."""
    return new._replace(
        **{
            f: np.where(mask, getattr(old, f), getattr(new, f))
            for f in new._fields
            if isinstance(getattr(new, f), np.ndarray)
        }
    )


class OnlineResult(NamedTuple):
    params: np.ndarray  # (R, ...) final Q tables (R, S, A) or weights (R, A, F)
    log: EpisodeLog  # as the learner's, over all episodes
    eta: np.ndarray  # (R, U) eta used in each chunk (U updates)
    fail_frac: np.ndarray  # (R, U) the failure fraction of each chunk (NaN: no episode, diverged)
    snapshots: np.ndarray  # (R, K, ...) greedy policies after the last K chunks
    final_eta: np.ndarray  # (R,) eta after the last update
    tracked: np.ndarray  # (R, U) ``track`` of the greedy policy after each chunk (NaN: none)
    diverged: np.ndarray  # (R,) bool


class ChunkLearner(Protocol):
    """A learner whose runs stay in place between chunks (``QLearner``, ``SarsaLearner``)."""

    episodes: int  # the length of its schedule
    settings: TrainSpec

    def run(self, eta: np.ndarray, first: int, last: int) -> EpisodeLog: ...

    def greedy(self) -> np.ndarray: ...

    def result(self) -> tuple[np.ndarray, EpisodeLog, np.ndarray]: ...


def learn_online(
    learner: ChunkLearner,
    delta: np.ndarray,
    spec: MultiplierSpec,
    track: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> OnlineResult:
    """Run ``learner`` in chunks of ``spec.update_every`` episodes, updating each run's eta
    against its ``delta`` after every chunk. ``track(policy, k)`` (optional) gives a value per
    run, e.g. the exact P_fail, of the greedy policies after chunk k; with ``spec.greedy_cost``
    that value is the update's cost (the training episodes' failure fraction is still logged)."""
    episodes, log_every = learner.episodes, learner.settings.log_every
    chunk = int(spec.update_every)
    if chunk < 1 or chunk % log_every:
        raise ValueError(f"update_every {chunk} must be a positive multiple of log_every {log_every}")
    if spec.greedy_cost and track is None:
        raise ValueError("greedy_cost needs track: the greedy policy's P_fail is the cost")
    delta = np.asarray(delta, dtype=float)
    etas, fails, snaps, tracked = [], [], [], []
    state = initial_state(spec, len(delta))
    for first in range(0, episodes, chunk):
        last = min(first + chunk, episodes)
        part = learner.run(state.eta, first, last)
        failed = part.counts[:, :, OUTCOME_FAIL].sum(axis=1)
        if spec.timeout_fails:
            failed = failed + part.counts[:, :, OUTCOME_TIMEOUT].sum(axis=1)
        n = part.counts.sum(axis=(1, 2))
        with np.errstate(invalid="ignore", divide="ignore"):
            cost = np.where(n > 0, failed / n, np.nan)  # n == 0: the run diverged
        etas.append(state.eta)
        fails.append(cost)
        policy = learner.greedy()
        snaps = [*snaps, policy][-spec.snapshots :]
        tracked.append(track(policy, len(etas) - 1) if track else np.full(len(delta), np.nan))
        stopped = np.isnan(cost)  # diverged: no episode, no cost; the multiplier is held
        if spec.greedy_cost:
            cost = np.asarray(tracked[-1], dtype=float)
        new = update(spec, state, np.where(stopped, delta, cost), delta)
        state = hold(new, state, stopped) if stopped.any() else new
    params, log, diverged = learner.result()
    return OnlineResult(
        params, log, np.stack(etas, axis=1), np.stack(fails, axis=1), np.stack(snaps, axis=1),
        state.eta, np.stack(tracked, axis=1), diverged,
    )  # fmt: skip


def q_learning_online(
    model: GridModel,
    rewards: RewardSpec,
    delta: np.ndarray,
    epsilon: np.ndarray,
    alpha: np.ndarray,
    settings: TrainSpec,
    spec: MultiplierSpec,
    rng: np.ndarray,
    track: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> OnlineResult:
    """Q-learning of ``len(delta)`` runs, each with its eta learned online against its Delta;
    snapshots are greedy actions (R, K, S). ``rng`` (R, 4) is copied, not advanced."""
    learner = QLearner(model, rewards, epsilon, alpha, settings, rng, np.asarray(delta, float))
    return learn_online(learner, delta, spec, track)


def actor_critic_online(
    model: ContinuousModel,
    features: FeatureSpec,
    rewards: RewardSpec,
    delta: np.ndarray,
    alpha: np.ndarray,
    settings: ActorCriticSpec,
    spec: MultiplierSpec,
    rng: np.ndarray,
    track: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> OnlineResult:
    """The actor-critic (``algorithms.actor_critic``) of ``len(delta)`` runs with eta learned
    online; snapshots are weights (R, K, 2, F). The cost is the failure rate of the chunk's
    training episodes from I (exploring starts are not logged). A run that diverges keeps its
    eta from then on, as SARSA's."""
    group = np.asarray(delta, float)
    learner = ActorCriticLearner(model, features, rewards, alpha, settings, rng, group)
    return learn_online(learner, delta, spec, track)


def sarsa_online(
    model: ContinuousModel,
    features: FeatureSpec,
    rewards: RewardSpec,
    delta: np.ndarray,
    epsilon: np.ndarray,
    alpha: np.ndarray,
    settings: TrainSpec,
    spec: MultiplierSpec,
    rng: np.ndarray,
    track: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> OnlineResult:
    """Semi-gradient SARSA of ``len(delta)`` runs with eta learned online; snapshots are
    weights (R, K, A, F). A run that diverges keeps its eta from then on (no episodes, no cost)."""
    group = np.asarray(delta, float)
    learner = SarsaLearner(model, features, rewards, epsilon, alpha, settings, rng, group)
    return learn_online(learner, delta, spec, track)
