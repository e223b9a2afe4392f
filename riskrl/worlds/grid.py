"""The grid world of Section II: a ``TabularWorld`` whose states are the cells of an ASCII map.

States are cells ``row * n_cols + col``; actions N, W, S, E with the slips of eq. 3
(``envs.grid``). Its kernels are the tabular ones compiled for its constants (4 actions, one
start, 3 successors); its tables name states by ``row, col``; its figures draw the map.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from riskrl.base.errors import BadInput
from riskrl.envs.grid import ACTIONS, N_SUCCESSORS, GridModel, GridShape, build_grid
from riskrl.worlds.foreign import column, where
from riskrl.worlds.tabular import (
    POLICY_CSV,
    TabularWorld,
    breakpoints_table,
    constrained_tables,
    optimal_table,
)

if TYPE_CHECKING:
    import pandas as pd


class GridWorld(TabularWorld):
    name = "grid"
    action_names = ACTIONS
    report_actions = ("W", "E")  # the two routes of the paper's grid (Fig. 2)
    state_word = "cell"

    def __init__(self, exp):
        super().__init__(exp)
        rows = exp.env.rows
        self.shape = GridShape(len(rows), len(rows[0]))

    def build_model(self) -> GridModel:
        return build_grid(self.exp.env)[0]

    def model_bytes(self) -> int:
        """next_state, cdf and prob (S, A, 3) and kind (S,), 8 bytes an entry."""
        n_states = self.shape.n_rows * self.shape.n_cols
        return n_states * (len(ACTIONS) * N_SUCCESSORS * 3 + 1) * 8

    @property
    def n_states(self) -> int:
        return self.shape.n_rows * self.shape.n_cols

    @property
    def state_shape(self) -> tuple[int, ...]:
        return (self.shape.n_rows, self.shape.n_cols)

    def state_columns(self, states: np.ndarray) -> dict[str, np.ndarray]:
        return {"row": states // self.shape.n_cols, "col": states % self.shape.n_cols}

    def state_text(self, state: int) -> str:
        return f"cell ({state // self.shape.n_cols}, {state % self.shape.n_cols})"

    def states_of(self, frame: pd.DataFrame, what: str) -> np.ndarray:
        n_rows, n_cols = self.shape
        rows = column(frame, "row", what, integer=True)
        cols = column(frame, "col", what, integer=True)
        outside = (rows < 0) | (rows >= n_rows) | (cols < 0) | (cols >= n_cols)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise BadInput(
                f"{what}: {where(frame, i)}: cell ({rows[i]}, {cols[i]}) is outside the {n_rows}x{n_cols} map"
            )
        return rows * n_cols + cols


__all__ = [
    "POLICY_CSV",
    "GridWorld",
    "breakpoints_table",
    "constrained_tables",
    "optimal_table",
]
