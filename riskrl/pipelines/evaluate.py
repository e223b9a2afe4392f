"""`riskrl evaluate`: judge a policy riskrl did not learn -- exact P_fail on grids, Monte Carlo
with Wilson intervals, TD(0) or the DP model -- and write evaluation.csv.

The policy formats are the worlds' (``worlds.tabular_eval``, ``worlds.continuous_eval``). A file
holding several policies is narrowed with ``eta`` / ``seed`` / ``delta`` (its columns).

Random streams (Monte Carlo, TD(0)): an explicit ``--seed J`` gives seed index J's streams of
``train.seed``, as before, so a run's own ``policy.csv`` evaluated with ``--seed J`` gives the
numbers ``estimate-risk`` wrote for that run. Without ``--seed`` the streams are the policy's
own: seed index ``base.rng.content_seed`` of the SHA-256 of what the policy does
(``World.foreign.policy_digest``: its action table, not its file), so the same policy gives the same
numbers byte for byte, and different policies get independent draws (a file's ``seed`` column
alone does not pick streams: ``riskrl solve`` writes seed 0 for every policy). evaluation.csv
says which: ``policy_sha256`` and ``stream_seed``.

Horizons: a column without a suffix is for episodes capped at ``risk.max_steps`` (the event the
Monte Carlo measures, so exact / DP and MC compare like for like); ``_uncapped`` is without a
cap. TD(0) estimates ``p_fail + p_timeout`` within the cap with ``risk.timeout: fail``, the
uncapped P_fail with ``exclude``.

Everything is computed before anything is written: a bad policy (or a callable failing half-way)
leaves no output directory.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd

from riskrl import io
from riskrl.base import rng as rngmod
from riskrl.base.config import load_experiment
from riskrl.base.errors import BadInput
from riskrl.base.files import EVALUATION_CSV
from riskrl.base.risk_methods import MC, TD
from riskrl.pipelines.common import Progress, default_out, parse_robust, quiet
from riskrl.worlds import sb3, world_of
from riskrl.worlds.foreign import ForeignPolicy, Selection

# evaluation.csv: the identification, then risk_summary.csv's columns, then the extras.
RISK_COLUMNS = ["p_fail_td", *io.METHOD_COLUMNS["mc"], *io.METHOD_COLUMNS["exact"]]
RANDOM_METHODS = (MC, TD)  # the methods that draw from random streams
# What TD(0)'s V(I) estimates under each risk.timeout (a capped episode: a failure, or truncated).
TD_TARGETS = {"fail": "P_fail + P_timeout within {cap} steps", "exclude": "uncapped P_fail"}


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
    chosen = world.foreign.parse_methods(methods)
    if selection.seed is not None and selection.seed < 0:
        raise BadInput(f"--seed {selection.seed}: must be >= 0")
    out = Path(out or default_out(f"{exp.name}-evaluate"))
    if out.exists() and not force:
        raise BadInput(f"{out}: already exists; pass --force to replace it or --out DIR")
    interval = parse_robust(robust)
    pol = sb3.read_policy(world, policy, selection, exp.train.seed)  # sb3:PATH.zip or the world's own
    t0 = time.perf_counter()
    drawn, stream = with_streams(world, pol, selection)
    row = world.foreign.evaluate_policy(drawn, chosen, progress)
    if interval is not None:
        row |= world.foreign.robust_values(pol, *interval) | {"robust_success_prob": robust.partition("=")[2]}
    frame = evaluation_frame(pol, chosen, stream | row)
    with io.staged_dir(out, force) as tmp:
        io.write_tables(tmp, exp, {EVALUATION_CSV: frame})
    for line in summary_lines(frame.iloc[0], exp.risk.max_steps, exp.risk.timeout):
        progress(line)
    progress(f"evaluated in {time.perf_counter() - t0:.2f} s; wrote {out / EVALUATION_CSV}")
    return out, frame


def with_streams(world, pol: ForeignPolicy, selection: Selection) -> tuple[ForeignPolicy, dict[str, Any]]:
    """The policy with the seed index its estimates draw from (module docstring): ``--seed``'s,
    else its own (``content_seed`` of its digest); and evaluation.csv's policy_sha256 and
    stream_seed."""
    try:
        digest = world.foreign.policy_digest(pol)
    except BadInput:  # a kind without a digest: its streams must be given
        if selection.seed is None:
            raise
        digest = b""
    seed = int(selection.seed) if selection.seed is not None else rngmod.content_seed(digest)
    return replace(pol, seed=seed), {"policy_sha256": digest.hex(), "stream_seed": seed}


def evaluation_frame(pol, methods: list[str], row: dict[str, Any]) -> pd.DataFrame:
    """One row: the policy's identification (``seed`` its file's or --seed), the methods and
    the random streams' seed index (where a method drew from them), then the values."""
    first = {"eta": pol.eta, "seed": pol.seed, "policy": pol.name, "policy_kind": pol.kind}
    if math.isfinite(pol.delta):  # picked from a constrained table: say which Delta
        first = {"delta": pol.delta, **first}
    first["policy_sha256"] = row.pop("policy_sha256")
    stream_seed = row.pop("stream_seed")
    first |= {"methods": ",".join(methods), "start_action": row.pop("start_action")}
    if any(m in RANDOM_METHODS for m in methods):
        first["stream_seed"] = stream_seed
    ordered = {k: row.pop(k) for k in RISK_COLUMNS if k in row}
    frame = pd.DataFrame([first | ordered | row])
    if "mc_episodes" in frame:
        frame["mc_episodes"] = frame["mc_episodes"].astype("Int64")
    return frame


def summary_lines(r: pd.Series, max_steps: int, timeout: str = "fail") -> list[str]:
    """A few lines for the terminal: each value says its horizon (within the cap, or uncapped)."""
    lines = [f"policy {r.policy} ({r.policy_kind}), start action {r.start_action}"]
    if "stream_seed" in r:
        sha = r.policy_sha256 if isinstance(r.policy_sha256, str) else ""
        own = bool(sha) and r.stream_seed == rngmod.content_seed(bytes.fromhex(sha))
        origin = f"the policy's own (SHA-256 {sha[:12]}...)" if own else f"seed {r.stream_seed}'s"
        lines.append(f"random streams: {origin}")
    cap = f"within {max_steps} steps"
    if "p_fail_exact" in r:
        travel = r.get("travel_return_exact")
        lines.append(
            f"exact, {cap}: P_fail {r.p_fail_exact:.6f}, P_timeout {r.p_timeout_exact:.6f}"
            + ("" if travel is None else f", travel return {travel:.4f}")
        )
        travel = r.get("travel_return_exact_uncapped")
        lines.append(
            f"exact, uncapped: P_fail {r.p_fail_exact_uncapped:.6f}"
            + ("" if travel is None else f", travel return {travel:.4f}")
        )
    if "p_fail_mc" in r:
        lines.append(
            f"Monte Carlo, {cap}: P_fail {r.p_fail_mc:.4f} [{r.p_fail_mc_low:.4f}, {r.p_fail_mc_high:.4f}] "
            f"(95% Wilson, {int(r.mc_episodes):,} episodes), P_timeout {r.p_timeout_mc:.4f}, "
            f"travel return {r.travel_return_mc:.4f}"
        )
    if "p_fail_td" in r and not (isinstance(r.p_fail_td, float) and math.isnan(r.p_fail_td)):
        target = TD_TARGETS[timeout].format(cap=max_steps)
        lines.append(f"TD(0) (timeout: {timeout}, estimates the {target}): {r.p_fail_td:.4f}")
    if "p_fail_robust_worst_uncapped" in r:
        lines.append(
            f"robust, success_prob in [{r.robust_success_prob.replace(':', ', ')}] (interval model, "
            f"uncapped): P_fail between {r.p_fail_robust_best_uncapped:.6f} and "
            f"{r.p_fail_robust_worst_uncapped:.6f}"
        )
    if "p_fail_dp" in r:
        dp = f"DP model ({int(r.resolution)} cells per axis)"
        lines.append(
            f"{dp}, {cap}: P_fail {r.p_fail_dp:.4f}, P_timeout {r.p_timeout_dp:.4f}, "
            f"P_goal {r.p_goal_dp:.4f}, travel return {r.travel_return_dp:.4f}"
        )
        lines.append(
            f"{dp}, uncapped: P_fail {r.p_fail_dp_uncapped:.4f}, P_goal {r.p_goal_dp_uncapped:.4f}, "
            f"travel return {r.travel_return_dp_uncapped:.4f}"
        )
    if "lagrangian_dp_optimal_uncapped" in r:  # a heading-angle policy at an eta (worlds.angle_dp)
        lines.append(
            f"DP optimum over {int(r.optimal_headings)} headings at eta {r.eta:g}, uncapped: P_fail "
            f"{r.p_fail_dp_optimal_uncapped:.4f}, travel return {r.travel_return_dp_optimal_uncapped:.4f}, "
            f"J = travel - eta P_fail {r.lagrangian_dp_optimal_uncapped:.4f} (this policy's "
            f"{r.lagrangian_dp_uncapped:.4f})"
        )
    return lines
