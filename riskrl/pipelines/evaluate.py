"""`riskrl evaluate`: judge a policy riskrl did not learn -- exact P_fail on grids, Monte Carlo
with Wilson intervals, TD(0) or the DP model -- and write evaluation.csv.

The policy formats are the worlds' (``worlds.grid_eval``, ``worlds.continuous_eval``). A file
holding several policies is narrowed with ``eta`` / ``seed`` / ``delta`` (its columns); ``seed``
is also the seed index whose random streams the estimates use (default 0), so a run's own
``policy.csv`` evaluated with its seed gives the numbers ``estimate-risk`` wrote for that run.
Everything is computed before anything is written: a bad policy (or a callable failing half-way)
leaves no output directory.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import pandas as pd

from riskrl import io
from riskrl.base.config import load_experiment
from riskrl.base.errors import BadInput
from riskrl.pipelines.common import Progress, default_out, parse_robust, quiet
from riskrl.worlds import sb3, world_of
from riskrl.worlds.foreign import Selection

EVALUATION_CSV = "evaluation.csv"
# evaluation.csv: the identification, then risk_summary.csv's columns, then the extras.
RISK_COLUMNS = ["p_fail_td", *io.METHOD_COLUMNS["mc"], *io.METHOD_COLUMNS["exact"]]


def evaluate(
    experiment: Path,
    policy: str,
    methods: str | None = None,
    out: Path | None = None,
    overrides: list[str] = (),
    selection: Selection = Selection(),
    force: bool = False,
    progress: Progress = quiet,
    robust: str | None = None,
) -> tuple[Path, pd.DataFrame]:
    """Evaluate ``policy`` in the world of ``experiment`` (a YAML file or a run directory);
    returns the output directory and the evaluation.csv frame (one row). ``robust``:
    ``success_prob=LO:HI``, adding the worst- and best-case P_fail over that interval."""
    experiment = Path(experiment)
    overrides = list(overrides)
    exp = (
        io.read_config(experiment, overrides)
        if experiment.is_dir()
        else load_experiment(experiment, overrides)
    )
    world = world_of(exp)
    chosen = world.parse_evaluate_methods(methods)
    if selection.seed is not None and selection.seed < 0:
        raise BadInput(f"--seed {selection.seed}: must be >= 0")
    out = Path(out or default_out(f"{exp.name}-evaluate"))
    if out.exists() and not force:
        raise BadInput(f"{out}: already exists; pass --force to replace it or --out DIR")
    interval = parse_robust(robust)
    pol = sb3.read_policy(world, policy, selection, exp.train.seed)  # sb3:PATH.zip or the world's own
    t0 = time.perf_counter()
    row = world.evaluate_foreign(pol, chosen, progress)
    if interval is not None:
        row |= world.robust_values(pol, *interval) | {"robust_success_prob": robust.partition("=")[2]}
    frame = evaluation_frame(pol, chosen, row)
    with io.staged_dir(out, force) as tmp:
        io.write_tables(tmp, exp, {EVALUATION_CSV: frame})
    for line in summary_lines(frame.iloc[0], exp.risk.max_steps):
        progress(line)
    progress(f"evaluated in {time.perf_counter() - t0:.2f} s; wrote {out / EVALUATION_CSV}")
    return out, frame


def evaluation_frame(pol, methods: list[str], row: dict[str, Any]) -> pd.DataFrame:
    first = {"eta": pol.eta, "seed": pol.seed, "policy": pol.name, "policy_kind": pol.kind}
    if math.isfinite(pol.delta):  # picked from a constrained table: say which Delta
        first = {"delta": pol.delta, **first}
    first |= {"methods": ",".join(methods), "start_action": row.pop("start_action")}
    ordered = {k: row.pop(k) for k in RISK_COLUMNS if k in row}
    frame = pd.DataFrame([first | ordered | row])
    if "mc_episodes" in frame:
        frame["mc_episodes"] = frame["mc_episodes"].astype("Int64")
    return frame


def summary_lines(r: pd.Series, max_steps: int) -> list[str]:
    """A few lines for the terminal."""
    lines = [f"policy {r.policy} ({r.policy_kind}), start action {r.start_action}"]
    if "p_fail_exact" in r:
        travel = f", travel return {r.travel_return_exact:.4f}" if "travel_return_exact" in r else ""
        lines.append(
            f"exact: P_fail {r.p_fail_exact:.6f} within {max_steps} steps (uncapped "
            f"{r.p_fail_exact_uncapped:.6f}), P_timeout {r.p_timeout_exact:.6f}{travel}"
        )
    if "p_fail_mc" in r:
        lines.append(
            f"Monte Carlo: P_fail {r.p_fail_mc:.4f} [{r.p_fail_mc_low:.4f}, {r.p_fail_mc_high:.4f}] "
            f"(95% Wilson, {int(r.mc_episodes):,} episodes), P_timeout {r.p_timeout_mc:.4f}, "
            f"travel return {r.travel_return_mc:.4f}"
        )
    if "p_fail_td" in r and not (isinstance(r.p_fail_td, float) and math.isnan(r.p_fail_td)):
        lines.append(f"TD(0): P_fail {r.p_fail_td:.4f}")
    if "p_fail_robust_worst" in r:
        lines.append(
            f"robust, success_prob in [{r.robust_success_prob.replace(':', ', ')}] (interval model, "
            f"uncapped): P_fail between {r.p_fail_robust_best:.6f} and {r.p_fail_robust_worst:.6f}"
        )
    if "p_fail_dp" in r:
        lines.append(
            f"DP model ({int(r.resolution)} cells per axis, uncapped): P_fail {r.p_fail_dp:.4f}, "
            f"P_goal {r.p_goal_dp:.4f}, travel return {r.travel_return_dp:.4f}"
        )
    return lines
