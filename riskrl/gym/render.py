"""Frames of the envs: the report's map drawing (``riskrl.report.maps``) on an Agg canvas, with
the agent on top. The figure is drawn once; each frame only moves the agent's artists."""

from __future__ import annotations

import numpy as np

from riskrl.envs.continuous import ContinuousModel
from riskrl.envs.grid import CELL_GOAL, CELL_SAFE, CELL_UNSAFE, GridModel, GridShape

AGENT_COLOR = "#1f3fbf"
FIGSIZE = (4.0, 4.0)
DPI = 80
ANSI_CHARS = {CELL_SAFE: ".", CELL_UNSAFE: "#", CELL_GOAL: "G"}


class GridCanvas:
    """rgb_array frames of a grid world: cell (row, col) of the agent as a dot."""

    def __init__(self, model: GridModel, shape: GridShape):
        # Imported here: matplotlib costs ~0.3 s, and only an env that renders needs it.
        from riskrl.report.figures import agg_figure
        from riskrl.report.maps import plot_grid_map

        self.fig = agg_figure(FIGSIZE, "constrained")
        ax = self.fig.add_subplot()
        kind = model.kind.reshape(shape.n_rows, shape.n_cols)
        plot_grid_map(kind, divmod(int(model.start), shape.n_cols), ax, corner_label=True)
        (self.agent,) = ax.plot([], [], "o", color=AGENT_COLOR, markersize=14, zorder=8)

    def frame(self, row: int, col: int) -> np.ndarray:
        self.agent.set_data([col + 0.5], [row + 0.5])
        return _pixels(self.fig)


class ContinuousCanvas:
    """rgb_array frames of the continuous world: the agent and its path this episode."""

    def __init__(self, model: ContinuousModel):
        from riskrl.report.figures import agg_figure  # see GridCanvas
        from riskrl.report.maps import plot_continuous_world

        self.fig = agg_figure(FIGSIZE, "constrained")
        ax = self.fig.add_subplot()
        plot_continuous_world(model.box, model.obstacles, model.goals, model.start, ax)
        (self.path,) = ax.plot([], [], "-", color=AGENT_COLOR, linewidth=1.2, zorder=7)
        (self.agent,) = ax.plot([], [], "o", color=AGENT_COLOR, markersize=8, zorder=8)

    def frame(self, path: np.ndarray) -> np.ndarray:
        """path: (T, 2) the points visited this episode, the agent at the last one."""
        self.path.set_data(path[:, 0], path[:, 1])
        self.agent.set_data(path[-1:, 0], path[-1:, 1])
        return _pixels(self.fig)


def _pixels(fig) -> np.ndarray:
    fig.set_dpi(DPI)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def grid_ansi(model: GridModel, shape: GridShape, state: int, last_action: str | None) -> str:
    """The map as text, the agent's cell as ``@``, the last action on the first line."""
    chars = [ANSI_CHARS[int(k)] for k in model.kind]
    if chars[int(model.start)] == ".":
        chars[int(model.start)] = "S"
    chars[int(state)] = "@"
    rows = ["".join(chars[r * shape.n_cols : (r + 1) * shape.n_cols]) for r in range(shape.n_rows)]
    head = f"  ({last_action})\n" if last_action is not None else ""
    return head + "\n".join(rows) + "\n"
