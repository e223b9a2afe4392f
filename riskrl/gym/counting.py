"""The envs an external benchmark method trains on: the Gymnasium env of a riskrl world, counted.

``env_factory(exp, counts)`` is what ``riskrl benchmark`` hands an external method
(``pipelines.benchmark_external``): each call returns a fresh ``gymnasium.make`` of the
``riskrl/`` id of the experiment's world (``WORLD_IDS``: grids ``riskrl/Grid-v0``, finite models
and racetracks ``riskrl/Finite-v0``, continuous worlds ``riskrl/Continuous-v0``), built from the
experiment itself (``experiment=exp``: its map, rewards and step cap ``risk.max_steps``), inside a
``StepCounter`` that adds every step to ``counts.steps`` and every episode (a reset followed by
at least one step) to ``counts.episodes``. One ``Counts`` is shared by every env of the factory,
so a method that builds several (a vector env of them) is counted in full. Steps taken around
the wrapper (``env.unwrapped.step``) are not seen: the wrapper counts what goes through it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium

import riskrl.gym  # noqa: F401  (registers the riskrl/ ids)
from riskrl.base.config import Experiment

# env.type -> the riskrl/ id whose env steps that world's model.
WORLD_IDS = {
    "grid": "riskrl/Grid-v0",
    "finite": "riskrl/Finite-v0",
    "racetrack": "riskrl/Finite-v0",
    "continuous": "riskrl/Continuous-v0",
}


@dataclass
class Counts:
    """What the envs of one factory were used for: env steps and episodes (those with a step)."""

    steps: int = 0
    episodes: int = 0
    envs: int = 0


class StepCounter(gymnasium.Wrapper):
    """Counts the steps and episodes taken through it into a shared ``Counts``."""

    def __init__(self, env: gymnasium.Env, counts: Counts):
        super().__init__(env)
        self.counts = counts
        self._fresh = False  # reset, and no step since: the next step begins an episode

    def reset(self, **kwargs: Any):
        self._fresh = True
        return self.env.reset(**kwargs)

    def step(self, action):
        if self._fresh:
            self.counts.episodes += 1
            self._fresh = False
        self.counts.steps += 1
        return self.env.step(action)


def env_id(exp: Experiment) -> str:
    """The ``riskrl/`` id of the experiment's world; KeyError for a world without one."""
    return WORLD_IDS[exp.env.type]


def env_factory(exp: Experiment, counts: Counts) -> Callable[[], gymnasium.Env]:
    """A function returning a fresh counted env of ``exp``'s world on every call."""
    name = env_id(exp)

    def make() -> gymnasium.Env:
        counts.envs += 1
        return StepCounter(gymnasium.make(name, experiment=exp), counts)

    return make
