"""The continuous world of Section III as a Gymnasium env.

Observation ``Box`` float64 of shape (2,): the point (x1, x2) -- inside the open box while the
episode runs, the end point of the last step (possibly outside it) when it has failed. The
space is the box widened by one step plus 8 noise standard deviations (``observation_bounds``),
so a failing end point lies outside it with probability < 1e-15 per step; such a point is
clipped into the space (only the terminal observation can be);
actions ``Discrete(4)``: N, W, S, E (``Discrete(K)`` for K headings; for a free heading angle,
``env.actions: {type: continuous}``, ``Box(-pi, pi, (1,))`` float64, the angle in radians, 0 =
east, counter-clockwise: a finite angle outside the box is wrapped, as the kernels do; the step is
``envs.continuous.move_angle``; with a speed factor, ``{type: continuous, speed: true}``,
``Box((-pi, 0), (pi, 1), (2,))``: (angle, speed), a finite speed outside [0, 1] clipped to it
as the dynamics do, the step ``envs.continuous.move_heading``). A step is
``envs.continuous.move`` (eqs. 17, 18) with two standard-normal draws from ``self.np_random``
and ``envs.continuous.classify`` of the step, the functions the Numba kernels call. Reward,
cost, ``terminated`` / ``truncated``, ``info["outcome"]`` and ``max_steps``: as in
``riskrl.gym.grid``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from riskrl.base.config import Experiment
from riskrl.envs.continuous import (
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    ContinuousModel,
    classify,
    free_angle,
    has_speed,
    move,
    move_angle,
    move_heading,
)
from riskrl.gym.build import experiment_from
from riskrl.gym.grid import CapInSpec, step_cap
from riskrl.gym.render import ContinuousCanvas
from riskrl.worlds import world_of

MARGIN_SIGMAS = 8.0
MAX_START_DRAWS = 10_000  # reset(options={"start": "random"}) by rejection


def action_range(names: tuple[str, ...]) -> str:
    """How an action error names the valid actions: ``0..3 (N, W, S, E)``, ``0..7 (headings
    0deg .. 315deg)``."""
    what = ", ".join(names) if len(names) <= 4 else f"headings {names[0]} .. {names[-1]}"
    return f"0..{len(names) - 1} ({what})"


def action_box(speed: bool) -> spaces.Box:
    """The action space of a free angle: Box(-pi, pi, (1,)), with a speed factor
    Box((-pi, 0), (pi, 1), (2,)) (angle, speed)."""
    if speed:
        return spaces.Box(np.array([-np.pi, 0.0]), np.array([np.pi, 1.0]), shape=(2,), dtype=np.float64)
    return spaces.Box(-np.pi, np.pi, shape=(1,), dtype=np.float64)


def observation_bounds(model: ContinuousModel) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the observation space: the box widened by a step and 8 sigma."""
    margin = np.max(model.step) + MARGIN_SIGMAS * model.noise_std
    return model.box[:2] - margin, model.box[2:] + margin


class ContinuousEnv(CapInSpec, gymnasium.Env):
    """A riskrl continuous world; see the module docstring.

    Built from ``experiment`` (a YAML file), ``config`` (a mapping) or keyword arguments
    (``box=``, ``obstacles=``, ``goals=``, ``start=``, ``step=``, ``noise_std=``, ``collision=``,
    ``step_cost=``, ``goal_reward=``). ``eta``: the penalty on failure added to the reward.
    ``reset(options={"start": (x1, x2)})`` starts at another safe point (``"random"``: uniform
    over the safe region from ``np_random``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        experiment: str | Path | Experiment | None = None,
        *,
        config: dict[str, Any] | None = None,
        eta: float = 0.0,
        max_steps: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ):
        self.experiment = experiment_from("continuous", experiment, config, **kwargs)
        self.world = world_of(self.experiment)
        self.model: ContinuousModel = self.world.model
        rw = self.experiment.rewards
        self.step_cost, self.goal_reward, self.eta = float(rw.step_cost), float(rw.goal_reward), float(eta)
        self.max_steps = step_cap(self.experiment, max_steps)
        self.low, self.high = observation_bounds(self.model)
        self.observation_space = spaces.Box(self.low, self.high, shape=(2,), dtype=np.float64)
        self.angles = free_angle(self.model)
        self.speed = has_speed(self.model)
        if self.angles:  # a speed factor only exists with a free angle
            self.action_space = action_box(self.speed)
        else:
            self.action_space = spaces.Discrete(len(self.world.action_names))  # K headings or N W S E
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: choose from {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self._canvas: ContinuousCanvas | None = None
        self.x = self.model.start.copy()
        self.t = 0
        self.outcome = "running"
        self.path = [self.x.copy()]

    def start_of(self, options: dict[str, Any] | None) -> np.ndarray | str | None:
        """The start ``reset(options=options)`` asks for: a safe point (2,), "random" or None (the
        world's start). ValueError for anything else, before any state change."""
        start = (options or {}).get("start")
        if start is None or (isinstance(start, str) and start == "random"):
            return start
        try:
            x = np.asarray(start, dtype=np.float64).reshape(2)
        except (TypeError, ValueError):
            x = np.full(2, np.nan)
        m = self.model
        if not np.all(np.isfinite(x)) or classify(m.box, m.obstacles, m.goals, False, *x, *x) != CELL_SAFE:
            raise ValueError(
                f"options['start'] = {start!r}: not a safe point of the world (inside the box, "
                "outside every obstacle and goal); give (x1, x2) or 'random'"
            )
        return x

    def random_start(self) -> np.ndarray:
        """(2,) a point uniform over the safe region, by rejection from the box (``np_random``)."""
        m = self.model
        for _ in range(MAX_START_DRAWS):
            x = self.np_random.uniform(m.box[:2], m.box[2:])
            if classify(m.box, m.obstacles, m.goals, False, *x, *x) == CELL_SAFE:
                return x
        raise ValueError(f"no safe point in {MAX_START_DRAWS} uniform draws from the box")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        start = self.start_of(options)  # first: a bad start changes nothing
        super().reset(seed=seed)
        if start is None:
            start = self.model.start.copy()
        elif isinstance(start, str):  # "random"
            start = self.random_start()
        self.x = start
        self.t = 0
        self.outcome = "running"
        self.path = [self.x.copy()]
        return self.x.copy(), {}

    def _action(self, action) -> int | float | tuple[float, float]:
        """The action as the step function takes it (an index, an angle, or (angle, speed));
        ValueError else."""
        if self.speed:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            if a.shape != (2,) or not np.isfinite(a).all():
                raise ValueError(
                    f"action {action!r}: must be a finite (heading angle in radians, speed factor "
                    "in [0, 1]), shape (2,)"
                )
            return float(a[0]), float(a[1])
        if self.angles:
            theta = np.asarray(action, dtype=np.float64).reshape(-1)
            if theta.shape != (1,) or not np.isfinite(theta[0]):
                raise ValueError(
                    f"action {action!r}: must be one finite heading angle in radians, shape (1,)"
                )
            return float(theta[0])
        a = int(action)
        if not 0 <= a < self.action_space.n:
            raise ValueError(f"action {action!r}: must be {action_range(self.world.action_names)}")
        return a

    def step(self, action):
        a = self._action(action)
        if self.outcome in ("goal", "fail"):  # stepping after the end: stay
            return self.x.copy(), 0.0, True, False, {"cost": 0.0, "outcome": self.outcome}
        m = self.model
        n1, n2 = self.np_random.standard_normal(2)
        x, y = self.x
        if self.speed:
            x2, y2 = move_heading(m.step, m.noise_std, x, y, a[0], a[1], n1, n2)
        elif self.angles:
            x2, y2 = move_angle(m.step, m.noise_std, x, y, a, n1, n2)
        else:
            x2, y2 = move(m.moves, m.noise_std, x, y, a, n1, n2)
        kind = classify(m.box, m.obstacles, m.goals, m.segment, x, y, x2, y2)
        self.x = np.array([x2, y2])
        if kind == CELL_UNSAFE:  # a safe or goal point lies inside the open box already
            self.x = np.clip(self.x, self.low, self.high)
        self.path.append(self.x.copy())
        self.t += 1
        terminated = bool(kind != CELL_SAFE)
        truncated = not terminated and self.max_steps > 0 and self.t >= self.max_steps
        reward = -self.step_cost
        if kind == CELL_GOAL:
            self.outcome = "goal"
            reward += self.goal_reward
        elif kind == CELL_UNSAFE:
            self.outcome = "fail"
            reward -= self.eta
        else:
            self.outcome = "truncated" if truncated else "running"
        info = {"cost": 1.0 if kind == CELL_UNSAFE else 0.0, "outcome": self.outcome}
        return self.x.copy(), float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            if self._canvas is None:
                self._canvas = ContinuousCanvas(self.model)
            return self._canvas.frame(np.array(self.path))
        return None

    def close(self):
        self._canvas = None
