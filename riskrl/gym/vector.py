"""Native vector envs: N copies of a world stepped together in one Numba kernel.

Gymnasium 1.x ``VectorEnv``s with next-step autoreset (``metadata["autoreset_mode"]``, as
``CartPoleVectorEnv``): the step after a copy terminates or is truncated resets it to the start
(its action is ignored, reward 0, both flags False). Each step draws all copies' randomness from
``self.np_random`` at once (one uniform per copy on a grid, two standard normals in the
continuous world) and hands it to the kernel, which calls the same step functions as the
single envs and the learners (``envs.grid.grid_step``; ``envs.continuous.move`` / ``classify``;
for a free heading angle, ``env.actions: {type: continuous}``, ``move_angle`` with ``Box(-pi, pi,
(1,))`` actions per copy, (N, 1) float64 in all; with a speed factor ``move_heading`` with
``Box((-pi, 0), (pi, 1), (2,))`` per copy, (N, 2) in all).
``info`` holds arrays: ``cost``, ``outcome`` (strings as in the single envs) and, on grids,
``row`` and ``col``. The step cap is ``max_steps`` or Gymnasium's ``max_episode_steps`` (what
``gymnasium.make_vec(id, n, max_episode_steps=N)`` passes; both: they must agree), default
``risk.max_steps``; a capped step is ``truncated`` with outcome ``truncated``, and
``spec.max_episode_steps`` says the cap. ``make bench`` compares the steps/s with
``gymnasium.vector.SyncVectorEnv`` of the single env.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from riskrl.base.config import Experiment
from riskrl.base.jit import jit
from riskrl.envs.continuous import classify, free_angle, has_speed, move, move_heading
from riskrl.envs.grid import ACTIONS, CELL_GOAL, CELL_SAFE, CELL_UNSAFE, grid_step
from riskrl.exact.grid import terminal_rewards
from riskrl.gym.build import VECTOR_KEYWORDS, experiment_from
from riskrl.gym.continuous import action_box, action_range, observation_bounds
from riskrl.gym.grid import OUTCOMES, CapInSpec, step_cap
from riskrl.worlds import world_of

RUNNING, GOAL_OUT, FAIL_OUT, TRUNCATED = range(4)  # indices of OUTCOMES
_OUTCOMES = np.asarray(OUTCOMES)


class Flags(NamedTuple):
    """Per-copy step results, written in place by the kernels: (N,) each."""

    reward: np.ndarray  # float64
    terminated: np.ndarray  # bool
    truncated: np.ndarray  # bool
    cost: np.ndarray  # float64
    outcome: np.ndarray  # int64, index into OUTCOMES


def _flags(n: int) -> Flags:
    return Flags(np.zeros(n), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n), np.zeros(n, np.int64))


@jit
def _finish(flags, i, kind, t, max_steps, prev_done):
    """Flags of copy i after a step into a cell / point of ``kind`` at step count t."""
    term = kind != CELL_SAFE
    trunc = (not term) and max_steps > 0 and t >= max_steps
    flags.terminated[i] = term
    flags.truncated[i] = trunc
    flags.cost[i] = 1.0 if kind == CELL_UNSAFE else 0.0
    if kind == CELL_GOAL:
        flags.outcome[i] = GOAL_OUT
    elif kind == CELL_UNSAFE:
        flags.outcome[i] = FAIL_OUT
    else:
        flags.outcome[i] = TRUNCATED if trunc else RUNNING
    prev_done[i] = term or trunc


@jit
def _autoreset(flags, i, steps, prev_done):
    steps[i] = 0
    prev_done[i] = False
    flags.reward[i] = 0.0
    flags.terminated[i] = False
    flags.truncated[i] = False
    flags.cost[i] = 0.0
    flags.outcome[i] = RUNNING


@jit
def _grid_steps(model, rewards, max_steps, actions, u, state, steps, prev_done, flags):
    """One step of every copy. state, steps, prev_done: (N,) int64 / int64 / bool, in place.

    rewards: (S,) reward for entering each cell. u: (N,) uniforms in [0, 1).
    """
    next_state, cdf, kind = model.next_state, model.cdf, model.kind
    for i in range(state.shape[0]):
        if prev_done[i]:
            state[i] = model.start
            _autoreset(flags, i, steps, prev_done)
            continue
        s2 = grid_step(next_state, cdf, state[i], actions[i], u[i])
        state[i] = s2
        steps[i] += 1
        flags.reward[i] = rewards[s2]
        _finish(flags, i, kind[s2], steps[i], max_steps, prev_done)


class StepReward(NamedTuple):
    """The continuous vector env's reward: -step_cost per step, +goal_reward, -eta on failure."""

    step_cost: float
    goal_reward: float
    eta: float


@jit
def _land(model, reward, max_steps, i, x, y, x2, y2, state, steps, prev_done, flags):
    """Copy i moved from (x, y) to (x2, y2): its new point, step count, reward and end flags
    (what every continuous step does after its move)."""
    kind = classify(model.box, model.obstacles, model.goals, model.segment, x, y, x2, y2)
    state[i, 0] = x2
    state[i, 1] = y2
    steps[i] += 1
    r = -reward.step_cost
    if kind == CELL_GOAL:
        r += reward.goal_reward
    elif kind == CELL_UNSAFE:
        r -= reward.eta
    flags.reward[i] = r
    _finish(flags, i, kind, steps[i], max_steps, prev_done)


@jit
def _continuous_steps(model, reward, max_steps, actions, noise, state, steps, prev_done, flags):
    """One step of every copy. state: (N, 2) points; noise: (N, 2) standard normals.

    reward: StepReward (lambda, R^G, eta).
    """
    beta, sigma = model.moves, model.noise_std
    for i in range(state.shape[0]):
        if prev_done[i]:
            state[i, 0] = model.start[0]
            state[i, 1] = model.start[1]
            _autoreset(flags, i, steps, prev_done)
            continue
        x = state[i, 0]
        y = state[i, 1]
        x2, y2 = move(beta, sigma, x, y, actions[i], noise[i, 0], noise[i, 1])
        _land(model, reward, max_steps, i, x, y, x2, y2, state, steps, prev_done, flags)


@jit
def _angle_steps(model, reward, max_steps, thetas, speeds, noise, state, steps, prev_done, flags):
    """``_continuous_steps`` for heading angles (``env.actions: {type: continuous}``): thetas (N,)
    float64 radians, speeds (N,) the speed factors (ones without a speed factor), the step
    ``move_heading`` (which wraps the angles to [-pi, pi) and clips the speeds to [0, 1]; at
    speed 1 bit for bit ``move_angle``)."""
    beta, sigma = model.step, model.noise_std
    for i in range(state.shape[0]):
        if prev_done[i]:
            state[i, 0] = model.start[0]
            state[i, 1] = model.start[1]
            _autoreset(flags, i, steps, prev_done)
            continue
        x = state[i, 0]
        y = state[i, 1]
        x2, y2 = move_heading(beta, sigma, x, y, thetas[i], speeds[i], noise[i, 0], noise[i, 1])
        _land(model, reward, max_steps, i, x, y, x2, y2, state, steps, prev_done, flags)


class _WorldVectorEnv(CapInSpec, VectorEnv):
    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def _setup(
        self,
        num_envs: int,
        exp: Experiment,
        eta: float,
        max_steps: int | None,
        max_episode_steps: int | None,
        names: tuple[str, ...] = ACTIONS,
    ) -> None:
        """``names``: the world's actions (a continuous world's K headings, else the compass)."""
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self.experiment = exp
        rw = exp.rewards
        self.step_cost, self.goal_reward, self.eta = float(rw.step_cost), float(rw.goal_reward), float(eta)
        self.max_steps = step_cap(exp, max_steps, max_episode_steps)
        self.action_names = names
        self.single_action_space = spaces.Discrete(len(names))
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self.prev_done = np.zeros(self.num_envs, dtype=bool)
        self.flags = _flags(self.num_envs)
        self.render_mode = None

    def _actions(self, actions) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be {self.num_envs} integers, got shape {a.shape} {a.dtype}")
        if a.min() < 0 or a.max() >= len(self.action_names):
            raise ValueError(f"actions must be {action_range(self.action_names)}")
        return a.astype(np.int64, copy=False)

    def _reset_counters(self, seed) -> None:
        super().reset(seed=seed)
        self.steps[:] = 0
        self.prev_done[:] = False

    def _result(self, obs: np.ndarray, info: dict[str, Any]):
        f = self.flags
        info = {"cost": f.cost.copy(), "outcome": _OUTCOMES[f.outcome], **info}
        return obs, f.reward.copy(), f.terminated.copy(), f.truncated.copy(), info


class GridVectorEnv(_WorldVectorEnv):
    """``num_envs`` copies of a grid world (arguments as ``riskrl.gym.GridEnv``)."""

    def __init__(
        self,
        num_envs: int = 1,
        experiment: str | Path | Experiment | None = None,
        *,
        config: dict[str, Any] | None = None,
        eta: float = 0.0,
        max_steps: int | None = None,
        max_episode_steps: int | None = None,
        **kwargs: Any,
    ):
        exp = experiment_from("grid", experiment, config, keywords=VECTOR_KEYWORDS, **kwargs)
        world = world_of(exp)  # experiment_from checked its type
        self._setup(num_envs, exp, eta, max_steps, max_episode_steps)
        self.model, self.shape = world.model, world.shape
        self.rewards = terminal_rewards(self.model, self.step_cost, self.goal_reward, self.eta)
        self.single_observation_space = spaces.Discrete(int(self.model.kind.size))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.state = np.full(self.num_envs, self.model.start, dtype=np.int64)

    def _cells(self) -> dict[str, np.ndarray]:
        return {"row": self.state // self.shape.n_cols, "col": self.state % self.shape.n_cols}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._reset_counters(seed)
        self.state[:] = self.model.start
        return self.state.copy(), self._cells()

    def step(self, actions):
        a = self._actions(actions)
        u = self.np_random.random(self.num_envs)
        _grid_steps(
            self.model, self.rewards, self.max_steps, a, u, self.state, self.steps, self.prev_done, self.flags
        )
        return self._result(self.state.copy(), self._cells())


class ContinuousVectorEnv(_WorldVectorEnv):
    """``num_envs`` copies of a continuous world (arguments as ``riskrl.gym.ContinuousEnv``)."""

    def __init__(
        self,
        num_envs: int = 1,
        experiment: str | Path | Experiment | None = None,
        *,
        config: dict[str, Any] | None = None,
        eta: float = 0.0,
        max_steps: int | None = None,
        max_episode_steps: int | None = None,
        **kwargs: Any,
    ):
        exp = experiment_from("continuous", experiment, config, keywords=VECTOR_KEYWORDS, **kwargs)
        world = world_of(exp)
        self._setup(num_envs, exp, eta, max_steps, max_episode_steps, world.action_names)
        self.model = world.model
        self.angles = free_angle(self.model)
        self.speed = has_speed(self.model)
        if self.angles:  # a free heading angle: Box(-pi, pi, (1,)) per copy, as the single env
            self.single_action_space = action_box(self.speed)  # (2,) with a speed factor
            self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.reward = StepReward(float(self.step_cost), float(self.goal_reward), float(self.eta))
        self.low, self.high = observation_bounds(self.model)
        self.single_observation_space = spaces.Box(self.low, self.high, shape=(2,), dtype=np.float64)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.state = np.tile(self.model.start, (self.num_envs, 1))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._reset_counters(seed)
        self.state[:] = self.model.start
        return self.state.copy(), {}

    def _angles(self, actions) -> tuple[np.ndarray, np.ndarray]:
        """(N,) float64 angles from (N, 1) or (N,) finite numbers (a finite angle outside
        [-pi, pi) is wrapped, as the single env does) and (N,) speeds (ones; with a speed
        factor column 1 of (N, 2) finite numbers, clipped to [0, 1] in the step); ValueError else."""
        a = np.asarray(actions)
        n = self.num_envs
        if self.speed:
            if a.shape != (n, 2) or a.dtype.kind not in "fiu" or not np.isfinite(a).all():
                raise ValueError(
                    f"actions must be {n} finite (heading angle in radians, speed factor in [0, 1]), "
                    f"shape ({n}, 2), got {a.shape} {a.dtype}"
                )
            a = a.astype(np.float64)
            return np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1])
        if a.shape not in ((n, 1), (n,)) or a.dtype.kind not in "fiu":
            raise ValueError(
                f"actions must be {n} finite heading angles in radians, shape ({n}, 1), "
                f"got {a.shape} {a.dtype}"
            )
        a = a.reshape(n).astype(np.float64)
        if not np.isfinite(a).all():
            raise ValueError(f"actions must be {n} finite heading angles in radians, got {a}")
        return a, np.ones(n)

    def step(self, actions):
        a = self._angles(actions) if self.angles else (self._actions(actions),)
        noise = self.np_random.standard_normal((self.num_envs, 2))
        (_angle_steps if self.angles else _continuous_steps)(
            self.model,
            self.reward,
            self.max_steps,
            *a,
            noise,
            self.state,
            self.steps,
            self.prev_done,
            self.flags,
        )
        return self._result(np.clip(self.state, self.low, self.high), {})
