"""`riskrl frontier`: learned (P_fail, travel return) of every eta and seed, beside the exact one.

Orchestration only (no file I/O): trains every eta of the experiment with all its seeds
(``runner.train``, the same kernels and streams as ``riskrl train``), rolls out each greedy
policy by Monte Carlo (``runner.estimate_risk``, method ``mc``; episodes capped at
``risk.max_steps``, a capped episode counts as a timeout, not a failure, and its travel return
counts its capped steps) and, for grids, adds each policy's exact values. The reference frontier
is the exact step function of the grid (``exact.breakpoints``) or the DP reference of a
continuous world (``exact.continuous_dp``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from riskrl import runner
from riskrl.base.config import Experiment

FRONTIER_CSV = "frontier.csv"


def parse_etas(spec: str) -> list[float]:
    """``"0:200:41"`` (start:stop:count, inclusive, like linspace) or ``"5,10,20,50"``.

    Raises ValueError with a one-line message.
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
            f"--eta {spec}: expected START:STOP:COUNT (e.g. 0:200:41) or a list (e.g. 5,10,20,50)"
        ) from None
    if not etas:
        raise ValueError(f"--eta {spec}: no values")
    if any(not np.isfinite(e) or e < 0 for e in etas):
        raise ValueError(f"--eta {spec}: every eta must be a finite number >= 0")
    if len(set(etas)) != len(etas):
        raise ValueError(f"--eta {spec}: values must be distinct")
    return etas


@dataclass
class FrontierResult:
    frame: pd.DataFrame  # frontier.csv rows, one per (eta, seed)
    reference: pd.DataFrame | None  # breakpoints-style table of the exact / DP reference
    env_steps: int
    kernel_seconds: float


def run_frontier(
    exp: Experiment, progress: Callable[[str], None] = lambda _: None, reference: bool = True
) -> FrontierResult:
    """Train all (eta, seed) runs, estimate each greedy policy by MC, add the reference."""
    from riskrl.envs.grid import ACTIONS

    trained = runner.train(exp, progress=progress)
    runs = trained.runs
    policy = trained.policy if exp.env.type == "grid" else trained.params
    risk = runner.estimate_risk(exp, runs, policy, ["mc"], progress=progress)
    mc = risk.mc_table()
    frame = pd.DataFrame(
        {
            "eta": runs.eta,
            "seed": runs.seed,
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
    ref = None
    if exp.env.type == "grid":
        frame = frame.assign(**_grid_exact(exp, policy))
        if reference:
            ref = grid_reference(exp, max(exp.rewards.eta))
    elif reference:
        ref = continuous_reference(exp, progress)
    steps = trained.env_steps + risk.env_steps
    return FrontierResult(frame, ref, steps, trained.kernel_seconds + risk.kernel_seconds)


def _grid_exact(exp: Experiment, policy: np.ndarray) -> dict[str, np.ndarray]:
    """Exact values of each learned policy: P_fail within the MC cap, and uncapped travel return."""
    from riskrl.envs.grid import build_grid

    model, _ = build_grid(exp.env)
    travel = (exp.rewards.step_cost, exp.rewards.goal_reward)
    exact = runner.exact_risk(model, policy, exp.risk.max_steps, travel=travel)
    return {k: exact[k] for k in ("p_fail_exact", "p_fail_exact_uncapped", "travel_return_exact")}


def grid_reference(exp: Experiment, eta_max: float) -> pd.DataFrame:
    """breakpoints.csv of the grid on [0, eta_max] (at least [0, 1])."""
    from riskrl.envs.grid import build_grid
    from riskrl.exact.breakpoints import grid_breakpoints
    from riskrl.exact.solve import breakpoints_table

    model, _ = build_grid(exp.env)
    sf = grid_breakpoints(model, exp.rewards.step_cost, exp.rewards.goal_reward, max(1.0, float(eta_max)))
    return breakpoints_table(sf, model.start)


def continuous_reference(exp: Experiment, progress: Callable[[str], None]) -> pd.DataFrame | None:
    """Approximate breakpoints of the DP reference (eta sweep at the sweep resolution)."""
    from riskrl.exact import continuous_dp

    return continuous_dp.reference_breakpoints(
        exp, max(1.0, max(exp.rewards.eta)), continuous_dp.SWEEP_RESOLUTION, progress=progress
    )
