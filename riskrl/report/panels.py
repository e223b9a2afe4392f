"""Figure layout shared by the report's figures: panels per eta, wrapped titles, path labels."""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.figure import Figure

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT
from riskrl.report import figures as F
from riskrl.report.data import NoiseFreePath, RunData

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


def eta_frame(df, eta):
    return df[np.isclose(df["eta"].to_numpy(float), eta)]


def path_label(eta: float, n: int, n_seeds: int, outcome: int, steps: int) -> str:
    n_steps = f"{steps} step{'s' if steps != 1 else ''}"
    end = {
        OUTCOME_GOAL: f"goal in {n_steps}",
        OUTCOME_FAIL: f"unsafe after {n_steps}",
        OUTCOME_TIMEOUT: "no end within the cap",
    }
    return f"{F.eta_label(eta)}: {n}/{F.seeds_text(n_seeds)} ({end[outcome]})"


def path_entries(data: RunData, e: int, eta: float, found: list[NoiseFreePath]) -> list[tuple]:
    """(label, cells, outcome, colour, style) of each distinct path of eta number ``e``."""
    return [
        (
            path_label(eta, len(p.seeds), data.n_seeds, p.outcome, len(p.cells) - 1),
            p.cells,
            p.outcome,
            F.ETA_COLORS[e % len(F.ETA_COLORS)],
            PATH_STYLES[k % len(PATH_STYLES)],
        )
        for k, p in enumerate(found)
    ]
