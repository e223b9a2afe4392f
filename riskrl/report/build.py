"""Run directory -> every figure and the summary tables.

``build_report(run)`` writes ``figures/<name>.<fmt>`` and ``summary.md`` / ``summary.csv`` into
the run directory (or ``out``). A figure whose inputs are missing (no ``risk.csv`` yet) is
skipped, and the report says in one line per missing phase what is missing and which command
makes it.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from riskrl.algorithms.common import FAIL, GOAL, OUTCOMES, TIMEOUT
from riskrl.envs.grid import ACTIONS
from riskrl.report import figures as F
from riskrl.report.data import (
    N_TRAJECTORIES,
    Missing,
    MissingInput,
    NoiseFreePath,
    RunData,
    distinct_paths,
    exact_grid,
    grid_map,
    load_run,
    noise_free_path_grid,
    policy_agreement,
    sample_trajectories_grid,
    seed_band,
    trajectory_split,
)
from riskrl.report.tables import write_tables

FORMATS = ("png", "svg", "pdf")
DPI = 150
PANEL = (5.4, 5.6)  # inches per eta panel of the map figures
CURVE_PANEL = (5.6, 4.2)
OUTCOME_NAMES = {"goal": GOAL, "fail": FAIL, "timeout": TIMEOUT}
PATH_STYLES = ("-", "--", ":", "-.")


@dataclass
class Report:
    run: Path
    out: Path
    written: list[Path] = field(default_factory=list)
    skipped: dict[str, Missing] = field(default_factory=dict)  # figure -> what it lacks
    errors: dict[str, str] = field(default_factory=dict)  # figure -> error (a bug: report it)

    def missing_lines(self) -> list[str]:
        """One line per command that would make the missing inputs."""
        by_cmd: dict[str, tuple[list[str], list[str]]] = {}
        for fig, m in self.skipped.items():
            what, figs = by_cmd.setdefault(m.command, ([], []))
            if m.what not in what:
                what.append(m.what)
            figs.append(fig)
        return [
            f"{self.run}: no {', '.join(what)}; skipped {', '.join(figs)}; "
            + (f"make it with `{cmd}`" if cmd.startswith("riskrl ") else f"needs {cmd}")
            for cmd, (what, figs) in by_cmd.items()
        ]


def _panels(n: int, size: tuple[float, float]) -> tuple[Figure, list]:
    fig = F.agg_figure((size[0] * n, size[1]), "constrained")
    return fig, list(fig.subplots(1, n, squeeze=False)[0])


def _suptitle(fig: Figure, text: str, fontsize: float = 10) -> None:
    """Figure title, wrapped to the figure's width (about 12 characters per inch at 10 pt)."""
    width = int(fig.get_figwidth() * 12 * 10 / fontsize)
    fig.suptitle(textwrap.fill(text, width), fontsize=fontsize)


def _seeds_text(data: RunData) -> str:
    return F.seeds_text(data.n_seeds)


def _eta_frame(df, eta):
    return df[np.isclose(df["eta"].to_numpy(float), eta)]


# --------------------------------------------------------------------------------------------
# Figures shared by both worlds


def _diverged_runs(df) -> set[tuple[float, int]]:
    """(eta, seed) of runs flagged diverged in a train.csv / risk_summary.csv frame."""
    if "diverged" not in df:
        return set()
    bad = df[df["diverged"].astype(bool)]
    return set(zip(bad["eta"].astype(float), bad["seed"].astype(int), strict=True))


def _drop_runs(df, runs: set[tuple[float, int]]):
    if not runs:
        return df
    keys = list(zip(df["eta"].astype(float), df["seed"].astype(int), strict=True))
    return df[[k not in runs for k in keys]]


def fig_q_convergence(data: RunData) -> Figure:
    train = data.need("train")
    exact = exact_grid(data.exp) if data.is_grid else {}
    diverged = _diverged_runs(train)  # their weights ran away: left out of the bands
    fig, axes = _panels(len(data.etas), CURVE_PANEL)
    for ax, eta in zip(axes, data.etas, strict=True):
        mine = _drop_runs(_eta_frame(train, eta), diverged)
        n_bad = sum(1 for e, _ in diverged if e == eta)
        bands = {a: seed_band(mine, f"q_start_{a}") for a in ("W", "E")}
        ref = {a: exact[eta].q_start[a] for a in ("W", "E")} if eta in exact else None
        title = F.eta_label(eta) + (
            f" ({n_bad} diverged seed{'s' if n_bad != 1 else ''} left out)" if n_bad else ""
        )
        if mine.empty:
            ax.text(
                0.5,
                0.5,
                ("the only seed" if n_bad == 1 else f"all {n_bad} seeds") + " diverged:\nno Q curve to show",
                ha="center",
                va="center",
                transform=ax.transAxes,
                fontsize=11,
            )
            ax.set_title(F.eta_label(eta))
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        F.plot_q_convergence(bands, data.n_seeds - n_bad, ref, ax=ax, title=title)
    ref_text = "; exact Q* dashed (value iteration)" if exact else ""
    _suptitle(
        fig,
        f"{data.exp.name}: Q(I, W) and Q(I, E) while learning, mean ± 1 sd over "
        f"{_seeds_text(data)} (band){ref_text}",
        fontsize=10,
    )
    return fig


def fig_p_fail_td(data: RunData) -> Figure:
    risk = data.need("risk")
    rs = data.risk_summary
    # Runs whose TD(0) estimate diverged have a blank p_fail_td in the summary: leave them out.
    blank = set()
    if rs is not None and "p_fail_td" in rs:
        bad = rs[rs["p_fail_td"].isna()]
        blank = set(zip(bad["eta"].astype(float), bad["seed"].astype(int), strict=True))
    bands = {eta: seed_band(_drop_runs(_eta_frame(risk, eta), blank), "p_fail_td") for eta in data.etas}
    mc, exact, traces = {}, {}, {}
    if rs is not None:
        for eta in data.etas:
            mine = _eta_frame(rs, eta)
            mc[eta] = float(mine["p_fail_mc"].mean())
            if "start_action" in mine and mine["start_action"].nunique() > 1:
                # Seeds split between routes: the band lies between them, so draw each seed too.
                keep = mine[["seed", "start_action"]]
                traces[eta] = _drop_runs(_eta_frame(risk, eta), blank).merge(keep, on="seed")
            if "p_fail_exact" in mine and mine["p_fail_exact"].notna().any():
                # TD with timeout=fail estimates P(unsafe or still running at the cap).
                ex = mine["p_fail_exact"]
                if data.exp.risk.timeout == "fail" and "p_timeout_exact" in mine:
                    ex = ex + mine["p_timeout_exact"].fillna(0.0)
                exact[eta] = float(ex.mean())
    fig, (ax,) = _panels(1, (7.5, 5.8))
    F.plot_p_fail_td(bands, data.n_seeds, mc, exact, ax=ax, seed_traces=traces)
    refs = (
        "\ndotted: Monte Carlo"
        + (", wide pale: exact" if exact else "")
        + " (means over the seeds' policies)"
        + ("; thin: seeds grouped by action at I" if traces else "")
    )
    title = (
        f"{data.exp.name}: P_fail of the greedy policy by TD(0), mean ± 1 sd over "
        f"{_seeds_text(data)} (band){refs if mc else ''}"
    )
    ax.set_title("\n".join(textwrap.fill(t, 95) for t in title.split("\n")), fontsize=10)
    return fig


def fig_training_outcomes(data: RunData) -> Figure:
    train = data.need("train")
    fig, axes = _panels(len(data.etas), CURVE_PANEL)
    for ax, eta in zip(axes, data.etas, strict=True):
        mine = _eta_frame(train, eta)
        bands = {OUTCOME_NAMES[o]: seed_band(mine, f"{o}_frac") for o in OUTCOMES}
        F.plot_outcome_rates(bands, data.n_seeds, ax=ax, title=F.eta_label(eta))
    _suptitle(
        fig,
        f"{data.exp.name}: outcomes of training episodes (blocks of {data.exp.train.log_every}), "
        f"mean ± 1 sd over {_seeds_text(data)}; truncated = hit the {data.exp.train.max_steps}-step cap",
        fontsize=10,
    )
    return fig


def fig_p_fail_methods(data: RunData) -> Figure:
    from riskrl.report.tables import summary_table

    rs = data.need("risk_summary")
    table = summary_table(data).set_index("eta")
    fig, axes = _panels(len(data.etas), (max(5.5, 0.45 * data.n_seeds + 2.5), 4.6))
    for ax, eta in zip(axes, data.etas, strict=True):
        mine = _eta_frame(rs, eta).sort_values("seed")
        t = table.loc[eta]

        def get(name: str, t=t) -> float:
            return float(t[name]) if name in t.index else float("nan")

        pooled = {
            "td_mean": get("p_fail_td_mean"),
            "td_sd": get("p_fail_td_sd"),
            "mc_mean": get("p_fail_mc_mean"),
            "mc_low": get("p_fail_mc_pooled_low"),
            "mc_high": get("p_fail_mc_pooled_high"),
            "exact_mean": get("p_fail_exact_mean"),
            "exact_optimal": get("p_fail_exact_optimal"),
        }
        F.plot_p_fail_methods(mine, pooled, ax=ax, title=F.eta_label(eta))
    _suptitle(
        fig,
        f"{data.exp.name}: P_fail of each seed's greedy policy by method ({_seeds_text(data)}; "
        f"MC {data.exp.risk.mc_episodes:,} rollouts per seed)",
        fontsize=10,
    )
    return fig


# --------------------------------------------------------------------------------------------
# Grid figures


def fig_grid_world(data: RunData) -> Figure:
    gm = grid_map(data.exp)
    fig, (ax,) = _panels(1, (7.0, 5.0))
    F.plot_grid_map(gm.kind, gm.start, ax=ax, legend=True)
    p = data.exp.env.success_prob
    ax.set_title(
        f"{data.exp.name}: grid world; a move succeeds with p = {p:g}, else slips to a\n"
        f"diagonal neighbour beside it ({(1 - p) / 2:g} each)",
        fontsize=10,
    )
    return fig


def fig_grid_policy(data: RunData) -> Figure:
    policy = data.need("policy")
    gm = grid_map(data.exp)
    from riskrl.report.data import start_actions

    starts = start_actions(data)
    fig, axes = _panels(len(data.etas), PANEL)
    for e, (ax, eta) in enumerate(zip(axes, data.etas, strict=True)):
        majority, count = policy_agreement(policy[data.rows(e)])
        F.plot_grid_policy(
            gm.kind,
            gm.start,
            majority.reshape(gm.kind.shape),
            count.reshape(gm.kind.shape),
            data.n_seeds,
            ax=ax,
        )
        mine = starts[data.rows(e)]
        at_i = ", ".join(f"{a} {int((mine == a).sum())}" for a in ACTIONS if (mine == a).any())
        ax.set_title(f"{F.eta_label(eta)}: action at I: {at_i} (of {data.n_seeds})", fontsize=10)
    _suptitle(fig, f"{data.exp.name}: greedy policy, majority action over {_seeds_text(data)}", fontsize=11)
    return fig


def _path_label(eta: float, n: int, n_seeds: int, outcome: int, steps: int) -> str:
    n_steps = f"{steps} step{'s' if steps != 1 else ''}"
    end = {GOAL: f"goal in {n_steps}", FAIL: f"unsafe after {n_steps}", TIMEOUT: "no end within the cap"}
    return f"{F.eta_label(eta)}: {n}/{F.seeds_text(n_seeds)} ({end[outcome]})"


def _path_entries(data: RunData, e: int, eta: float, found: list[NoiseFreePath]) -> list[tuple]:
    """(label, cells, outcome, colour, style) of each distinct path of eta number ``e``."""
    return [
        (
            _path_label(eta, len(p.seeds), data.n_seeds, p.outcome, len(p.cells) - 1),
            p.cells,
            p.outcome,
            F.ETA_COLORS[e % len(F.ETA_COLORS)],
            PATH_STYLES[k % len(PATH_STYLES)],
        )
        for k, p in enumerate(found)
    ]


def fig_grid_paths(data: RunData) -> Figure:
    policy = data.need("policy")
    runs = data.need("runs")
    gm = grid_map(data.exp)
    paths = []
    for e, eta in enumerate(data.etas):
        rows = range(*data.rows(e).indices(runs.n))
        found = distinct_paths([noise_free_path_grid(data.exp, policy[r]) for r in rows], runs.seeds)
        paths += _path_entries(data, e, eta, found)
    fig, (ax,) = _panels(1, (6.0, 6.2))
    F.plot_grid_paths(gm.kind, gm.start, paths, ax=ax)
    ax.set_title(
        f"{data.exp.name}: noise-free path of each greedy policy from I\n"
        f"(every move as intended; {_seeds_text(data)} per η, equal paths grouped)",
        fontsize=10,
    )
    return fig


def fig_grid_trajectories(data: RunData) -> Figure:
    data.need("policy")
    gm = grid_map(data.exp)
    fig, axes = _panels(len(data.etas), PANEL)
    split = trajectory_split(N_TRAJECTORIES, data.n_seeds)
    each = f"{split[0]} from each seed" if split.min() == split.max() else "split evenly over seeds"
    for e, (ax, eta) in enumerate(zip(axes, data.etas, strict=True)):
        tr = sample_trajectories_grid(data, e, N_TRAJECTORIES)
        F.plot_grid_trajectories(
            gm.kind, gm.start, tr.points, tr.outcomes, ax=ax, max_steps=data.exp.risk.max_steps
        )
        ax.set_title(F.eta_label(eta), fontsize=11)
    _suptitle(
        fig,
        f"{data.exp.name}: {N_TRAJECTORIES} noisy episodes per η of the greedy policies of "
        f"{_seeds_text(data)} ({each}); paths jittered within cells",
        fontsize=10,
    )
    return fig


# --------------------------------------------------------------------------------------------
# Continuous figures


def _world_kwargs(data: RunData) -> dict:
    env = data.exp.env
    return {"box": env.box, "obstacles": env.obstacles, "goals": env.goals, "start": env.start}


def fig_continuous_world(data: RunData) -> Figure:
    env = data.exp.env
    fig, (ax,) = _panels(1, (7.9, 5.4))
    F.plot_continuous_world(**_world_kwargs(data), ax=ax, legend=True)
    ax.set_title(
        f"{data.exp.name}: continuous domain\na step moves ({env.step[0]:g}, {env.step[1]:g}) plus "
        f"N(0, {env.noise_std**2:.2g}) noise per coordinate",
        fontsize=10,
    )
    return fig


CONTINUOUS_MODULES = Missing(
    "continuous pipeline (riskrl.envs.continuous, riskrl.algorithms.features, trajectories_continuous)",
    "the continuous pipeline of issue 3",
)


TRAJECTORIES_CONTINUOUS = Missing(
    "riskrl.algorithms.mc.trajectories_continuous", "the continuous pipeline of issue 3"
)


def _continuous_api():
    """The continuous helpers this report uses, or MissingInput while issue 3 is not in the tree."""
    try:
        from riskrl.report import continuous as C  # noqa: N812
    except ImportError as err:
        raise MissingInput(CONTINUOUS_MODULES) from err
    return C


def fig_continuous_policy(data: RunData) -> Figure:
    C = _continuous_api()  # noqa: N806
    params = data.need("params")
    fig, axes = _panels(len(data.etas), PANEL)
    for e, (ax, eta) in enumerate(zip(axes, data.etas, strict=True)):
        # Every seed's final policy, as in the P_fail columns (diverged ones included).
        xs, ys, actions, agreement = C.action_field(data, params[data.rows(e)])
        n_bad = int(data.diverged[data.rows(e)].sum()) if data.diverged is not None else 0
        F.plot_action_field(_world_kwargs(data), xs, ys, actions, agreement, data.n_seeds, ax=ax)
        bad = f" ({n_bad} diverged in training)" if n_bad else ""
        ax.set_title(f"{F.eta_label(eta)}: majority of {_seeds_text(data)}{bad}", fontsize=10)
    _suptitle(
        fig,
        f"{data.exp.name}: greedy action of each seed's final weights on a {len(xs)} x {len(ys)} lattice, "
        "majority over seeds",
        fontsize=11,
    )
    return fig


def _need_trajectories_continuous() -> None:
    try:
        from riskrl.algorithms.mc import trajectories_continuous  # noqa: F401
    except ImportError as err:
        raise MissingInput(TRAJECTORIES_CONTINUOUS) from err


def fig_continuous_paths(data: RunData) -> Figure:
    C = _continuous_api()  # noqa: N806
    _need_trajectories_continuous()
    params = data.need("params")
    runs = data.need("runs")
    paths = []
    for e, eta in enumerate(data.etas):
        rows = range(*data.rows(e).indices(runs.n))
        found = distinct_paths([C.noise_free_path(data, params[r]) for r in rows], runs.seeds)
        paths += _path_entries(data, e, eta, found)
    fig, (ax,) = _panels(1, (6.0, 6.2))
    F.plot_continuous_paths(_world_kwargs(data), paths, ax=ax)
    ax.set_title(
        f"{data.exp.name}: noise-free path of each greedy policy from I\n"
        f"({_seeds_text(data)} per η, equal paths grouped)",
        fontsize=10,
    )
    return fig


def fig_continuous_trajectories(data: RunData) -> Figure:
    C = _continuous_api()  # noqa: N806
    _need_trajectories_continuous()
    data.need("params")
    fig, axes = _panels(len(data.etas), PANEL)
    split = trajectory_split(N_TRAJECTORIES, data.n_seeds)
    each = f"{split[0]} from each seed" if split.min() == split.max() else "split evenly over seeds"
    for e, (ax, eta) in enumerate(zip(axes, data.etas, strict=True)):
        tr = C.sample_trajectories(data, e, N_TRAJECTORIES)
        F.plot_continuous_trajectories(
            _world_kwargs(data), tr.points, tr.outcomes, ax=ax, max_steps=data.exp.risk.max_steps
        )
        ax.set_title(F.eta_label(eta), fontsize=11)
    _suptitle(
        fig,
        f"{data.exp.name}: {N_TRAJECTORIES} noisy episodes per η of the greedy policies of "
        f"{_seeds_text(data)} ({each})",
        fontsize=10,
    )
    return fig


# --------------------------------------------------------------------------------------------

FigureMaker = Callable[[RunData], Figure]


def figure_makers(data: RunData) -> dict[str, FigureMaker]:
    """Figure name -> function, in the order of the paper."""
    if data.is_grid:
        world, policy, paths, traj = fig_grid_world, fig_grid_policy, fig_grid_paths, fig_grid_trajectories
    else:
        world, policy = fig_continuous_world, fig_continuous_policy
        paths, traj = fig_continuous_paths, fig_continuous_trajectories
    return {
        "world": world,
        "q_convergence": fig_q_convergence,
        "policy": policy,
        "paths_noise_free": paths,
        "p_fail_td": fig_p_fail_td,
        "trajectories_noisy": traj,
        "training_outcomes": fig_training_outcomes,
        "p_fail_methods": fig_p_fail_methods,
    }


def parse_formats(text: str) -> tuple[str, ...]:
    """``"png,svg"`` -> ("png", "svg"); raises ValueError naming an unknown format."""
    formats = tuple(dict.fromkeys(f.strip().lower().lstrip(".") for f in text.split(",") if f.strip()))
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(f"--format {text}: choose from {', '.join(FORMATS)} (comma-separated)")
    return formats


def build_report(
    run: Path | str,
    out: Path | str | None = None,
    formats: Sequence[str] = ("png",),
    only: Sequence[str] | None = None,
) -> Report:
    """Write every figure and the tables of one run directory; returns what was written/skipped."""
    data = load_run(run)
    out_dir = Path(out) if out is not None else data.path
    report = Report(data.path, out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    for name, make in figure_makers(data).items():
        if only is not None and name not in only:
            continue
        try:
            fig = make(data)
        except MissingInput as m:
            report.skipped[name] = m.missing
            continue
        except Exception as e:  # noqa: BLE001 -- draw the other figures, then report the bug
            report.errors[name] = f"{type(e).__name__}: {e}"
            continue
        for fmt in formats:
            path = fig_dir / f"{name}.{fmt}"
            fig.savefig(path, dpi=DPI if fmt == "png" else None)
            report.written.append(path)
    _, tables = write_tables(data, out_dir)
    report.written += tables
    # Phases absent from the run but not needed by any figure drawn still deserve a line.
    for m in data.missing:
        if m not in report.skipped.values():
            report.skipped[f"{m.what} columns of summary"] = m
    return report
