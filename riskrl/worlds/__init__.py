"""Worlds: the one place that knows a grid from a continuous world.

``world_of(exp)`` returns the world of a validated experiment; everything above this package
asks the world (its model, learner, estimators, policy, reference, labels and run-directory
files) and never branches on its type. A new world is one new module here with a ``World``
subclass, registered in ``WORLDS`` under its ``env.type`` (and its config model in
``riskrl.base.config``). See ``worlds.base`` for the interface.
"""

from __future__ import annotations

from riskrl.base.config import Experiment
from riskrl.worlds.base import OptimalAtStart, Progress, ReferenceKind, SolveResult, TuneReference, World
from riskrl.worlds.continuous import ContinuousWorld
from riskrl.worlds.finite import FiniteWorld
from riskrl.worlds.grid import GridWorld
from riskrl.worlds.racetrack import RacetrackWorld
from riskrl.worlds.runs import (
    METHOD_COLUMNS,
    METHOD_SETTINGS,
    OnlineLog,
    RiskResult,
    RunResults,
    Runs,
    TrainResult,
    mc_table,
    outcome_fractions,
)

WORLDS: dict[str, type[World]] = {
    w.name: w for w in (GridWorld, ContinuousWorld, FiniteWorld, RacetrackWorld)
}


def world_of(exp: Experiment) -> World:
    """The world of an experiment (by ``env.type``)."""
    return WORLDS[exp.env.type](exp)


__all__ = [
    "METHOD_COLUMNS",
    "METHOD_SETTINGS",
    "WORLDS",
    "ContinuousWorld",
    "FiniteWorld",
    "GridWorld",
    "RacetrackWorld",
    "OnlineLog",
    "OptimalAtStart",
    "Progress",
    "ReferenceKind",
    "RiskResult",
    "RunResults",
    "Runs",
    "SolveResult",
    "TrainResult",
    "TuneReference",
    "World",
    "mc_table",
    "outcome_fractions",
    "world_of",
]
