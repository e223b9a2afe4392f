"""The grid world of Section II as a Gymnasium env (like ``toy_text/frozen_lake.py``).

Observation ``Discrete(n_states)``: the cell ``row * n_cols + col`` (``info["row"]``,
``info["col"]``); actions ``Discrete(4)``: N, W, S, E. A step is ``envs.grid.grid_step`` of the
world's model arrays with one uniform from ``self.np_random`` -- the function the Numba kernels
call, so the env and ``riskrl``'s learners share one implementation of the dynamics.

Reward: the travel reward, -lambda per step and +R^G on entering the goal; with ``eta`` also
-eta on entering an unsafe cell (the Lagrangian reward of eq. 10). ``info["cost"]`` is 1.0 on the
step that enters an unsafe cell, else 0.0 (Safety-Gymnasium's convention). ``terminated`` on
entering a goal or an unsafe cell; ``truncated`` after ``max_steps`` steps (default
``risk.max_steps``, the cap under which ``riskrl`` estimates P_fail; ``max_steps=0``: no cap),
never counted as a failure. ``info["outcome"]``: ``goal``, ``fail``, ``running`` or
``truncated``. ``env.spec.max_episode_steps`` is that cap (``CapInSpec``). Change it with
``gymnasium.make(id, max_steps=N)``: ``gymnasium.make(id, max_episode_steps=N)`` only wraps
Gymnasium's ``TimeLimit`` around the env, which Gymnasium 1.x does not tell the env about (its
``make`` sets the env's ``spec.max_episode_steps`` to None): episodes still end at ``max_steps``
if that is smaller, and a step the ``TimeLimit`` truncates says ``"running"``.

The exact model: ``P[s][a]`` is a list of ``(prob, next_state, reward, terminated)`` as in
FrozenLake (one entry per slip outcome; a move clamped at the map edge can list a cell twice;
terminal cells loop on themselves with reward 0), and ``model`` holds the arrays
(``riskrl.envs.grid.GridModel``); ``transition_matrix()`` is the dense (S, A, S) form.
"""

from __future__ import annotations

import copy
import functools
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from riskrl.base.config import Experiment
from riskrl.envs.grid import (
    ACTIONS,
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    N_ACTIONS,
    GridModel,
    grid_step,
    transition_matrix,
)
from riskrl.exact.grid import terminal_rewards
from riskrl.gym.build import experiment_from
from riskrl.gym.render import GridCanvas, grid_ansi
from riskrl.worlds import world_of

OUTCOMES = ("running", "goal", "fail", "truncated")


def step_cap(exp: Experiment, max_steps: int | None, max_episode_steps: int | None = None) -> int:
    """The env's step cap: ``max_steps``, else ``max_episode_steps``, else ``risk.max_steps``; 0
    for none.

    max_episode_steps: Gymnasium's name, which ``gymnasium.make_vec`` passes to a vector env
    (``-1``: no time limit beyond the env's own, as for ``gymnasium.make``). Both given and
    different: ValueError, rather than one silently overriding the other.
    """
    if max_episode_steps is not None and max_episode_steps != -1:
        if (
            isinstance(max_episode_steps, bool)
            or int(max_episode_steps) != max_episode_steps
            or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be an integer >= 1 (or -1), got {max_episode_steps!r}")
        if max_steps is not None and int(max_steps) != int(max_episode_steps):
            raise ValueError(
                f"max_steps={max_steps} and max_episode_steps={max_episode_steps} contradict each "
                "other: give one of them (both name the step cap)"
            )
        max_steps = int(max_episode_steps)
    cap = exp.risk.max_steps if max_steps is None else int(max_steps)
    if cap < 0:
        raise ValueError(f"max_steps must be >= 0 (0: no cap), got {max_steps}")
    return cap


class CapInSpec:
    """Mixin of riskrl's envs: the spec they keep says their own step cap.

    The envs cap episodes themselves (``max_steps``: ``truncated`` and ``info["outcome"] ==
    "truncated"``). ``gymnasium.make`` / ``make_vec`` hand an env a spec whose
    ``max_episode_steps`` is None or the registered one, never the env's cap (Gymnasium 1.x
    does not tell an env the ``TimeLimit`` it wraps around it), so the setter puts the cap in:
    ``env.spec.max_episode_steps`` is what ends episodes (None: no cap), and Gymnasium's tools
    that read it (``TimeAwareObservation``; ``gymnasium.make(env.spec)``) see the real limit.
    """

    max_steps: int
    _spec: EnvSpec | None = None

    @property
    def spec(self) -> EnvSpec | None:
        return self._spec

    @spec.setter
    def spec(self, spec: EnvSpec | None) -> None:
        if spec is not None:
            spec = copy.copy(spec)
            spec.max_episode_steps = self.max_steps if self.max_steps > 0 else None
        self._spec = spec


def transition_lists(model: GridModel, rewards: np.ndarray) -> dict[int, dict[int, list[tuple]]]:
    """FrozenLake's ``P[s][a] = [(prob, next_state, reward, terminated), ...]``.

    rewards: (S,) the reward for entering each cell (``exact.grid.terminal_rewards``).
    """
    P: dict[int, dict[int, list[tuple]]] = {}
    n_actions = model.next_state.shape[1]
    for s in range(model.kind.size):
        if model.kind[s] != CELL_SAFE:
            P[s] = {a: [(1.0, s, 0.0, True)] for a in range(n_actions)}
            continue
        P[s] = {
            a: [
                (float(p), int(s2), float(rewards[s2]), bool(model.kind[s2] != CELL_SAFE))
                for p, s2 in zip(model.prob[s, a], model.next_state[s, a], strict=True)
            ]
            for a in range(n_actions)
        }
    return P


def step_result(env) -> tuple:
    """The 5-tuple of a tabular env's step that has just moved ``env.s`` (``env.t`` counted):
    terminated on a terminal state, truncated at ``env.max_steps`` (0: never), ``env.outcome``
    set, ``info["cost"]`` 1.0 on entering an unsafe state, the reward of the state entered."""
    kind = env.model.kind[env.s]
    terminated = bool(kind != CELL_SAFE)
    truncated = not terminated and env.max_steps > 0 and env.t >= env.max_steps
    if kind == CELL_GOAL:
        env.outcome = "goal"
    elif kind == CELL_UNSAFE:
        env.outcome = "fail"
    else:
        env.outcome = "truncated" if truncated else "running"
    info = {**env._info(), "cost": 1.0 if kind == CELL_UNSAFE else 0.0, "outcome": env.outcome}
    return env.s, float(env.rewards[env.s]), terminated, truncated, info


class GridEnv(CapInSpec, gymnasium.Env):
    """A riskrl grid world; see the module docstring.

    Built from ``experiment`` (a YAML file), ``config`` (a mapping) or keyword arguments
    (``layout=``, ``success_prob=``, ``start=``, ``step_cost=``, ``goal_reward=``; they also
    override a file or mapping). ``eta``: the penalty on failure added to the reward (default 0).
    ``reset(options={"start": (row, col)})`` starts elsewhere (a state index also works;
    ``"random"``: uniform over ``safe_states`` from ``np_random``).
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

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
        self.experiment = experiment_from("grid", experiment, config, **kwargs)
        self.world = world_of(self.experiment)
        self.model: GridModel = self.world.model
        self.shape = self.world.shape
        rw = self.experiment.rewards
        self.step_cost, self.goal_reward, self.eta = float(rw.step_cost), float(rw.goal_reward), float(eta)
        self.max_steps = step_cap(self.experiment, max_steps)
        self.n_states = int(self.model.kind.size)
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.rewards = terminal_rewards(self.model, self.step_cost, self.goal_reward, self.eta)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: choose from {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self._canvas: GridCanvas | None = None
        self.s = int(self.model.start)
        self.t = 0
        self.outcome = "running"
        self.last_action: int | None = None

    @functools.cached_property
    def P(self) -> dict[int, dict[int, list[tuple]]]:  # noqa: N802 (FrozenLake's name)
        """FrozenLake-style ``P[s][a]`` = [(prob, next state, reward, terminated)], built on first
        use: a Python loop over every (s, a, successor), 0.4 s on a 128 x 128 map."""
        return transition_lists(self.model, self.rewards)

    def transition_matrix(self) -> np.ndarray:
        """Dense P[s, a, s'] of the model (``envs.grid.transition_matrix``)."""
        return transition_matrix(self.model)

    def _info(self) -> dict[str, Any]:
        row, col = divmod(self.s, self.shape.n_cols)
        return {"row": row, "col": col}

    @property
    def safe_states(self) -> np.ndarray:
        """(n,) the states an episode may start in (``reset(options={"start": s})``), ascending."""
        return np.flatnonzero(self.model.kind == CELL_SAFE)

    def start_of(self, options: dict[str, Any] | None) -> int | str | None:
        """The start ``reset(options=options)`` asks for: a safe state, "random" or None (the
        map's S). ValueError for anything else, raised before ``reset`` changes any state."""
        start = (options or {}).get("start")
        if start is None or (isinstance(start, str) and start == "random"):
            return start
        try:
            if np.ndim(start) == 0 and not isinstance(start, str):
                s = int(start)
            elif np.shape(start) == (2,):
                row, col = (int(v) for v in start)
                s = row * self.shape.n_cols + col if 0 <= col < self.shape.n_cols else -1
            else:
                s = -1
        except (TypeError, ValueError):
            s = -1
        if not (0 <= s < self.n_states) or self.model.kind[s] != CELL_SAFE:
            raise ValueError(
                f"options['start'] = {start!r}: not a safe cell of the map; give a state of "
                f"env.safe_states ({self.safe_states.size} of them), its (row, col), or 'random'"
            )
        return s

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        start = self.start_of(options)  # first: a bad start changes nothing
        super().reset(seed=seed)
        if start is None:
            start = int(self.model.start)
        elif start == "random":  # uniform over the safe cells
            safe = self.safe_states
            start = int(safe[self.np_random.integers(safe.size)])
        self.s = start
        self.t = 0
        self.outcome = "running"
        self.last_action = None
        return self.s, self._info()

    def step(self, action):
        a = int(action)
        if not 0 <= a < N_ACTIONS:
            raise ValueError(f"action {action!r}: must be 0..3 (N, W, S, E)")
        self.last_action = a
        if self.model.kind[self.s] != CELL_SAFE:  # stepping after the end: stay (as P says)
            return self.s, 0.0, True, False, {**self._info(), "cost": 0.0, "outcome": self.outcome}
        model = self.model
        self.s = int(grid_step(model.next_state, model.cdf, self.s, a, self.np_random.random()))
        self.t += 1
        return step_result(self)

    def render(self):
        if self.render_mode == "ansi":
            last = ACTIONS[self.last_action] if self.last_action is not None else None
            return grid_ansi(self.model, self.shape, self.s, last)
        if self.render_mode == "rgb_array":
            if self._canvas is None:
                self._canvas = GridCanvas(self.model, self.shape)
            return self._canvas.frame(*divmod(self.s, self.shape.n_cols))
        return None

    def close(self):
        self._canvas = None
