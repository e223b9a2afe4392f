"""The racetrack (``env.type: racetrack``): a ``TabularWorld`` on ``envs.racetrack``'s model.

States are (row, col, v_row, v_col) on the track plus CRASH and FINISH; 9 actions (the
accelerations, named "<ar><ac>", e.g. "+1-1"); episodes start at velocity 0 on an ``S`` cell
drawn uniformly, so "from I" is the mean over the start cells. Policy tables name states by index
with their position and velocity; the figures draw the track.
"""

from __future__ import annotations

import functools

import numpy as np

from riskrl.envs.finite import FiniteModel
from riskrl.envs.racetrack import ACTION_NAMES, RacetrackStates, build_racetrack, racetrack_model_bytes
from riskrl.worlds.tabular import TabularWorld


class RacetrackWorld(TabularWorld):
    name = "racetrack"
    action_names = ACTION_NAMES

    @functools.cached_property
    def _built(self) -> tuple[FiniteModel, RacetrackStates]:
        env = self.exp.env
        return build_racetrack(env.track, env.max_speed, env.slip)

    def build_model(self) -> FiniteModel:
        return self._built[0]

    @property
    def states(self) -> RacetrackStates:
        """What each state index means (position, velocity; crash, finish)."""
        return self._built[1]

    def model_bytes(self) -> int:
        return racetrack_model_bytes(self.exp.env.track, self.exp.env.max_speed)

    @functools.cached_property
    def _names(self) -> np.ndarray:
        return np.asarray(self.states.state_names(), dtype=object)

    def state_columns(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """state (index), then row, col, v_row, v_col (safe states only: the tables list those)."""
        states = np.asarray(states, dtype=np.int64)
        st = self.states
        return {"state": states, "row": st.row[states], "col": st.col[states],
                "v_row": st.v_row[states], "v_col": st.v_col[states]}  # fmt: skip

    def state_label(self, state: int) -> str:
        return str(self._names[state])

    def state_text(self, state: int) -> str:
        return f"state {state} ({self._names[state]})"
