"""The risk methods' names and outputs: the half of the risk-method registry that the layers
below the estimators read (io's run directories, the results classes, evaluate).

Each ``RiskOutputs`` entry says a method's name (a value of ``estimate-risk --method``), the
risk_summary.csv columns its results fill, the ``risk.*`` settings those results depend on (a
rerun that changes one drops the earlier results) and the per-episode trace file it writes, if
any. The estimators are the other half, ``worlds.risk.RISK_METHODS`` (a test checks that both
name the same methods, in the same order). Nothing outside these two modules spells a method's
name; code that treats one method apart names it by the constants below.

Adding a method: one ``RiskOutputs`` line here and one ``RiskMethod`` line in ``worlds.risk``.
"""

from __future__ import annotations

from dataclasses import dataclass

from riskrl.base.files import RISK_CSV

TD, MC, EXACT = "td", "mc", "exact"


@dataclass(frozen=True)
class RiskOutputs:
    name: str
    columns: tuple[str, ...]  # its risk_summary.csv columns (the first: its P_fail)
    settings: tuple[str, ...]  # the risk.* settings its results depend on
    trace: str | None = None  # the per-episode trace file it writes (a base.files name)


_OUTPUTS = (
    RiskOutputs(TD, ("p_fail_td",), ("episodes", "max_steps", "timeout", "log_every", "schedule"), RISK_CSV),
    RiskOutputs(
        MC,
        (
            "p_fail_mc",
            "p_fail_mc_low",
            "p_fail_mc_high",
            "p_timeout_mc",
            "mc_episodes",
            "travel_return_mc",
            "steps_mc",
        ),
        ("mc_episodes", "max_steps"),
    ),  # fmt: skip
    RiskOutputs(EXACT, ("p_fail_exact", "p_timeout_exact", "p_fail_exact_uncapped"), ("max_steps",)),
)
RISK_OUTPUTS: dict[str, RiskOutputs] = {o.name: o for o in _OUTPUTS}
NAMES: tuple[str, ...] = tuple(RISK_OUTPUTS)

__all__ = ["EXACT", "MC", "NAMES", "RISK_OUTPUTS", "TD", "RiskOutputs"]
