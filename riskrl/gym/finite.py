"""Any finite model (``env.type: finite`` or ``racetrack``) as a Gymnasium env.

Observation ``Discrete(S)``: the state index (``info`` adds the world's state columns: a
racetrack's ``row``, ``col``, ``v_row``, ``v_col``, a finite model's ``state_name`` where it has
names); actions ``Discrete(A)``. A step is ``envs.finite.model_step`` of the world's model arrays
with one uniform from ``self.np_random`` -- the successor rule the Numba kernels compile -- and
``reset`` draws the start from the start distribution with one uniform (``envs.finite.start_from``).

Reward, cost and outcomes as in ``riskrl.gym.grid``: -lambda per step, +R^G on entering a goal,
-eta (keyword, default 0) on entering an unsafe state; ``info["cost"]`` 1.0 on that step;
``terminated`` on entering a terminal state; ``truncated`` after ``max_steps`` (default
``risk.max_steps``; 0: no cap). ``P[s][a]`` lists ``(prob, next_state, reward, terminated)``.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from riskrl.base.config import Experiment, load_raw
from riskrl.envs.finite import model_step, start_from
from riskrl.envs.grid import CELL_SAFE
from riskrl.exact.grid import terminal_rewards
from riskrl.gym.build import experiment_from
from riskrl.gym.grid import CapInSpec, step_cap, step_result, transition_lists
from riskrl.worlds import world_of

KINDS = ("finite", "racetrack")


def _kind(experiment: Any, config: dict[str, Any] | None, kwargs: dict[str, Any]) -> str:
    """The env.type of what the env is built from (finite unless it says racetrack)."""
    if isinstance(experiment, Experiment):
        return experiment.env.type
    if experiment is not None:
        env = load_raw(Path(experiment)).get("env")
    elif config is not None:
        env = config.get("env", config)
    else:
        env = {"type": "racetrack"} if "track" in kwargs else {}
    kind = env.get("type", "finite") if isinstance(env, dict) else "finite"
    return kind if kind in KINDS else "finite"


class FiniteEnv(CapInSpec, gymnasium.Env):
    """A riskrl finite model or racetrack; see the module docstring.

    Built from ``experiment`` (a YAML file), ``config`` (a mapping) or keyword arguments (a finite
    model's ``model=`` / ``arrays=``, a racetrack's ``track=``, ``max_speed=``, ``slip=``;
    ``step_cost=``, ``goal_reward=``). ``reset(options={"start": s})`` starts in safe state s
    (``"random"``: uniform over ``safe_states`` from ``np_random``).
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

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
        kind = _kind(experiment, config, kwargs)
        self.experiment = experiment_from(kind, experiment, config, **kwargs)
        self.world = world_of(self.experiment)
        self.model = self.world.model
        rw = self.experiment.rewards
        self.step_cost, self.goal_reward, self.eta = float(rw.step_cost), float(rw.goal_reward), float(eta)
        self.max_steps = step_cap(self.experiment, max_steps)
        self.n_states, self.n_actions = (int(n) for n in self.model.next_state.shape[:2])
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(self.n_actions)
        self.action_names = self.world.action_names
        self.rewards = terminal_rewards(self.model, self.step_cost, self.goal_reward, self.eta)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: choose from {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.s = int(self.model.start)
        self.t = 0
        self.outcome = "running"

    @functools.cached_property
    def P(self) -> dict[int, dict[int, list[tuple]]]:  # noqa: N802 (FrozenLake's name)
        """FrozenLake-style ``P[s][a]`` = [(prob, next state, reward, terminated)]."""
        return transition_lists(self.model, self.rewards)

    @property
    def safe_states(self) -> np.ndarray:
        """The states an episode may start in (``reset(options={"start": s})``)."""
        return np.flatnonzero(self.model.kind == CELL_SAFE)

    def _info(self) -> dict[str, Any]:
        safe = self.model.kind[self.s] == CELL_SAFE
        cols = self.world.state_columns(np.array([self.s])) if safe else {}
        info = {k: v[0].item() if hasattr(v[0], "item") else v[0] for k, v in cols.items()}
        return info | {"state": self.s}

    def start_of(self, options: dict[str, Any] | None) -> int | str | None:
        """The start ``reset(options=options)`` asks for: a safe state, "random" or None (drawn
        from the start distribution). ValueError for anything else, before any state change."""
        start = (options or {}).get("start")
        if start is None or (isinstance(start, str) and start == "random"):
            return start
        try:
            s = int(start) if np.ndim(start) == 0 and not isinstance(start, str) else -1
        except (TypeError, ValueError):
            s = -1
        if not (0 <= s < self.n_states) or self.model.kind[s] != CELL_SAFE:
            raise ValueError(
                f"options['start'] = {start!r}: not a safe state; give one of env.safe_states "
                f"({self.safe_states.size} of them) or 'random'"
            )
        return s

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        start = self.start_of(options)  # first: a bad start changes nothing
        super().reset(seed=seed)
        m = self.model
        if start is None:
            u = self.np_random.random() if m.start_states.size > 1 else 0.0
            start = start_from(m, m.start_states, m.start_cdf, u)
        elif start == "random":  # uniform over the safe states
            safe = self.safe_states
            start = int(safe[self.np_random.integers(safe.size)])
        self.s = int(start)
        self.t = 0
        self.outcome = "running"
        return self.s, self._info()

    def step(self, action):
        a = int(action)
        if not 0 <= a < self.n_actions:
            raise ValueError(f"action {action!r}: must be 0..{self.n_actions - 1}")
        if self.model.kind[self.s] != CELL_SAFE:  # stepping after the end: stay (as P says)
            return self.s, 0.0, True, False, {**self._info(), "cost": 0.0, "outcome": self.outcome}
        m = self.model
        self.s = model_step(m, m.next_state, m.cdf, self.s, a, self.np_random.random())
        self.t += 1
        return step_result(self)

    def render(self):
        if self.render_mode == "ansi":
            return f"t={self.t} state {self.world.state_label(self.s)} ({self.outcome})\n"
        return None
