"""The commands a sweep cell may run: one registry, ``CELL_COMMANDS``, each entry declared once.

A cell command says which ``options`` it takes (and checks them), how it loads the cell's
experiment (as the command itself would), how it runs a whole cell into its directory, which of
its tables ``sweep.csv`` gathers, and whether a cell may be split into seed blocks (only when
seed i's results do not depend on the seeds beside it). Adding one is one ``CellCommand`` here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from riskrl import io
from riskrl.base.config import Experiment, load_experiment
from riskrl.pipelines.frontier import FRONTIER_CSV, frontier, frontier_experiment, frontier_spec
from riskrl.pipelines.train import run
from riskrl.pipelines.tune import TUNE_CSV, TuneSettings, tune_eta


@dataclass(frozen=True)
class CellCommand:
    name: str
    options: frozenset[str]  # the keys its ``options:`` may hold
    table: str  # its table in each cell directory that sweep.csv gathers
    splits: bool  # a cell may be split into seed blocks (seeds_per_task)
    load: Callable[[Path, list[str], dict[str, Any]], Experiment]  # the cell's experiment
    run_cell: Callable[[Path, list[str], dict[str, Any], Path], None]  # the whole cell into ``out``
    check: Callable[[dict[str, Any], list[str]], None] = lambda options, keys: None  # ValueError

    def check_options(self, options: dict[str, Any], keys: list[str]) -> None:
        """ValueError (one line, naming the key) for options this command does not take."""
        bad = set(options) - self.options
        if bad:
            raise ValueError(f"options: {sorted(bad)[0]} does not apply to {self.name}")
        self.check(options, keys)


def frontier_specs(options: dict[str, Any]) -> tuple[str | None, str | None]:
    """The --eta and --delta specs of a frontier cell (YAML may have made them numbers)."""
    eta, delta = options.get("eta"), options.get("delta")
    return (None if eta is None else str(eta)), (None if delta is None else str(delta))


def _check_frontier(options: dict[str, Any], keys: list[str]) -> None:
    if ("eta" in options) == ("delta" in options):
        raise ValueError("options.eta: frontier needs an eta spec, e.g. 0:60:7, or a delta spec (not both)")
    dropped, which, does = (  # keys the frontier's --eta / --delta would overwrite
        ("constraint", "eta", "sets fixed etas, dropping the constraint section")
        if "eta" in options
        else ("rewards.eta", "delta", "sets the Deltas, dropping rewards.eta")
    )
    for key in keys:
        if key == dropped or key.startswith(dropped + "."):
            raise ValueError(
                f"grid / zip / set: {key} has no effect in a frontier sweep with options.{which} (it {does})"
            )


def _check_tune(options: dict[str, Any], keys: list[str]) -> None:
    if "delta" not in options:
        raise ValueError("options.delta: tune-eta needs a delta")


def _run_run(experiment: Path, overrides: list[str], options: dict[str, Any], out: Path) -> None:
    run(experiment, out, overrides, force=True)


def _run_frontier(experiment: Path, overrides: list[str], options: dict[str, Any], out: Path) -> None:
    eta, delta = frontier_specs(options)
    frontier(experiment, eta, out, overrides, force=True, delta=delta)


def _run_tune(experiment: Path, overrides: list[str], options: dict[str, Any], out: Path) -> None:
    tune_eta(experiment, TuneSettings(**options), out, overrides, force=True)


CELL_COMMANDS: dict[str, CellCommand] = {
    c.name: c
    for c in (
        CellCommand("run", frozenset(), io.RISK_SUMMARY_CSV, True,
                    lambda e, o, opts: load_experiment(e, o), _run_run),
        CellCommand("frontier", frozenset({"eta", "delta"}), FRONTIER_CSV, False,
                    lambda e, o, opts: frontier_experiment(e, o, frontier_spec(*frontier_specs(opts))),
                    _run_frontier, _check_frontier),
        CellCommand("tune-eta", frozenset({"delta", "confidence", "eta_max", "mixture"}), TUNE_CSV, False,
                    lambda e, o, opts: load_experiment(e, o), _run_tune, _check_tune),
    )
}  # fmt: skip
