"""Worlds with a finite model known exactly: the grid, any finite MDP given as arrays, the racetrack.

``TabularWorld`` holds what they share: tabular Q-learning, TD(0) and Monte Carlo kernels, the
exact solvers (value iteration, absorbing-chain policy evaluation, the exact step function
eta -> optimal policy and the occupancy-measure LP of Problem 1) and their tables. A subclass
says how its model is built (``build_model``), how its states and actions are named
(``state_columns``, ``state_label``, ``action_names``) and which figures it draws.

The policy of a run is its greedy action per state, (R, S) int64, the argmax of its Q table
(ties to the lowest action index). "From I" means from the start distribution (its mean); the
start action of a run is its greedy action at the first start state (``model.start``).
"""

from __future__ import annotations

import functools
import time
from abc import abstractmethod
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from riskrl.algorithms.common import EpisodeLog, RewardSpec, TDSpec
from riskrl.algorithms.mc import MCCounts, mc_grid
from riskrl.algorithms.q_learning import greedy_policy
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_grid
from riskrl.base import rng as rngmod
from riskrl.base.errors import BadInput
from riskrl.base.files import (
    BREAKPOINTS_CSV,
    CONSTRAINED_CSV,
    CONSTRAINED_POLICY_CSV,
    OPTIMAL_CSV,
    OPTIMAL_POLICY_CSV,
    POLICY_CSV,
    Q_NPZ,
    ROBUST_CSV,
    ROBUST_POLICY_CSV,
)
from riskrl.envs.finite import FiniteModel, start_value
from riskrl.envs.grid import CELL_SAFE, GridModel
from riskrl.exact.breakpoints import StepFunction, Vertex, grid_breakpoints, grid_vertex, optimal_policy
from riskrl.exact.constrained import ConstrainedSolution, min_p_fail, occupancy_lp, solve_constrained
from riskrl.exact.grid import evaluate_policy, evaluate_policy_horizon, value_iteration
from riskrl.worlds.base import (
    ConstrainedReference,
    ForeignMethods,
    OptimalAtStart,
    Progress,
    ReferenceKind,
    Runs,
    SolveResult,
    TrainResult,
    TuneReference,
    World,
    default_eta_max,
    quiet,
)
from riskrl.worlds.foreign import column, where
from riskrl.worlds.risk import NAMES as RISK_METHODS
from riskrl.worlds.tabular_eval import evaluate_tabular, policy_digest, read_tabular_policy

if TYPE_CHECKING:
    import pandas as pd

Model = GridModel | FiniteModel


class TabularWorld(World):
    """A world with a finite model known exactly; see the module docstring."""

    learner = "q_learning"
    reference_kind = ReferenceKind.EXACT
    risk_methods = RISK_METHODS
    td_label = "TD(0)"
    params_file = Q_NPZ
    params_key = "q"
    can_diverge = False
    track_label = "exact, uncapped (the LP's constraint)"
    online_risk_keys = {"timeout": "the multiplier's cost rule"}

    def __init__(self, exp):
        super().__init__(exp)
        self._uncapped: dict[bytes, tuple[float, float]] = {}  # see uncapped_values

    @functools.cached_property
    def model(self) -> Model:
        """The model arrays, built on first use: a command's memory guard (``model_bytes``)
        sees their size before they are allocated."""
        return self.build_model()

    @abstractmethod
    def build_model(self) -> Model:
        """The model arrays of the experiment's env section."""

    # How states are named. The defaults: by index, in a column ``state`` (a grid: row, col).
    state_word: ClassVar[str] = "state"

    def state_columns(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """The columns that name ``states`` in policy tables; the first ``len(state_shape)``
        of them identify a state when a policy file is read back (``states_of``)."""
        return {"state": np.asarray(states)}

    def state_label(self, state: int) -> str:
        """One state as text (constrained.csv's randomized_states)."""
        cols = self.state_columns(np.array([state]))
        return ",".join(str(v[0]) for v in list(cols.values())[: len(self.state_shape)])

    def state_text(self, state: int) -> str:
        """One state as an error message names it."""
        return f"state {state}"

    def states_of(self, frame: pd.DataFrame, what: str) -> np.ndarray:
        """The state indices of a policy file's rows; BadInput for one that is not a state."""
        states = column(frame, "state", what, integer=True)
        outside = (states < 0) | (states >= self.n_states)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise BadInput(
                f"{what}: {where(frame, i)}: state {states[i]} is not a state (0..{self.n_states - 1})"
            )
        return states

    @property
    def n_states(self) -> int:
        return int(self.model.kind.size)

    @functools.cached_property
    def report_actions(self) -> tuple[str, ...]:
        """The start actions of the exact optimal policies at the experiment's etas (at most
        three, at least two: padded with the best others by Q*(I, a) at the first eta)."""
        opt = self.optimal_at_start()
        if not opt:
            return tuple(self.action_names[:2])
        ranked = [sorted(o.q_start, key=o.q_start.get, reverse=True) for o in opt.values()]
        chosen = list(dict.fromkeys(r[0] for r in ranked))[:3]
        for a in ranked[0]:
            if len(chosen) >= 2:
                break
            if a not in chosen:
                chosen.append(a)
        return tuple(chosen)

    @property
    def state_shape(self) -> tuple[int, ...]:
        """The array shape of a per-state table (a grid's (n_rows, n_cols))."""
        return (self.n_states,)

    # ----------------------------------------------------------------------------------------
    # The policy and what judges it

    def uncapped_values(self, policy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K,) exact uncapped P_fail and travel return from I of K policies (one absorbing-chain
        solve per distinct policy over the world's life: a constrained training, its mixture and
        the benchmark's judge see the same greedy policies again and again)."""
        p_fail, travel = np.empty(len(policy)), np.empty(len(policy))
        rw = self.exp.rewards
        for r, pol in enumerate(policy):
            key = pol.tobytes()
            if key not in self._uncapped:
                ev = evaluate_policy(self.model, pol)
                self._uncapped[key] = (
                    start_value(self.model, ev.p_fail),
                    start_value(self.model, ev.travel_return(rw.step_cost, rw.goal_reward)),
                )
            p_fail[r], travel[r] = self._uncapped[key]
        return p_fail, travel

    def online_values(
        self, policy: np.ndarray, runs: Runs, part: tuple[int, ...]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact uncapped P_fail and travel return from I (``exact_values``'
        p_fail_exact_uncapped); ``part`` draws nothing."""
        return self.uncapped_values(policy)

    def constrained_reference(self, deltas, eta_max, progress: Progress = quiet):
        """The LP's optimum over randomised policies (as ``riskrl solve --delta``)."""
        rw = self.exp.rewards
        lp = occupancy_lp(self.model)  # built once, shared by the Deltas (as solve does)
        out = {}
        for d in deltas:
            sol = solve_constrained(self.model, rw.step_cost, rw.goal_reward, float(d), lp=lp)
            out[d] = ConstrainedReference(
                float(d), sol.feasible, sol.travel_return if sol.feasible else float("nan"),
                float(sol.eta_dual) if sol.feasible else float("nan"), sol.min_p_fail,
            )  # fmt: skip
        return out

    def judge(self, policy, streams, episodes, mixture=False):
        p, travel = self.uncapped_values(policy)
        if mixture:  # exact values are linear in the mixture
            travel, p = np.array([travel.mean()]), np.array([p.mean()])
        return {"travel_return": travel, "p_fail": p, "p_fail_low": p, "p_fail_high": p}

    def policy_from_params(self, params: np.ndarray) -> np.ndarray:
        return greedy_policy(params)

    def param_shape(self) -> tuple[int, ...]:
        return (self.n_states, len(self.action_names))

    def start_actions(self, policy: np.ndarray) -> np.ndarray:
        return policy[:, self.model.start]

    # ----------------------------------------------------------------------------------------
    # Risk

    def td(self, policy, runs: Runs, progress: Progress, episodes: int | None = None, chunker=None):
        rk = self.exp.risk
        alpha = schedule_values(rk.schedule, rk.episodes if episodes is None else episodes)
        streams = runs.streams(self.exp.train.seed, rngmod.PHASE_TD)
        v, trace, steps = td_grid(
            self.model, policy, alpha, TDSpec.from_config(rk), streams, group=runs.group, chunker=chunker
        )
        return trace, v[:, self.model.start], steps

    def mc(self, policy, streams, episodes, group=None, chunker=None) -> MCCounts:
        rewards = RewardSpec.from_config(self.exp.rewards)
        max_steps = self.exp.risk.max_steps
        return mc_grid(
            self.model, policy, rewards, episodes, max_steps, streams, group=group, chunker=chunker
        )

    def exact_values(self, policy: np.ndarray, travel: bool = False) -> dict[str, np.ndarray]:
        """Exact P_fail of each policy from I: within the cap (the MC event), P_timeout, uncapped;
        with ``travel`` also the uncapped travel return (``travel_return_exact``: the return
        the LP and tune-eta's J are about) and, within the cap (what ``travel_return_mc`` and
        ``steps_mc`` estimate), ``travel_return_exact_capped`` and ``steps_exact_capped``.
        Each distinct policy is evaluated once."""
        model, rw = self.model, self.exp.rewards
        names = ["p_fail_exact", "p_timeout_exact", "p_fail_exact_uncapped"]
        if travel:
            names += ["travel_return_exact", "travel_return_exact_capped", "steps_exact_capped"]
        out = {k: np.empty(len(policy)) for k in names}
        cache: dict[bytes, tuple[float, ...]] = {}
        for r, pol in enumerate(policy):
            key = pol.tobytes()
            if key not in cache:
                p_fail, p_goal, p_run, steps = evaluate_policy_horizon(model, pol, self.exp.risk.max_steps)
                uncapped, travel_return = (v[0] for v in self.uncapped_values(pol[None]))
                values: tuple[float, ...] = (p_fail, p_run, uncapped)
                if travel:
                    values += (travel_return, -rw.step_cost * steps + rw.goal_reward * p_goal, steps)
                cache[key] = values
            for name, value in zip(names, cache[key], strict=True):
                out[name][r] = value
        return out

    @functools.cached_property
    def foreign(self) -> ForeignMethods:
        return ForeignMethods(
            self.name, ("exact", "mc", "td"), ("exact", "mc"),
            read=functools.partial(read_tabular_policy, self),
            evaluate=functools.partial(evaluate_tabular, self),
            digest=policy_digest, robust=self._robust_values,
        )  # fmt: skip

    def robust_tables(self, etas: list[float], low: float, high: float) -> dict[str, pd.DataFrame]:
        """Per eta, the robust-optimal policy (``exact.robust.robust_value_iteration``: the best
        worst case of the Lagrangian reward when the intended move's probability lies in [low,
        high]) beside the nominal optimal policy: their start actions, worst-case P_fail from I
        and the nominal policy's P_fail; and the robust policies (policy.csv columns)."""
        import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

        from riskrl.exact.robust import robust_evaluate, robust_value_iteration, slip_intervals

        try:
            imodel = slip_intervals(self.model, low, high)
        except ValueError as e:
            raise BadInput(f"--robust: {e}") from None
        rw, model, names = self.exp.rewards, self.model, self.action_names
        safe = np.flatnonzero(model.kind == CELL_SAFE)
        rows, pols = [], []
        for eta in etas:
            sol = robust_value_iteration(imodel, rw.step_cost, rw.goal_reward, float(eta))
            nominal, _ = optimal_policy(model, rw.step_cost, rw.goal_reward, float(eta))
            rows.append({
                "eta": float(eta), "success_prob": f"{low:g}:{high:g}",
                "start_action": names[sol.policy[model.start]],
                "v_start_worst": start_value(model, sol.v),
                "p_fail_worst": start_value(model, sol.p_fail_worst),
                "nominal_start_action": names[nominal[model.start]],
                "nominal_p_fail": start_value(model, evaluate_policy(model, nominal).p_fail),
                "nominal_p_fail_worst": robust_evaluate(imodel, nominal).start_worst,
            })  # fmt: skip
            frame = {"eta": float(eta), "seed": 0, **self.state_columns(safe)}
            frame["action"] = np.asarray(names)[sol.policy[safe]]
            pols.append(pd.DataFrame(frame))
        policies = pd.concat(pols, ignore_index=True) if pols else pd.DataFrame()
        return {ROBUST_CSV: pd.DataFrame(rows), ROBUST_POLICY_CSV: policies}

    def _robust_values(self, policy, low: float, high: float) -> dict:
        """Interval-model worst / best P_fail from I (``exact.robust``: the relaxation of a slip
        model, slot 0 the intended successor at probability in [low, high], the others sharing
        the rest -- an upper / lower bound on the one-parameter family's)."""
        from riskrl.exact.robust import robust_evaluate, slip_intervals

        if policy.kind != "deterministic":
            raise BadInput("--robust: evaluates deterministic policies")
        try:
            imodel = slip_intervals(self.model, low, high)
        except ValueError as e:
            raise BadInput(f"--robust: {e}") from None
        res = robust_evaluate(imodel, policy.data)
        return {
            "p_fail_robust_worst_uncapped": res.start_worst,
            "p_fail_robust_best_uncapped": res.start_best,
        }

    # ----------------------------------------------------------------------------------------
    # Run directory

    def extra_tables(self, result: TrainResult) -> dict[str, pd.DataFrame]:
        """policy.csv: the greedy action of every non-terminal state of every run."""
        import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

        safe = np.flatnonzero(self.model.kind == CELL_SAFE)
        runs = result.runs
        acts = np.asarray(self.action_names)[result.policy[:, safe]]
        frame = {runs.key: np.repeat(runs.group, safe.size), "seed": np.repeat(runs.seed, safe.size)}
        frame |= {k: np.tile(v, runs.n) for k, v in self.state_columns(safe).items()}
        frame["action"] = acts.ravel()
        return {POLICY_CSV: pd.DataFrame(frame)}

    # ----------------------------------------------------------------------------------------
    # Exact references

    def optimal_at_start(self) -> dict[float, OptimalAtStart]:
        """Per eta, Q*(I, .) and the optimal policy's P_fail; computed once per world (the
        report asks for it twice: ``report_actions`` and its reference lines)."""
        return dict(self._optimal_at_start)

    @functools.cached_property
    def _optimal_at_start(self) -> dict[float, OptimalAtStart]:
        model, rw = self.model, self.exp.rewards
        out = {}
        for eta in rw.eta or []:
            q, _ = value_iteration(model, rw.step_cost, rw.goal_reward, eta, self.exp.train.gamma)
            # The optimal policy as `riskrl solve` defines it (its tie rule; at lambda = 0 the LP's
            # surely terminating policy, not a greedy one that may cycle forever).
            pol, _ = optimal_policy(model, rw.step_cost, rw.goal_reward, eta)
            p_fail = start_value(model, evaluate_policy(model, pol).p_fail)
            out[float(eta)] = OptimalAtStart(
                {a: float(q[model.start, i]) for i, a in enumerate(self.action_names)}, p_fail
            )
        return out

    def step_function(self, eta_max: float) -> StepFunction:
        rw = self.exp.rewards
        return grid_breakpoints(self.model, rw.step_cost, rw.goal_reward, eta_max)

    def reference_breakpoints(self, eta_max: float, progress: Progress = quiet) -> pd.DataFrame:
        return breakpoints_table(self.step_function(max(1.0, float(eta_max))), self)

    def check_solve(self, deltas: list[float], resolution: int | None) -> None:
        if resolution is not None:
            raise BadInput("--resolution: applies to continuous experiments only (grids are solved exactly)")

    def solve(self, deltas, eta_max, resolution, progress: Progress = quiet) -> SolveResult:
        """optimal.csv (per eta of the config, if any), optimal_policy.csv, breakpoints.csv (the exact step
        function on [0, eta_max]) and, with ``deltas``, constrained.csv / constrained_policy.csv."""
        model = self.model
        lam, rg = self.exp.rewards.step_cost, self.exp.rewards.goal_reward
        eta_max = default_eta_max(self.exp) if eta_max is None else float(eta_max)
        secs: dict[str, float] = {}
        t0 = time.perf_counter()
        sf = self.step_function(eta_max)
        secs["breakpoints"] = time.perf_counter() - t0
        tables = {}
        if self.exp.rewards.eta:  # a constrained experiment has no fixed eta to solve for
            t0 = time.perf_counter()
            optimal, optimal_pol = optimal_table(self, lam, rg, self.exp.rewards.eta, sf)
            secs["optimal"] = time.perf_counter() - t0
            tables = {OPTIMAL_CSV: optimal, OPTIMAL_POLICY_CSV: optimal_pol}
        tables[BREAKPOINTS_CSV] = breakpoints_table(sf, self)
        sols: list[ConstrainedSolution] = []
        if deltas:
            t0 = time.perf_counter()
            lp = occupancy_lp(model)
            best_p, _ = min_p_fail(lp, lam, rg)
            sols = [solve_constrained(model, lam, rg, d, lp=lp) for d in deltas]
            tables[CONSTRAINED_CSV], tables[CONSTRAINED_POLICY_CSV] = constrained_tables(
                sols, sf, self, best_p
            )
            secs["lp"] = time.perf_counter() - t0
        timing = ", ".join(f"{k} {v:.2f} s" for k, v in secs.items())
        n = len(sf.vertices)
        progress(f"solve: {n} optimal polic{'y' if n == 1 else 'ies'} on [0, {sf.eta_high[-1]:g}]; {timing}")
        return SolveResult(tables)

    def tune_reference(self, delta: float, eta_top: float, progress: Progress = quiet) -> TuneReference:
        """The exact step function on [0, eta_top], the LP optimum J*(Delta) and the best
        deterministic eta-policy meeting Delta."""
        lam, rg = self.exp.rewards.step_cost, self.exp.rewards.goal_reward
        sf = self.step_function(eta_top)
        sol = solve_constrained(self.model, lam, rg, delta)
        k = sf.best_meeting(delta)
        summary = {
            "optimum_feasible": sol.feasible,
            "optimum_travel_return": sol.travel_return if sol.feasible else None,
            "optimum_p_fail": sol.p_fail if sol.feasible else None,
            "optimum_eta_dual": sol.eta_dual if sol.feasible else None,
            "min_p_fail": sol.min_p_fail if not sol.feasible else None,
            "best_eta_policy_travel_return": sf.vertices[k].travel_return if k is not None else None,
            "best_eta_policy_p_fail": sf.vertices[k].p_fail if k is not None else None,
            "best_eta_policy_eta_interval": None
            if k is None
            else [float(sf.eta_low[k]), float(sf.eta_high[k])],
        }
        return TuneReference(breakpoints_table(sf, self), summary, list(sf.breakpoints))


# --------------------------------------------------------------------------------------------
# Tables of `riskrl solve`


def optimal_table(
    world: TabularWorld,
    step_cost: float,
    goal_reward: float,
    etas: list[float],
    sf: StepFunction | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """optimal.csv and optimal_policy.csv (policy.csv columns; seed is 0: one policy per eta)."""
    import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

    model, names = world.model, world.action_names
    rows, pol_rows = [], []
    safe = np.flatnonzero(model.kind == CELL_SAFE)
    for eta in etas:
        policy, q = optimal_policy(model, step_cost, goal_reward, float(eta))
        v = q.max(axis=1)
        vert = grid_vertex(model, policy, step_cost, goal_reward)
        s = model.start
        row = {"eta": float(eta), "start_action": names[policy[s]], "v_start": start_value(model, v)}
        row.update({f"q_start_{a}": q[s, i] for i, a in enumerate(names)})
        row.update(p_fail=vert.p_fail, p_goal=vert.p_goal, steps=vert.steps, travel_return=vert.travel_return)
        if sf is not None and eta <= sf.eta_high[-1]:
            k = sf.interval(float(eta))
            row.update(eta_low=sf.eta_low[k], eta_high=sf.eta_high[k])
        rows.append(row)
        frame = {"eta": float(eta), "seed": 0, **world.state_columns(safe)}
        frame["action"] = np.asarray(names)[policy[safe]]
        pol_rows.append(pd.DataFrame(frame))
    return pd.DataFrame(rows), pd.concat(pol_rows, ignore_index=True)


def breakpoints_table(sf: StepFunction, world: TabularWorld) -> pd.DataFrame:
    """breakpoints.csv: one row per interval of the step function."""
    import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

    start, names = world.model.start, world.action_names
    return pd.DataFrame(
        {
            "eta_low": sf.eta_low,
            "eta_high": sf.eta_high,
            "p_fail": [v.p_fail for v in sf.vertices],
            "p_goal": [v.p_goal for v in sf.vertices],
            "steps": [v.steps for v in sf.vertices],
            "travel_return": [v.travel_return for v in sf.vertices],
            "start_action": [names[v.policy[start]] for v in sf.vertices],
        }
    )


def constrained_tables(
    sols: list[ConstrainedSolution], sf: StepFunction, world: TabularWorld, best_p: float
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """constrained.csv (with the best eta-policy meeting each Delta) and constrained_policy.csv."""
    import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

    rows, pol = [], []
    names = world.action_names
    safe = np.flatnonzero(world.model.kind == CELL_SAFE)
    state_cols = world.state_columns(safe)
    for sol in sols:
        row = {
            "delta": sol.delta,
            "feasible": sol.feasible,
            "travel_return": sol.travel_return if sol.feasible else np.nan,
            "p_fail": sol.p_fail if sol.feasible else np.nan,
            "p_goal": sol.p_goal if sol.feasible else np.nan,
            "steps": sol.steps if sol.feasible else np.nan,
            "eta_dual": sol.eta_dual,
            "randomized_states": ";".join(world.state_label(s) for s in sol.randomized_states),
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
            frame = {"delta": sol.delta, **state_cols}
            for i, a in enumerate(names):
                frame[f"p_{a}"] = sol.policy[safe, i]
            pol.append(pd.DataFrame(frame))
    cols = ["delta", *state_cols] + [f"p_{a}" for a in names]
    return pd.DataFrame(rows), (pd.concat(pol, ignore_index=True) if pol else pd.DataFrame(columns=cols))


__all__ = [
    "POLICY_CSV",
    "EpisodeLog",
    "TabularWorld",
    "breakpoints_table",
    "constrained_tables",
    "optimal_table",
]
