"""The registry of risk-estimation methods (``estimate-risk --method``): each declared once, in
``RISK_METHODS``, with how it estimates P_fail of every run's policy through the world's
estimators (``World.td``, ``World.mc``, ``World.exact_values``).

``estimate_risk`` runs the ones asked for, in the registry's order; ``parse_methods`` reads
``--method td,mc``. A world says which apply (``World.risk_methods``). Adding a method: its
estimator on the worlds it fits and one ``RiskMethod`` line below (its result in ``RiskResult``
and its columns in ``io``). Nothing outside this module compares a method's name as a string
(``tests/test_layout.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from riskrl.base import progress as progress_display
from riskrl.base import rng as rngmod
from riskrl.base.errors import BadInput
from riskrl.base.risk_methods import EXACT, MC, TD
from riskrl.worlds.base import Progress, World, quiet
from riskrl.worlds.runs import RiskResult, Runs


@dataclass(frozen=True)
class RiskMethod:
    """One estimator: its name and ``estimate(world, runs, policy, res, progress)``, which
    fills its part of ``res`` (``RiskResult``)."""

    name: str
    estimate: Callable[[World, Runs, np.ndarray, RiskResult, Progress], None]


def _td(world: World, runs: Runs, policy: np.ndarray, res: RiskResult, progress: Progress) -> None:
    rk = world.exp.risk
    if rk.episodes <= 0:
        return
    progress(f"risk: {world.td_label}, {runs.n} policies x {rk.episodes:,} episodes")
    res.loaded(
        world.td, policy[:1], runs.first(), quiet, episodes=1
    )  # one run, one episode: loads the kernel
    ticker = progress_display.ticker("risk: TD(0)", runs.n)
    res.td_trace, res.p_fail_td, steps = res.timed(world.td, policy, runs, progress, chunker=ticker)
    res.env_steps += steps


def _mc(world: World, runs: Runs, policy: np.ndarray, res: RiskResult, progress: Progress) -> None:
    rk = world.exp.risk
    if rk.mc_episodes <= 0:
        return
    progress(f"risk: Monte Carlo, {runs.n} policies x {rk.mc_episodes:,} episodes")
    streams = runs.streams(world.exp.train.seed, rngmod.PHASE_MC)
    res.loaded(world.mc, policy[:1], streams[:1], 1, group=runs.group[:1])
    ticker = progress_display.ticker("risk: Monte Carlo", runs.n)
    res.mc = res.timed(world.mc, policy, streams, rk.mc_episodes, group=runs.group, chunker=ticker)
    res.env_steps += int(res.mc.steps.sum())


def _exact(world: World, runs: Runs, policy: np.ndarray, res: RiskResult, progress: Progress) -> None:
    res.exact = world.exact_values(policy)


_METHODS = (  # base.risk_methods.RISK_OUTPUTS: the same methods, in the same order
    RiskMethod(TD, _td),
    RiskMethod(MC, _mc),
    RiskMethod(EXACT, _exact),
)
RISK_METHODS: dict[str, RiskMethod] = {m.name: m for m in _METHODS}
NAMES: tuple[str, ...] = tuple(RISK_METHODS)


def estimate_risk(
    world: World,
    runs: Runs,
    policy: np.ndarray,
    methods: list[str] | None = None,
    progress: Progress = quiet,
) -> RiskResult:
    """P_fail of each run's policy by the chosen methods (default: every one that applies to the
    world), in the registry's order: TD(0), Monte Carlo and (known models) exactly."""
    methods = methods or list(world.risk_methods)
    policy = world.check_policy(policy, runs)
    res = RiskResult(runs, world.start_actions(policy), methods=methods)
    for m in _METHODS:
        if m.name in methods:
            m.estimate(world, runs, policy, res, progress)
    return res


def parse_methods(world: World, method: str | None) -> list[str]:
    """``--method td,mc`` -> ["td", "mc"]; BadInput for an unknown or inapplicable method."""
    if method is None:
        return list(world.risk_methods)
    methods = [m.strip() for m in method.split(",") if m.strip()]
    for m in methods:
        if m not in RISK_METHODS:
            raise BadInput(f"--method {m}: unknown method; choose from {', '.join(NAMES)}")
        if m not in world.risk_methods:
            raise BadInput(
                f"--method {m}: does not apply to this world (applicable: {', '.join(world.risk_methods)})"
            )
    if not methods:
        raise BadInput(f"--method: give at least one of {', '.join(NAMES)}")
    return methods


__all__ = ["NAMES", "RISK_METHODS", "RiskMethod", "estimate_risk", "parse_methods"]
