"""The registry of learners (``train.algorithm``): each declared once, in ``LEARNERS``.

An entry holds what a learner is to the rest of riskrl: its name, how progress lines describe it,
its kernel (``learn``: every run of a ``Runs`` at its fixed eta), its kernel with an online
multiplier (``online``; None: ``constraint:`` is not wired to it) and, where the learner decides
what the world's policy is (the continuous world's SARSA weights or actor-critic heading), the
policy's rows, its start actions, its Monte Carlo and the risk methods that apply to it. The
training loop around the kernels (timing, progress, the online log) is ``worlds.training``; the
worlds each learner fits (and the config checks that need no kernel) are
``base.config.LEARNERS``, which config validation reads (``base`` cannot import the kernels):
``tests/test_layout.py`` checks that the two tables name the same learners.

Adding a learner: write its kernel wrapper in ``algorithms/`` (one module), add one ``Learner``
line below and its rule in ``base.config.LEARNERS``. Nothing outside these tables compares a
learner's name as a string (``tests/test_layout.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from riskrl.algorithms.actor_critic import ActorCriticSpec, actor_critic, mc_mean_heading
from riskrl.algorithms.mc import MCCounts, mc_continuous
from riskrl.algorithms.multipliers import actor_critic_online, q_learning_online, sarsa_online
from riskrl.algorithms.q_learning import q_learning
from riskrl.algorithms.sarsa import sarsa, start_actions
from riskrl.algorithms.td import td_heading
from riskrl.base.config import LEARNERS as CONFIG_LEARNERS
from riskrl.base.config import LearnerRule
from riskrl.base.risk_methods import MC, TD
from riskrl.envs.continuous import action_labels, has_speed

# world: the ``World`` the learner runs in (its ``model``, ``exp`` and, continuous, ``spec``).
Learn = Callable[
    ..., tuple
]  # (world, runs, rewards, settings, values, streams, chunker) -> (params, log, diverged)
Online = Callable[..., Any]  # (world, delta, rewards, settings, values, streams, spec, track) -> OnlineResult


@dataclass(frozen=True)
class Learner:
    """One ``train.algorithm``; see the module docstring. ``rows``, ``start_actions``, ``mc`` and
    ``risk_methods`` are None where the world's own apply (a Q table's greedy actions)."""

    name: str
    text: Callable[[Any], str]  # world -> how progress lines name the learner
    learn: Learn
    online: Online | None = None
    rows: Callable[[Any], tuple[str, ...]] | None = None  # the params' rows (the log's q_start columns)
    start_actions: Callable[[Any, np.ndarray], np.ndarray] | None = None  # (world, policy) -> (R,)
    mc: Callable[..., MCCounts] | None = None  # (world, policy, rewards, streams, episodes, group, chunker)
    td: Callable[..., tuple] | None = None  # (world, policy, alpha, settings, streams, group, chunker)
    risk_methods: tuple[str, ...] | None = None

    @property
    def rule(self) -> LearnerRule:
        """What config validation knows of it: the worlds it fits, the action set it needs,
        whether online multipliers are wired to it, its options section."""
        return CONFIG_LEARNERS[self.name]


def _q_learn(world, runs, rewards, settings, values, streams, chunker=None):
    q, log = q_learning(world.model, rewards, runs.eta, values, values, settings, streams, chunker)
    return q, log, np.zeros(runs.n, dtype=bool)


def _q_online(world, delta, rewards, settings, values, streams, spec, track=None):
    return q_learning_online(world.model, rewards, delta, values, values, settings, spec, streams, track)


def _sarsa_learn(world, runs, rewards, settings, values, streams, chunker=None):
    return sarsa(world.model, world.spec, rewards, runs.eta, values, values, settings, streams, chunker)


def _sarsa_online(world, delta, rewards, settings, values, streams, spec, track=None):
    return sarsa_online(
        world.model, world.spec, rewards, delta, values, values, settings, spec, streams, track
    )


def _sarsa_mc(world, policy, rewards, streams, episodes, group, chunker):
    return mc_continuous(
        world.model, world.spec, policy, rewards, episodes, world.exp.risk.max_steps, streams, group, chunker
    )


def _ac_spec(world, settings) -> ActorCriticSpec:
    opts = world.exp.train.actor_critic
    return ActorCriticSpec(
        *settings, opts.std, opts.actor_ratio, opts.explore, opts.natural, opts.std_final or 0.0
    )


def _ac_learn(world, runs, rewards, settings, values, streams, chunker=None):
    spec = _ac_spec(world, settings)
    return actor_critic(world.model, world.spec, rewards, runs.eta, values, spec, streams, chunker)


def _ac_online(world, delta, rewards, settings, values, streams, spec, track=None):
    return actor_critic_online(
        world.model, world.spec, rewards, delta, values, _ac_spec(world, settings), spec, streams, track
    )


def _risk_std(world) -> float:
    """The heading std of the policy the actor-critic's risk is estimated for: 0 for the mean
    heading (``risk_policy: mean``), the training's last std for the stochastic policy."""
    opts = world.exp.train.actor_critic
    return RISK_POLICY_STD[opts.risk_policy](opts)


def _std_text(opts) -> str:
    return f"{opts.std:g}" if opts.std_final is None else f"{opts.std:g} annealed to {opts.std_final:g}"


# The stochastic policy's std: the one training ends with (std_final when the std anneals).
RISK_POLICY_STD = {"mean": lambda opts: 0.0, "stochastic": lambda opts: float(opts.std_final or opts.std)}


def _ac_mc(world, policy, rewards, streams, episodes, group, chunker):
    return mc_mean_heading(
        world.model, world.spec, policy, rewards, episodes, world.exp.risk.max_steps, streams, group, chunker,
        _risk_std(world),
    )  # fmt: skip


def _ac_td(world, policy, alpha, settings, streams, group, chunker):
    return td_heading(
        world.model, world.spec, policy, alpha, settings, streams, group, chunker, _risk_std(world)
    )


_LEARNERS = (
    Learner("q_learning", lambda w: "q_learning", _q_learn, _q_online),
    Learner(
        "sarsa",
        lambda w: f"sarsa ({w.exp.features.type} features, {w.spec.n_features} per action)",
        _sarsa_learn,
        _sarsa_online,
        rows=lambda w: action_labels(w.exp.env),
        start_actions=lambda w, policy: start_actions(w.spec, policy, w.model.start),
        mc=_sarsa_mc,
        risk_methods=(TD, MC),
    ),
    # The actor-critic's "start action" is its mean heading mu(I): the column ``q_start_mu`` of
    # train.csv (radians, unwrapped); its start_action column names that column ("mu"). With a
    # speed factor a third row: ``q_start_speed``, the greedy speed logistic(mu_u(I)).
    Learner(
        "actor_critic",
        lambda w: (
            f"one-step actor-critic (Gaussian heading{' and logistic speed' if has_speed(w.model) else ''}, "
            f"std {_std_text(w.exp.train.actor_critic)} rad, "
            f"{w.exp.features.type} features, {w.spec.n_features} per row; risk of the "
            f"{'mean heading' if _risk_std(w) == 0 else 'stochastic policy'})"
        ),
        _ac_learn,
        _ac_online,
        rows=lambda w: ("v", "mu", "speed") if has_speed(w.model) else ("v", "mu"),
        start_actions=lambda w, policy: np.ones(len(policy), dtype=np.int64),
        mc=_ac_mc,
        td=_ac_td,
        risk_methods=(TD, MC),
    ),
)

LEARNERS: dict[str, Learner] = {lr.name: lr for lr in _LEARNERS}


def learner_of(name: str) -> Learner:
    """The registry entry of ``train.algorithm`` (config validation has checked the name)."""
    return LEARNERS[name]


__all__ = ["LEARNERS", "Learner", "learner_of"]
