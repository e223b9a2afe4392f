"""Figure layout shared by the report's figures: panels per eta (or Delta), wrapped titles, path labels."""

from __future__ import annotations

import textwrap
from collections.abc import Callable

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT
from riskrl.report import figures as F
from riskrl.report.data import (
    N_TRAJECTORIES,
    NoiseFreePath,
    RunData,
    Trajectories,
    distinct_paths,
    trajectory_split,
)

DPI = 150
PANEL = (5.4, 5.6)  # inches per eta panel of the map figures
CURVE_PANEL = (5.6, 4.2)
PATH_STYLES = ("-", "--", ":", "-.")


def panels(n: int, size: tuple[float, float]) -> tuple[Figure, list]:
    fig = F.agg_figure((size[0] * n, size[1]), "constrained")
    return fig, list(fig.subplots(1, n, squeeze=False)[0])


def suptitle(fig: Figure, text: str, fontsize: float = 10) -> None:
    """Figure title, wrapped to the figure's width (about 12 characters per inch at 10 pt)."""
    width = int(fig.get_figwidth() * 12 * 10 / fontsize)
    fig.suptitle(textwrap.fill(text, width), fontsize=fontsize)


def seeds_text(data: RunData) -> str:
    return F.seeds_text(data.n_seeds)


def path_label(group: str, n: int, n_seeds: int, outcome: int, steps: int) -> str:
    """``η = 15: 3/3 seeds (goal in 9 steps)``; ``group``: the group's label."""
    n_steps = f"{steps} step{'s' if steps != 1 else ''}"
    end = {
        OUTCOME_GOAL: f"goal in {n_steps}",
        OUTCOME_FAIL: f"unsafe after {n_steps}",
        OUTCOME_TIMEOUT: "no end within the cap",
    }
    return f"{group}: {n}/{F.seeds_text(n_seeds)} ({end[outcome]})"


def path_entries(data: RunData, e: int, eta: float, found: list[NoiseFreePath]) -> list[tuple]:
    """(label, cells, outcome, colour, style) of each distinct path of group number ``e``."""
    return [
        (
            path_label(data.label(eta), len(p.seeds), data.n_seeds, p.outcome, len(p.cells) - 1),
            p.cells,
            p.outcome,
            F.eta_color(e),
            PATH_STYLES[k % len(PATH_STYLES)],
        )
        for k, p in enumerate(found)
    ]


def paths_figure(
    data: RunData,
    noise_free: Callable[[int], tuple[np.ndarray, int]],
    draw: Callable[[list[tuple], Axes], None],
    how: str = "",
) -> Figure:
    """The noise-free path of every run's greedy policy (``noise_free(r)``: points, outcome),
    equal ones grouped, drawn on the world's map by ``draw(paths, ax)``."""
    runs = data.need("runs")
    paths = []
    for e, eta in enumerate(data.groups):
        rows = range(*data.rows(e).indices(runs.n))
        found = distinct_paths([noise_free(r) for r in rows], runs.seeds)
        paths += path_entries(data, e, eta, found)
    fig, (ax,) = panels(1, (6.0, 6.2))
    draw(paths, ax)
    ax.set_title(
        f"{data.exp.name}: noise-free path of each greedy policy from I\n"
        f"({how}{seeds_text(data)} per {data.symbol}, equal paths grouped)",
        fontsize=10,
    )
    return fig


def trajectories_figure(
    data: RunData,
    sample: Callable[[int, int], Trajectories],
    draw: Callable[[Trajectories, Axes], None],
    note: str = "",
) -> Figure:
    """``N_TRAJECTORIES`` noisy episodes per eta (``sample(eta_index, n)``) split over the seeds,
    one panel per eta drawn by ``draw(trajectories, ax)``."""
    fig, axes = panels(len(data.groups), PANEL)
    split = trajectory_split(N_TRAJECTORIES, data.n_seeds)
    each = f"{split[0]} from each seed" if split.min() == split.max() else "split evenly over seeds"
    for e, (ax, eta) in enumerate(zip(axes, data.groups, strict=True)):
        draw(sample(e, N_TRAJECTORIES), ax)
        ax.set_title(data.label(eta), fontsize=11)
    suptitle(
        fig,
        f"{data.exp.name}: {N_TRAJECTORIES} noisy episodes per {data.symbol} of the greedy policies of "
        f"{seeds_text(data)} ({each}){note}",
        fontsize=10,
    )
    return fig
