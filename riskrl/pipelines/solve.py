"""`riskrl solve`: the world's reference tables (exact on grids, DP on continuous worlds),
their figures, and a few lines for the terminal."""

from __future__ import annotations

import math
from pathlib import Path

from riskrl import io
from riskrl.base.config import load_experiment
from riskrl.base.errors import BadInput
from riskrl.base.files import BREAKPOINTS_CSV, CONSTRAINED_CSV
from riskrl.pipelines.common import Progress, default_out, parse_robust, quiet
from riskrl.report.exact_plots import write_solve_figures
from riskrl.worlds import SolveResult, world_of


def solve(
    experiment: Path,
    deltas: list[float] = (),
    eta_max: float | None = None,
    out: Path | None = None,
    resolution: int | None = None,
    overrides: list[str] = (),
    force: bool = False,
    progress: Progress = quiet,
    robust: str | None = None,
) -> Path:
    """Solve the experiment's world, write the tables and figures; returns the directory.
    ``robust``: ``success_prob=LO:HI``, adding the robust-optimal policy of each eta
    (robust_optimal.csv, robust_policy.csv)."""
    exp = load_experiment(experiment, list(overrides))
    world = world_of(exp)
    deltas = list(deltas)
    if not deltas and exp.constraint is not None and world.reference_kind.exact:
        deltas = list(exp.constraint.delta)  # a constrained experiment: the optimum of each Delta
    for d in deltas:
        if not 0.0 <= d <= 1.0:
            raise BadInput(f"--delta {d}: must be a probability in [0, 1]")
    if eta_max is not None and not eta_max > 0:
        raise BadInput(f"--eta-max {eta_max}: must be > 0")
    world.check_solve(deltas, resolution)
    interval = parse_robust(robust)
    if interval is not None:
        if not exp.rewards.eta:
            raise BadInput("--robust: needs the experiment's rewards.eta (the robust optimum is per eta)")
        world.robust_tables([], *interval)  # refuses a world or model it does not fit, before solving
    out = out or default_out(f"{exp.name}-solve")
    with io.staged_dir(out, force) as tmp:
        res = world.solve(deltas, eta_max, resolution, progress=progress)
        if interval is not None:
            res.tables |= world.robust_tables(list(exp.rewards.eta), *interval)
        io.write_tables(tmp, exp, res.tables)
        write_solve_figures(tmp, res.tables, exp.rewards.eta or None, world.reference_kind)
    for line in summary_lines(res):
        progress(line)
    progress(f"wrote {out}")
    return out


def summary_lines(res: SolveResult) -> list[str]:
    """A few lines for the terminal: breakpoints and the constrained optima."""
    lines = []
    bp = res.tables.get(BREAKPOINTS_CSV)
    if bp is not None and 1 < len(bp) <= 12:
        lines.append("breakpoints: " + ", ".join(f"{b:.6f}" for b in bp["eta_low"].iloc[1:]))
    elif bp is not None and len(bp) > 12:
        changes = bp["eta_low"][bp["start_action"] != bp["start_action"].shift()].iloc[1:]
        lines.append(
            f"{len(bp)} intervals in breakpoints.csv; route (start action) changes at "
            + ", ".join(f"{b:.3f}" for b in changes)
        )
    con = res.tables.get(CONSTRAINED_CSV)
    if con is not None:
        for _, r in con.iterrows():
            if r.feasible:
                if math.isfinite(r.eta_policy_travel_return):
                    best = f"best eta-policy {r.eta_policy_travel_return:.4f}"
                else:
                    top = bp["eta_high"].iloc[-1] if bp is not None else math.nan
                    best = (
                        f"no deterministic eta-policy on [0, {top:g}] meets it "
                        "(the optimum randomises; a larger --eta-max may find one)"
                    )
                lines.append(
                    f"Delta {r.delta:g}: travel return {r.travel_return:.4f}, P_fail {r.p_fail:.5f}, "
                    f"eta_dual {r.eta_dual:.4f}; {best}"
                )
            else:
                lines.append(f"Delta {r.delta:g}: infeasible (smallest P_fail {r.min_p_fail:.5f})")
    return lines
