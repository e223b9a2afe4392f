"""The heading field of a free-heading run (``env.actions: {type: continuous}``, the
actor-critic): the mean heading mu(s) of each seed's final weights on a lattice, averaged over
the seeds as angles (the circular mean: the direction of the mean unit vector, its length the
seeds' agreement, 1 when all point the same way), one panel per eta.

mu(s) is row ``ACTOR`` of a run's weights (2, F) dotted with the tile features at s:
``features.greedy_lattice``'s per-row values (its argmax is meaningless here and unused).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from riskrl.algorithms.actor_critic import ACTOR
from riskrl.algorithms.features import greedy_lattice
from riskrl.envs.continuous import CELL_SAFE, classify_many
from riskrl.report import maps as M
from riskrl.report.data import RunData
from riskrl.report.panels import PANEL, panels, seeds_text, suptitle

FIELD_LATTICE = 0.01  # spacing of the heading field's colour lattice
ARROWS = 14  # about this many arrows across the box
CMAP = "twilight_shifted"  # cyclic: -pi and pi are the same colour


def heading_field(
    data: RunData, weights: np.ndarray, spacing: float = FIELD_LATTICE
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The seeds' circular-mean heading on a lattice of the box: xs (nx,), ys (ny,), angle
    (ny, nx) in [-pi, pi) (NaN at terminal points), agreement (ny, nx) in [0, 1] (the mean unit
    vector's length). weights: (N, 2, F), the seeds of one eta (diverged ones included, as the
    P_fail columns are)."""
    m, spec = data.world.model, data.world.spec
    x0, y0, x1, y1 = m.box
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    c = np.zeros((ys.size, xs.size))
    s = np.zeros((ys.size, xs.size))
    for w in weights:
        _, values = greedy_lattice(spec, w, xs, ys)
        mu = values[..., ACTOR]
        c += np.cos(mu)
        s += np.sin(mu)
    n = max(len(weights), 1)
    angle, agreement = np.arctan2(s, c), np.hypot(c, s) / n
    gx, gy = (np.ascontiguousarray(a.ravel()) for a in np.meshgrid(xs, ys))
    safe = (classify_many(m.box, m.obstacles, m.goals, False, gx, gy, gx, gy) == CELL_SAFE).reshape(
        angle.shape
    )
    return xs, ys, np.where(safe, angle, np.nan), np.where(safe, agreement, 0.0)


def plot_mean_heading_field(
    world: Mapping[str, object],
    xs: np.ndarray,
    ys: np.ndarray,
    angle: np.ndarray,
    agreement: np.ndarray,
    ax: Axes | None = None,
) -> Axes:
    """The world's map under the heading field: each lattice cell coloured by its heading on a
    cyclic colour map (paler where the seeds agree less), arrows of the heading on a coarser
    sub-lattice, a colour bar of the angle."""
    ax = M.plot_continuous_world(**world, ax=ax)
    cmap, norm = colormaps[CMAP], Normalize(-np.pi, np.pi)
    rgba = cmap(norm(np.nan_to_num(angle)))
    ok = np.isfinite(angle)
    rgba[..., 3] = np.where(ok, 0.2 + 0.6 * agreement, 0.0)
    dx = xs[1] - xs[0] if len(xs) > 1 else 0.01
    dy = ys[1] - ys[0] if len(ys) > 1 else 0.01
    extent = (xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2)
    ax.imshow(rgba, extent=extent, origin="lower", interpolation="nearest", zorder=2)
    step = max(1, len(xs) // ARROWS)
    sub = (slice(step // 2, None, step), slice(step // 2, None, step))
    X, Y = np.meshgrid(xs, ys)
    A, keep = angle[sub], ok[sub]
    ax.quiver(
        X[sub][keep], Y[sub][keep], np.cos(A[keep]), np.sin(A[keep]),
        color="k", pivot="middle", scale=30, width=0.004, zorder=3,
    )  # fmt: skip
    bar = ax.figure.colorbar(
        ScalarMappable(norm, cmap), ax=ax, orientation="horizontal", fraction=0.046, pad=0.08,
    )  # fmt: skip
    ticks = [-np.pi, -np.pi / 2, 0, np.pi / 2, np.pi]
    bar.set_ticks(ticks, labels=["-pi (W)", "-pi/2 (S)", "0 (E)", "pi/2 (N)", "pi (W)"])
    bar.set_label("mean heading; paler = the seeds agree less", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    return ax


def fig_heading_field(data: RunData, world: Mapping[str, object]) -> Figure:
    params = data.need("params")
    fig, axes = panels(len(data.groups), PANEL)
    for e, (ax, eta) in enumerate(zip(axes, data.groups, strict=True)):
        xs, ys, angle, agreement = heading_field(data, params[data.rows(e)])
        plot_mean_heading_field(world, xs, ys, angle, agreement, ax)
        n_bad = int(data.diverged[data.rows(e)].sum()) if data.diverged is not None else 0
        bad = f" ({n_bad} diverged in training)" if n_bad else ""
        ax.set_title(f"{data.label(eta)}: circular mean of {seeds_text(data)}{bad}", fontsize=10)
    suptitle(
        fig,
        f"{data.exp.name}: mean heading mu(s) of each seed's final weights on a {len(xs)} x {len(ys)} "
        "lattice, averaged over seeds as angles",
        fontsize=11,
    )
    return fig


__all__ = ["fig_heading_field", "heading_field", "plot_mean_heading_field"]
