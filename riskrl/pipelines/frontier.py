"""`riskrl frontier`: learned (P_fail, travel return) of every eta and seed, beside the reference.

Trains every eta of the experiment with all its seeds (the world's learner, the same kernels and
streams as ``riskrl train``), rolls out each greedy policy by Monte Carlo (method ``mc``;
episodes capped at ``risk.max_steps``, a capped episode counts as a timeout, not a failure, and
its travel return counts its capped steps) and, where the model is known, adds each policy's
exact values. The reference frontier is the world's (``World.reference_breakpoints``: the exact
step function of a grid, the DP sweep of a continuous world).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from riskrl import io
from riskrl.base.config import Experiment, load_experiment
from riskrl.base.errors import BadInput
from riskrl.envs.grid import ACTIONS
from riskrl.pipelines.common import Progress, default_out, guard_memory, quiet
from riskrl.report.exact_plots import write_frontier_figure
from riskrl.worlds import world_of
from riskrl.worlds.base import BREAKPOINTS_CSV

FRONTIER_CSV = "frontier.csv"


def parse_etas(spec: str, option: str = "--eta") -> list[float]:
    """``"0:200:41"`` (start:stop:count, inclusive, like linspace) or ``"5,10,20,50"``.

    Raises ValueError with a one-line message naming ``option``.
    """
    spec = spec.strip()
    try:
        if ":" in spec:
            parts = spec.split(":")
            if len(parts) != 3:
                raise ValueError
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1 or (n == 1 and lo != hi) or hi < lo:
                raise ValueError
            etas = [float(e) for e in np.linspace(lo, hi, n)]
        else:
            etas = [float(e) for e in spec.split(",") if e.strip()]
    except ValueError:
        raise ValueError(
            f"{option} {spec}: expected START:STOP:COUNT (e.g. 0:200:41) or a list (e.g. 5,10,20,50)"
        ) from None
    if not etas:
        raise ValueError(f"{option} {spec}: no values")
    if option == "--delta" and any(not np.isfinite(e) or not 0 < e < 1 for e in etas):
        raise ValueError(f"{option} {spec}: every Delta must be in (0, 1)")
    if any(not np.isfinite(e) or e < 0 for e in etas):
        raise ValueError(f"{option} {spec}: every eta must be a finite number >= 0")
    if len(set(etas)) != len(etas):
        raise ValueError(f"{option} {spec}: values must be distinct")
    return etas


@dataclass
class FrontierResult:
    frame: pd.DataFrame  # frontier.csv rows, one per (eta, seed)
    reference: pd.DataFrame | None  # breakpoints-style table of the exact / DP reference
    env_steps: int
    kernel_seconds: float


def run_frontier(exp: Experiment, progress: Progress = quiet, reference: bool = True) -> FrontierResult:
    """Train all (eta, seed) runs, estimate each greedy policy by MC, add the reference."""
    world = world_of(exp)
    trained = world.train(progress=progress)
    runs = trained.runs
    risk = world.estimate_risk(runs, trained.policy, ["mc"], progress=progress)
    mc = risk.mc_table()
    learned = {} if trained.online is None else {"eta": trained.online.last_eta}  # trained at, at the end
    frame = pd.DataFrame(
        {
            runs.key: runs.group,
            "seed": runs.seed,
            **learned,
            "start_action": np.asarray(ACTIONS)[trained.start_action],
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
                  world.default_eta_max())  # fmt: skip
    ref = world.reference_breakpoints(top, progress) if reference else None
    steps = trained.env_steps + risk.env_steps
    return FrontierResult(frame, ref, steps, trained.kernel_seconds + risk.kernel_seconds)


def frontier_overrides(eta: str | None, delta: str | None) -> list[str]:
    """The --set items of ``--eta SPEC`` (fixed etas: any constraint section is dropped) or
    ``--delta SPEC`` (eta learned online against each Delta: rewards.eta is dropped); BadInput
    unless exactly one is given."""
    if (eta is None) == (delta is None):
        raise BadInput(
            "frontier: give --eta SPEC (fixed etas) or --delta SPEC (eta learned online), one of them"
        )
    try:
        values = parse_etas(eta, "--eta") if eta is not None else parse_etas(delta, "--delta")
    except ValueError as e:
        raise BadInput(str(e)) from None
    listed = f"[{', '.join(repr(v) for v in values)}]"
    if eta is not None:
        return ["constraint=null", f"rewards.eta={listed}"]
    return ["rewards.eta=null", f"constraint.delta={listed}"]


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
    exp = load_experiment(experiment, [*overrides, *frontier_overrides(eta, delta)])
    world = world_of(exp)
    guard_memory(world, train=True, risk=False, check=memory_check)
    out = out or default_out(f"{exp.name}-frontier")
    with io.staged_dir(out, force) as tmp:
        res = run_frontier(exp, progress=progress)
        tables = {FRONTIER_CSV: res.frame}
        if res.reference is not None:
            tables[BREAKPOINTS_CSV] = res.reference
        io.write_tables(tmp, exp, tables)
        write_frontier_figure(tmp, res.frame, res.reference, world.reference_kind, exp.run_key)
    progress(f"wrote {out}")
    return out
