"""`riskrl solve`: exact references of a grid experiment as tables (no file I/O here).

* ``optimal``: for each eta of the config, the optimal deterministic policy of Problem 2
  (value iteration, ties to the lowest action index) and its exact values from I.
* ``breakpoints``: the exact step function eta -> optimal policy on [0, eta_max]
  (``exact.breakpoints``, hull search; breakpoints exact to ~1e-10).
* ``constrained``: the exact optimum of Problem 1 for each Delta over randomised stationary
  policies (``exact.lp``), beside the best deterministic eta-policy that meets the same Delta.

"Travel return" is E[-lambda * steps + R^G * 1{goal}] (Problem 1's objective, without eta).
Exact values here are for untruncated episodes (no step cap). Policies that never terminate:
with lambda > 0 their travel return is -inf, so they are never optimal; with lambda = 0 every
solver here optimises over surely terminating policies (see ``exact.lp``), and ``v_start`` /
``q_start_*`` are value iteration's, which can include the value of parking forever.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from riskrl.base.config import Experiment
from riskrl.envs.grid import ACTIONS, SAFE, GridModel, GridShape, build_grid
from riskrl.exact.breakpoints import StepFunction, Vertex, grid_breakpoints, grid_vertex, optimal_policy
from riskrl.exact.lp import ConstrainedSolution, min_p_fail, occupancy_lp, solve_constrained

OPTIMAL_CSV = "optimal.csv"
OPTIMAL_POLICY_CSV = "optimal_policy.csv"
BREAKPOINTS_CSV = "breakpoints.csv"
CONSTRAINED_CSV = "constrained.csv"
CONSTRAINED_POLICY_CSV = "constrained_policy.csv"


@dataclass
class SolveResult:
    """Tables of ``riskrl solve`` (file name -> frame) and the objects behind them."""

    tables: dict[str, pd.DataFrame]
    step_function: StepFunction | None = None
    solutions: list[ConstrainedSolution] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)

    def summary(self) -> list[str]:
        """A few lines for the terminal: breakpoints and the constrained optima."""
        lines = []
        bp = self.tables.get(BREAKPOINTS_CSV)
        if bp is not None and 1 < len(bp) <= 12:
            lines.append("breakpoints: " + ", ".join(f"{b:.6f}" for b in bp["eta_low"].iloc[1:]))
        elif bp is not None and len(bp) > 12:
            changes = bp["eta_low"][bp["start_action"] != bp["start_action"].shift()].iloc[1:]
            lines.append(
                f"{len(bp)} intervals in breakpoints.csv; route (start action) changes at "
                + ", ".join(f"{b:.3f}" for b in changes)
            )
        con = self.tables.get(CONSTRAINED_CSV)
        if con is not None:
            for _, r in con.iterrows():
                if r.feasible:
                    lines.append(
                        f"Delta {r.delta:g}: travel return {r.travel_return:.4f}, P_fail {r.p_fail:.5f}, "
                        f"eta_dual {r.eta_dual:.4f}; best eta-policy {r.eta_policy_travel_return:.4f}"
                    )
                else:
                    lines.append(f"Delta {r.delta:g}: infeasible (smallest P_fail {r.min_p_fail:.5f})")
        return lines


def default_eta_max(exp: Experiment) -> float:
    """Twice the largest eta of the config, at least 100."""
    return float(max(100.0, 2.0 * max(exp.rewards.eta)))


def _cell(state: int, shape: GridShape) -> str:
    return f"{state // shape.n_cols},{state % shape.n_cols}"


def optimal_table(
    model: GridModel, shape: GridShape, exp: Experiment, sf: StepFunction | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """optimal.csv and optimal_policy.csv (policy.csv columns; seed is 0: one policy per eta)."""
    lam, rg = exp.rewards.step_cost, exp.rewards.goal_reward
    rows, pol_rows = [], []
    safe = np.flatnonzero(model.kind == SAFE)
    for eta in exp.rewards.eta:
        policy, q = optimal_policy(model, lam, rg, float(eta))
        v = q.max(axis=1)
        vert = grid_vertex(model, policy, lam, rg)
        s = model.start
        row = {"eta": float(eta), "start_action": ACTIONS[policy[s]], "v_start": v[s]}
        row.update({f"q_start_{a}": q[s, i] for i, a in enumerate(ACTIONS)})
        row.update(p_fail=vert.p_fail, p_goal=vert.p_goal, steps=vert.steps, travel_return=vert.travel_return)
        if sf is not None and eta <= sf.eta_high[-1]:
            k = sf.interval(float(eta))
            row.update(eta_low=sf.eta_low[k], eta_high=sf.eta_high[k])
        rows.append(row)
        pol_rows.append(
            pd.DataFrame(
                {
                    "eta": float(eta),
                    "seed": 0,
                    "row": safe // shape.n_cols,
                    "col": safe % shape.n_cols,
                    "action": np.asarray(ACTIONS)[policy[safe]],
                }
            )
        )
    return pd.DataFrame(rows), pd.concat(pol_rows, ignore_index=True)


def breakpoints_table(sf: StepFunction, start: int) -> pd.DataFrame:
    """breakpoints.csv: one row per interval of the step function."""
    return pd.DataFrame(
        {
            "eta_low": sf.eta_low,
            "eta_high": sf.eta_high,
            "p_fail": [v.p_fail for v in sf.vertices],
            "p_goal": [v.p_goal for v in sf.vertices],
            "steps": [v.steps for v in sf.vertices],
            "travel_return": [v.travel_return for v in sf.vertices],
            "start_action": [ACTIONS[v.policy[start]] for v in sf.vertices],
        }
    )


def constrained_tables(
    sols: list[ConstrainedSolution], sf: StepFunction, shape: GridShape, kind: np.ndarray, best_p: float
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """constrained.csv (with the best eta-policy meeting each Delta) and constrained_policy.csv."""
    rows, pol = [], []
    safe = np.flatnonzero(kind == SAFE)
    for sol in sols:
        row = {
            "delta": sol.delta,
            "feasible": sol.feasible,
            "travel_return": sol.travel_return if sol.feasible else np.nan,
            "p_fail": sol.p_fail if sol.feasible else np.nan,
            "p_goal": sol.p_goal if sol.feasible else np.nan,
            "steps": sol.steps if sol.feasible else np.nan,
            "eta_dual": sol.eta_dual,
            "randomized_states": ";".join(_cell(s, shape) for s in sol.randomized_states),
            "min_p_fail": best_p,
        }
        k = sf.best_meeting(sol.delta)
        v: Vertex | None = sf.vertices[k] if k is not None else None
        row.update(
            eta_policy_eta_low=sf.eta_low[k] if v else np.nan,
            eta_policy_eta_high=sf.eta_high[k] if v else np.nan,
            eta_policy_p_fail=v.p_fail if v else np.nan,
            eta_policy_travel_return=v.travel_return if v else np.nan,
        )
        rows.append(row)
        if sol.feasible:
            frame = {"delta": sol.delta, "row": safe // shape.n_cols, "col": safe % shape.n_cols}
            for i, a in enumerate(ACTIONS):
                frame[f"p_{a}"] = sol.policy[safe, i]
            pol.append(pd.DataFrame(frame))
    cols = ["delta", "row", "col"] + [f"p_{a}" for a in ACTIONS]
    return pd.DataFrame(rows), (pd.concat(pol, ignore_index=True) if pol else pd.DataFrame(columns=cols))


def constrained_optimum(
    model: GridModel, step_cost: float, goal_reward: float, deltas: list[float]
) -> tuple[list[ConstrainedSolution], float]:
    """Problem 1 for each Delta, and the smallest P_fail of any surely terminating policy."""
    lp = occupancy_lp(model)
    best_p, _ = min_p_fail(lp, step_cost, goal_reward)
    return [solve_constrained(model, step_cost, goal_reward, d, lp=lp) for d in deltas], best_p


def solve_grid(
    exp: Experiment, deltas: list[float] | None = None, eta_max: float | None = None
) -> SolveResult:
    """All exact tables of a grid experiment (see the module docstring)."""
    model, shape = build_grid(exp.env)
    lam, rg = exp.rewards.step_cost, exp.rewards.goal_reward
    eta_max = default_eta_max(exp) if eta_max is None else float(eta_max)
    secs: dict[str, float] = {}
    t0 = time.perf_counter()
    sf = grid_breakpoints(model, lam, rg, eta_max)
    secs["breakpoints"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    optimal, optimal_policy = optimal_table(model, shape, exp, sf)
    secs["optimal"] = time.perf_counter() - t0
    tables = {
        OPTIMAL_CSV: optimal,
        OPTIMAL_POLICY_CSV: optimal_policy,
        BREAKPOINTS_CSV: breakpoints_table(sf, model.start),
    }
    sols: list[ConstrainedSolution] = []
    if deltas:
        t0 = time.perf_counter()
        sols, best_p = constrained_optimum(model, lam, rg, list(deltas))
        tables[CONSTRAINED_CSV], tables[CONSTRAINED_POLICY_CSV] = constrained_tables(
            sols, sf, shape, model.kind, best_p
        )
        secs["lp"] = time.perf_counter() - t0
    return SolveResult(tables, sf, sols, secs)


def solve(
    exp: Experiment,
    deltas: list[float] | None = None,
    eta_max: float | None = None,
    resolution: int | None = None,
    progress=lambda _: None,
) -> SolveResult:
    """Exact (grid) or DP-reference (continuous) tables of ``riskrl solve``."""
    if exp.env.type == "grid":
        res = solve_grid(exp, deltas, eta_max)
        sf = res.step_function
        timing = ", ".join(f"{k} {v:.2f} s" for k, v in res.seconds.items())
        n = len(sf.vertices)
        progress(f"solve: {n} optimal polic{'y' if n == 1 else 'ies'} on [0, {sf.eta_high[-1]:g}]; {timing}")
        return res
    from riskrl.exact import continuous_dp

    return continuous_dp.solve_continuous(exp, deltas, eta_max, resolution, progress=progress)
