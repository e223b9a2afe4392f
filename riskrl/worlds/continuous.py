"""The continuous world of Section III: SARSA with linear features, semi-gradient TD(0), Monte
Carlo, and the DP reference; for a free heading angle (``env.actions: {type: continuous}``) the
actor-critic and Monte Carlo of its greedy, mean-heading policy (``worlds.learners``: each
learner's policy rows, start actions and Monte Carlo).

The policy of a continuous run is its SARSA weights, (R, A, F) float64 (greedy in Q(x, .) =
w . phi(x)); ``policy_from_params`` is the identity. Reference: a DP approximation (value
iteration on a fine cell grid with the Gaussian step kernel, ``exact.continuous_dp``), its policy
evaluated by Monte Carlo in the true dynamics.
"""

from __future__ import annotations

import functools
import time
from typing import TYPE_CHECKING

import numpy as np

from riskrl.algorithms.common import RewardSpec, TDSpec
from riskrl.algorithms.features import FeatureSpec, build_features
from riskrl.algorithms.mc import MCCounts
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_continuous
from riskrl.base import rng as rngmod
from riskrl.base.config import Features
from riskrl.base.errors import BadInput
from riskrl.base.files import BREAKPOINTS_CSV, OPTIMAL_CSV, OPTIMAL_POLICY_CSV, WEIGHTS_NPZ
from riskrl.base.risk_methods import MC, TD
from riskrl.envs.continuous import (
    ACTIONS,
    CELL_SAFE,
    ContinuousModel,
    action_labels,
    build_continuous,
    free_angle,
    reference_env,
)
from riskrl.exact.constrained import mixture_optimum
from riskrl.exact.continuous_dp import (
    DEFAULT_SWEEP,
    SWEEP_RESOLUTION,
    ContinuousReference,
    DPSolution,
    mc_cell_policy,
    reference_breakpoints,
)
from riskrl.worlds.angle_eval import (
    ANGLE_METHODS,
    angle_digest,
    check_angle_callable,
    evaluate_angles,
    mc_angles,
    read_angle_policy,
)
from riskrl.worlds.base import (
    ConstrainedReference,
    ForeignMethods,
    Progress,
    ReferenceKind,
    Runs,
    SolveResult,
    TuneReference,
    World,
    default_eta_max,
    quiet,
)
from riskrl.worlds.continuous_eval import (
    check_action_callable,
    evaluate_continuous,
    mc_of,
    policy_digest,
    read_continuous_policy,
)
from riskrl.worlds.learners import learner_of

if TYPE_CHECKING:
    import pandas as pd


# dp_sweep's results in this process: (reference world JSON, step cost, goal reward, eta_max) ->
# breakpoints frame.
_SWEEPS: dict[tuple, pd.DataFrame] = {}


class ContinuousWorld(World):
    name = "continuous"
    action_names = ACTIONS
    report_actions = ("W", "E")  # the two ways around the obstacle of the paper's world
    learner = "sarsa"
    reference_kind = ReferenceKind.DP
    risk_methods = (TD, MC)
    td_label = "semi-gradient TD(0)"
    params_file = WEIGHTS_NPZ
    params_key = "weights"
    can_diverge = True
    online_risk_keys = {
        "timeout": "the multiplier's cost rule",
        "max_steps": "the cap of the Monte Carlo rollouts that track each update's P_fail",
    }

    def __init__(self, exp):
        super().__init__(exp)
        self.model: ContinuousModel = build_continuous(exp.env)
        self.spec: FeatureSpec = build_features(exp.features or Features())
        self.kernel = learner_of(exp.train.algorithm)  # its policy rows, start actions and MC
        # The DP reference's world: a free angle's over K headings (``reference_headings``).
        ref_env = reference_env(exp.env)
        self._ref_model = self.model if ref_env is exp.env else build_continuous(ref_env)
        self._ref_names = action_labels(ref_env)
        self.learner = exp.train.algorithm
        self.risk_methods = self.kernel.risk_methods
        self.action_names = self.kernel.rows(self)
        self.n_actions = len(self.action_names)
        if free_angle(self.model):  # a free heading (the actor-critic): no actions to report
            self.report_actions = ()
        elif self.action_names != ACTIONS:  # K headings: the two ways around are those nearest W, E
            ways = (self.action_names[self.n_actions // 2], self.action_names[0])
            self.report_actions = tuple(dict.fromkeys(ways))  # one heading: itself, once

    # ----------------------------------------------------------------------------------------
    # The policy and what judges it

    @property
    def track_label(self) -> str:  # type: ignore[override]
        n = self.exp.constraint.eval_episodes if self.exp.constraint else 0
        return f"Monte Carlo, {n:,} rollouts capped at risk.max_steps = {self.exp.risk.max_steps}"

    def online_values(
        self, policy: np.ndarray, runs: Runs, part: tuple[int, ...]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(R,) Monte Carlo P(fail within risk.max_steps) (a capped rollout is not a failure)
        and travel return of each policy: ``constraint.eval_episodes`` rollouts from the
        PHASE_TRACK stream ``part`` ((0, k): update k; (1, j): the mixture's member j)."""
        n = self.exp.constraint.eval_episodes
        streams = runs.streams(self.exp.train.seed, rngmod.PHASE_TRACK, part)
        mc = self.mc(policy, streams, n, group=runs.group)
        return mc.counts[:, 1] / n, mc.travel[:, 0] / n

    def policy_from_params(self, params: np.ndarray) -> np.ndarray:
        return np.asarray(params, dtype=np.float64)

    def param_shape(self) -> tuple[int, ...]:
        return (self.n_actions, self.spec.n_features)

    def start_actions(self, policy: np.ndarray) -> np.ndarray:
        return self.kernel.start_actions(self, policy)

    def check_policy(self, policy: np.ndarray, runs: Runs) -> np.ndarray:
        weights = np.asarray(policy, dtype=np.float64)
        if weights.shape != (runs.n, self.n_actions, self.spec.n_features):
            want = f"({runs.n}, {self.n_actions}, {self.spec.n_features})"
            raise ValueError(f"weights must be {want}, got {weights.shape}")
        return weights

    # ----------------------------------------------------------------------------------------
    # Risk

    def td(self, policy, runs: Runs, progress: Progress, episodes: int | None = None, chunker=None):
        rk = self.exp.risk
        alpha = schedule_values(rk.schedule, rk.episodes if episodes is None else episodes)
        args = (
            alpha, TDSpec.from_config(rk, self.exp.train.max_weight),
            runs.streams(self.exp.train.seed, rngmod.PHASE_TD), runs.group, chunker,
        )  # fmt: skip
        if self.kernel.td is not None:  # the learner's policy form (the actor-critic's headings)
            _, trace, steps, diverged = self.kernel.td(self, policy, *args)
        else:
            _, trace, steps, diverged = td_continuous(self.model, self.spec, policy, *args)
        p_fail = trace[:, -1].copy()
        p_fail[diverged] = np.nan
        if diverged.any():
            progress(
                f"WARNING: TD(0) diverged for {int(diverged.sum())} of {runs.n} policies "
                f"({runs.describe(diverged)}); their p_fail_td is left blank"
            )
        return trace, p_fail, steps

    def mc(self, policy, streams, episodes, group=None, chunker=None) -> MCCounts:
        rewards = RewardSpec.from_config(self.exp.rewards)
        return self.kernel.mc(self, policy, rewards, streams, episodes, group, chunker)

    @functools.cached_property
    def foreign(self) -> ForeignMethods:
        if free_angle(self.model):  # heading-angle policies: MC and DP (worlds.angle_eval)
            return ForeignMethods(
                self.name, ANGLE_METHODS, ANGLE_METHODS,
                read=functools.partial(read_angle_policy, self),
                evaluate=functools.partial(evaluate_angles, self),
                digest=functools.partial(angle_digest, self),
                rollouts=functools.partial(mc_angles, self),
                check_callable=functools.partial(check_angle_callable, self),
            )  # fmt: skip
        return ForeignMethods(
            self.name, ("mc", "dp"), ("mc", "dp"), read=functools.partial(read_continuous_policy, self),
            evaluate=functools.partial(evaluate_continuous, self),
            digest=functools.partial(policy_digest, self),
            rollouts=functools.partial(mc_of, self),
            check_callable=functools.partial(check_action_callable, self),
        )  # fmt: skip

    # ----------------------------------------------------------------------------------------
    # The DP reference

    def dp_reference(self, resolution: int | None = None) -> ContinuousReference:
        """The DP over the world's actions, or for a free angle over ``reference_headings`` K
        evenly spaced headings (its start action and policy name headings: ``0deg``, ...)."""
        return ContinuousReference.build(self._ref_model, resolution)

    def dp_breakpoints(
        self, eta_max: float, ref: ContinuousReference, progress: Progress = quiet, n_eta: int = DEFAULT_SWEEP
    ) -> pd.DataFrame:
        """breakpoints.csv of the DP reference's eta sweep at the resolution of ``ref``."""
        import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

        rw = self.exp.rewards
        segments = reference_breakpoints(ref, rw.step_cost, rw.goal_reward, eta_max, n_eta, progress=progress)
        return pd.DataFrame(
            [
                {
                    "eta_low": seg.eta_low,
                    "eta_high": seg.eta_high,
                    "p_fail": seg.values["p_fail_dp"],
                    "p_goal": seg.values["p_goal_dp"],
                    "steps": seg.values["steps_dp"],
                    "travel_return": -rw.step_cost * seg.values["steps_dp"]
                    + rw.goal_reward * seg.values["p_goal_dp"],
                    "start_action": self._ref_names[seg.solution.start_action],
                    "resolution": ref.grid.n,
                }
                for seg in segments
            ]
        )

    def dp_sweep(self, eta_max: float, progress: Progress = quiet) -> pd.DataFrame:
        """breakpoints.csv of the DP eta sweep on [0, eta_max] at the sweep resolution. A pure
        function of the reference's world, rewards and eta_max, so computed once per process
        for each (the benchmark asks for it per world, Delta and tune run; worlds that differ
        only in training options share it) and returned as a copy."""
        rw = self.exp.rewards
        key = (reference_env(self.exp.env).model_dump_json(), rw.step_cost, rw.goal_reward, float(eta_max))
        if key not in _SWEEPS:
            ref = self.dp_reference(SWEEP_RESOLUTION)
            _SWEEPS[key] = self.dp_breakpoints(float(eta_max), ref, progress)
        return _SWEEPS[key].copy()

    def reference_breakpoints(self, eta_max: float, progress: Progress = quiet) -> pd.DataFrame:
        """The DP eta sweep at the sweep resolution on [0, max(1, eta_max)]."""
        return self.dp_sweep(max(1.0, float(eta_max)), progress)

    def optimal_row(
        self, ref: ContinuousReference, sol: DPSolution, mc: bool = True
    ) -> dict[str, float | str]:
        """One optimal.csv row: Q(I, .) from the DP, values by MC (true dynamics) and the DP model."""
        exp, rw = self.exp, self.exp.rewards
        row: dict[str, float | str] = {
            "eta": sol.eta,
            "start_action": self._ref_names[sol.start_action],
            "v_start": float(sol.q_start.max()),
        }
        row.update({f"q_start_{a}": float(sol.q_start[i]) for i, a in enumerate(self._ref_names)})
        dp = ref.evaluate(sol)
        if mc:
            row.update(
                mc_cell_policy(
                    self._ref_model,
                    sol,
                    RewardSpec.from_config(rw),
                    exp.risk.mc_episodes,
                    exp.risk.max_steps,
                    exp.train.seed,
                )
            )
        row.update(dp)
        row["travel_return_dp"] = -rw.step_cost * dp["steps_dp"] + rw.goal_reward * dp["p_goal_dp"]
        row["resolution"] = ref.grid.n
        return row

    def check_solve(self, deltas: list[float], resolution: int | None) -> None:
        if deltas:
            raise BadInput(
                "--delta: the exact constrained LP is for grid worlds; read breakpoints.csv instead"
            )

    def solve(self, deltas, eta_max, resolution, progress: Progress = quiet) -> SolveResult:
        """optimal.csv, optimal_policy.csv (cell actions) and an approximate breakpoints.csv."""
        import pandas as pd  # deferred: import riskrl.gym does without pandas (~0.4 s)

        self.check_solve(deltas, resolution)
        rw = self.exp.rewards
        secs: dict[str, float] = {}
        t0 = time.perf_counter()
        ref = self.dp_reference(resolution)
        rows, pol = [], []
        cx, cy = ref.grid.centres()
        ii, jj = np.nonzero(ref.grid.kind == CELL_SAFE)  # the safe cells, rows of optimal_policy.csv
        v = None
        for eta in sorted(rw.eta or []):
            sol = ref.solve(rw.step_cost, rw.goal_reward, float(eta), v)
            v = sol.v
            rows.append(self.optimal_row(ref, sol))
            pol.append(
                pd.DataFrame(
                    {
                        "eta": float(eta),
                        "seed": 0,
                        "x": cx[ii],
                        "y": cy[jj],
                        "action": np.asarray(self._ref_names)[sol.policy[ii, jj]],
                    }
                )
            )
            last = rows[-1]
            progress(
                f"solve: eta {eta:g}: DP {sol.sweeps} sweeps, start {self._ref_names[sol.start_action]}, "
                f"P_fail MC "
                f"{last['p_fail']:.4f} [{last['p_fail_low']:.4f}, {last['p_fail_high']:.4f}], "
                f"DP model {last['p_fail_dp']:.4f}"
            )
        secs["reference"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        em = default_eta_max(self.exp) if eta_max is None else float(eta_max)
        n_sweep = min(ref.grid.n, SWEEP_RESOLUTION)
        sweep_ref = ref if n_sweep == ref.grid.n else self.dp_reference(n_sweep)
        bp = self.dp_breakpoints(em, sweep_ref, progress)
        secs["sweep"] = time.perf_counter() - t0
        tables = (
            {OPTIMAL_CSV: pd.DataFrame(rows), OPTIMAL_POLICY_CSV: pd.concat(pol, ignore_index=True)}
            if rows
            else {}
        )
        tables[BREAKPOINTS_CSV] = bp
        progress("solve: " + ", ".join(f"{k} {v:.2f} s" for k, v in secs.items()))
        return SolveResult(tables)

    def constrained_reference(self, deltas, eta_max, progress: Progress = quiet):
        """The best mixture of the DP reference's policies over its eta sweep on [0, eta_max]
        (``exact.constrained.mixture_optimum`` on their DP-model values, uncapped): an
        approximation of Problem 1's optimum (the DP's cell grid), so a learned policy may beat it."""
        progress(f"DP reference sweep on [0, {eta_max:g}] (resolution {SWEEP_RESOLUTION})")
        bp = self.dp_sweep(eta_max, progress)
        out = {}
        for d in deltas:
            m = mixture_optimum(bp["p_fail"].to_numpy(), bp["travel_return"].to_numpy(), float(d))
            out[d] = ConstrainedReference(float(d), m.feasible, m.travel_return, m.eta, m.min_p_fail)
        return out

    def tune_reference(self, delta: float, eta_top: float, progress: Progress = quiet) -> TuneReference:
        """The DP reference's eta sweep (sweep resolution) and its best row meeting Delta: what an
        optimal policy could reach (model values, not a certificate)."""
        progress(f"tune: DP reference sweep on [0, {eta_top:g}] (resolution {SWEEP_RESOLUTION})")
        bp = self.dp_sweep(eta_top)
        ok = bp[bp["p_fail"] <= delta]
        best = ok.loc[ok["travel_return"].idxmax()] if len(ok) else None
        summary = {
            "kind": "continuous DP reference (value iteration on a cell grid, DP model values, uncapped)",
            "resolution": int(SWEEP_RESOLUTION),
            "min_p_fail": float(bp["p_fail"].min()),
            "best_meeting_delta": None
            if best is None
            else {
                "eta_low": float(best["eta_low"]),
                "eta_high": float(best["eta_high"]),
                "p_fail": float(best["p_fail"]),
                "travel_return": float(best["travel_return"]),
                "start_action": str(best["start_action"]),
            },
        }
        return TuneReference(bp, summary, None)
