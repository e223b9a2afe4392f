"""`riskrl frontier`: learned (P_fail, travel return) of every eta and seed, beside the reference.

Trains every eta of the experiment with all its seeds (the world's learner, the same kernels and
streams as ``riskrl train``), rolls out each greedy policy by Monte Carlo (method ``mc``;
episodes capped at ``risk.max_steps``, a capped episode counts as a timeout, not a failure, and
its travel return counts its capped steps) and, where the model is known, adds each policy's
exact values. The reference frontier is the world's (``World.reference_breakpoints``: the exact
step function of a grid, the DP sweep of a continuous world).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from riskrl import io
from riskrl.base.config import Experiment, apply_overrides, load_raw, resolve_files, set_path, validate
from riskrl.base.errors import BadInput
from riskrl.base.files import BREAKPOINTS_CSV, FRONTIER_CSV
from riskrl.pipelines.common import Progress, default_out, guard_memory, quiet
from riskrl.report.exact_plots import write_frontier_figure
from riskrl.worlds import World, world_of
from riskrl.worlds.base import default_eta_max
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import train

# A range of at most this many values is expanded and checked at once (8 bytes a value, a
# sort for the distinctness); a longer one after the memory guard has seen its count.
EXPAND_AT_ONCE = 10_000_000


class GroupSpec(NamedTuple):
    """A parsed ``--eta`` / ``--delta`` spec (``parse_spec``): how many values it gives
    (``count``) is known without expanding it; ``values()`` expands it."""

    option: str
    text: str
    count: int
    first: float  # the first value (START of a range)
    array: np.ndarray | None  # the values, checked; None: a range not expanded yet
    bounds: tuple[float, float, int]  # START, STOP, COUNT of a range

    def values(self) -> list[float]:
        """The values, checked (ValueError naming the option: not finite, out of range, not
        distinct)."""
        array = self.array
        if array is None:
            array = _checked(np.linspace(*self.bounds), self.option, self.text)
        return array.tolist()


def _syntax(option: str, spec: str) -> ValueError:
    return ValueError(
        f"{option} {spec}: expected START:STOP:COUNT (e.g. 0:200:41) or a list (e.g. 5,10,20,50)"
    )


def _checked(etas: np.ndarray, option: str, spec: str) -> np.ndarray:
    finite = np.isfinite(etas)
    if option == "--delta" and not np.all(finite & (etas > 0) & (etas < 1)):
        raise ValueError(f"{option} {spec}: every Delta must be in (0, 1)")
    if not np.all(finite & (etas >= 0)):
        raise ValueError(f"{option} {spec}: every eta must be a finite number >= 0")
    if np.unique(etas).size != etas.size:
        raise ValueError(f"{option} {spec}: values must be distinct")
    return etas


def parse_spec(spec: str, option: str = "--eta") -> GroupSpec:
    """``"0:200:41"`` (start:stop:count, inclusive, like linspace) or ``"5,10,20,50"``, checked:
    ValueError with a one-line message naming ``option``. A range of more than
    ``EXPAND_AT_ONCE`` values is not expanded here: its bounds are checked here, its values by
    ``values()`` (a range of valid bounds can only fail there for values too close to be
    distinct)."""
    spec = spec.strip()
    if ":" not in spec:
        try:
            etas = np.array([float(e) for e in spec.split(",") if e.strip()], dtype=float)
        except ValueError:
            raise _syntax(option, spec) from None
        if not etas.size:
            raise ValueError(f"{option} {spec}: no values")
        etas = _checked(etas, option, spec)
        return GroupSpec(option, spec, etas.size, float(etas[0]), etas, (0.0, 0.0, 0))
    parts = spec.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise _syntax(option, spec) from None
    if n < 1 or (n == 1 and lo != hi) or hi < lo:
        raise _syntax(option, spec)
    _checked(np.array([lo, hi] if n > 1 else [lo]), option, spec)  # linspace's first and last values
    array = _checked(np.linspace(lo, hi, n), option, spec) if n <= EXPAND_AT_ONCE else None
    return GroupSpec(option, spec, n, lo, array, (lo, hi, n))


def parse_etas(spec: str, option: str = "--eta") -> list[float]:
    """The values of ``parse_spec(spec, option)``, expanded and checked."""
    return parse_spec(spec, option).values()


@dataclass
class FrontierResult:
    frame: pd.DataFrame  # frontier.csv rows, one per (eta, seed)
    reference: pd.DataFrame | None  # breakpoints-style table of the exact / DP reference
    env_steps: int
    kernel_seconds: float


def run_frontier(
    exp: Experiment, progress: Progress = quiet, reference: bool = True, world: World | None = None
) -> FrontierResult:
    """Train all (eta, seed) runs, estimate each greedy policy by MC, add the reference
    (``world``: the experiment's, built here if not given)."""
    world = world_of(exp) if world is None else world
    trained = train(world, progress=progress)
    runs = trained.runs
    risk = estimate_risk(world, runs, trained.policy, ["mc"], progress=progress)
    mc = risk.mc_table()
    learned = {} if trained.online is None else {"eta": trained.online.last_eta}  # trained at, at the end
    frame = pd.DataFrame(
        {
            runs.key: runs.group,
            "seed": runs.seed,
            **learned,
            "start_action": np.asarray(world.action_names)[trained.start_action],
            "p_fail_mc": mc["p_fail_mc"],
            "p_fail_mc_low": mc["p_fail_mc_low"],
            "p_fail_mc_high": mc["p_fail_mc_high"],
            "p_timeout_mc": mc["p_timeout_mc"],
            "travel_return_mc": mc["travel_return_mc"],
            "steps_mc": mc["steps_mc"],
            "mc_episodes": mc["mc_episodes"],
        }
    )
    exact = world.exact_values(trained.policy, travel=True)
    frame = frame.assign(
        **{
            k: exact[k]
            for k in ("p_fail_exact", "p_fail_exact_uncapped", "travel_return_exact")
            if k in exact
        }
    )
    if trained.online is None:
        top = max(exp.rewards.eta)
    else:  # the learned etas, the optima's multipliers (where known) and the default range
        stars = trained.online.eta_star[np.isfinite(trained.online.eta_star)]
        top = max(2.0 * float(np.max(trained.online.last_eta)), 1.5 * float(np.max(stars, initial=0.0)),
                  default_eta_max(world.exp))  # fmt: skip
    ref = world.reference_breakpoints(top, progress) if reference else None
    steps = trained.env_steps + risk.env_steps
    return FrontierResult(frame, ref, steps, trained.kernel_seconds + risk.kernel_seconds)


def frontier_spec(eta: str | None, delta: str | None) -> GroupSpec:
    """The parsed ``--eta SPEC`` or ``--delta SPEC``; BadInput unless exactly one is given and
    it parses."""
    if (eta is None) == (delta is None):
        raise BadInput(
            "frontier: give --eta SPEC (fixed etas) or --delta SPEC (eta learned online), one of them"
        )
    try:
        return parse_spec(eta, "--eta") if eta is not None else parse_spec(delta, "--delta")
    except ValueError as e:
        raise BadInput(str(e)) from None


def frontier_overrides(eta: str | None, delta: str | None) -> list[str]:
    """The --set items of ``--eta SPEC`` (fixed etas: any constraint section is dropped) or
    ``--delta SPEC`` (eta learned online against each Delta: rewards.eta is dropped); BadInput
    unless exactly one is given. Goes through YAML: ``frontier_experiment`` does not."""
    spec = frontier_spec(eta, delta)
    listed = _listed(_spec_values(spec))
    if spec.option == "--eta":
        return ["constraint=null", f"rewards.eta={listed}"]
    return ["rewards.eta=null", f"constraint.delta={listed}"]


def _spec_values(spec: GroupSpec) -> list[float]:
    try:
        return spec.values()
    except ValueError as e:
        raise BadInput(str(e)) from None


def _listed(values: list[float] | None) -> str:
    """A value as ``frontier_overrides`` writes it after ``=``."""
    return "null" if values is None else f"[{', '.join(repr(v) for v in values)}]"


def _set(raw: dict[str, Any], path: list[str], value: Any, shown: Callable[[], str]) -> dict[str, Any]:
    """``raw`` with ``path`` set to ``value`` as ``config.apply_overrides`` sets the --set item
    ``path=shown()`` (the same message where a section is not a mapping)."""
    set_path(raw, path, value, lambda: f"{'.'.join(path)}={shown()}")
    return raw


def frontier_experiment(
    experiment: Path, overrides: list[str], spec: GroupSpec, memory_check: bool | None = None
) -> Experiment:
    """The experiment of ``riskrl frontier`` (``overrides``, then ``spec``'s values as
    rewards.eta, any constraint section dropped, or as constraint.delta, rewards.eta dropped),
    equal to loading it with ``frontier_overrides`` but without writing the values as YAML and
    parsing them back (1,000,000 values: minutes). With ``memory_check`` not None, the memory
    guard sees the run (``memory_check=False``: skipped) before the values are expanded: an
    experiment with the first value is validated and guarded for ``spec.count`` of them."""
    experiment = Path(experiment)
    raw = apply_overrides(resolve_files(load_raw(experiment), experiment.parent), list(overrides))
    drop, key = (
        (["constraint"], ["rewards", "eta"])
        if spec.option == "--eta"
        else (["rewards", "eta"], ["constraint", "delta"])
    )
    labels = [*overrides, f"{'.'.join(drop)}=", f"{'.'.join(key)}="]
    raw = _set(raw, drop, None, lambda: "null")
    values: list[float] | None = None

    def shown() -> str:
        return _listed(_spec_values(spec) if values is None else values)

    if memory_check is not None:
        probe = validate(_set(copy.deepcopy(raw), key, [spec.first], shown), str(experiment), labels)
        guard_memory(world_of(probe), train=True, risk=False, check=memory_check, n_etas=spec.count)
    values = _spec_values(spec)
    return validate(_set(raw, key, values, shown), str(experiment), labels)


def frontier(
    experiment: Path,
    eta: str | None,
    out: Path | None = None,
    overrides: list[str] = (),
    force: bool = False,
    progress: Progress = quiet,
    memory_check: bool = True,
    delta: str | None = None,
) -> Path:
    """Train every eta of ``eta`` (a spec, see ``parse_etas``) or, with ``delta``, every Delta
    with eta learned online (the experiment's constraint section, or the default gains); write
    frontier.csv, the reference as breakpoints.csv and frontier.png; returns the directory."""
    exp = frontier_experiment(experiment, list(overrides), frontier_spec(eta, delta), memory_check)
    world = world_of(exp)
    out = out or default_out(f"{exp.name}-frontier")
    with io.staged_dir(out, force) as tmp:
        res = run_frontier(exp, progress=progress, world=world)
        tables = {FRONTIER_CSV: res.frame}
        if res.reference is not None:
            tables[BREAKPOINTS_CSV] = res.reference
        io.write_tables(tmp, exp, tables)
        write_frontier_figure(tmp, res.frame, res.reference, world.reference_kind, exp.run_key)
    progress(f"wrote {out}")
    return out
