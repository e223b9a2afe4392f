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

from matplotlib.figure import Figure

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT, OUTCOMES
from riskrl.report import continuous, grid, online, racetrack
from riskrl.report import figures as F
from riskrl.report.data import Missing, MissingInput, RunData, load_run, seed_band
from riskrl.report.panels import CURVE_PANEL, DPI, panels, seeds_text, suptitle
from riskrl.report.tables import summary_table, write_tables

FORMATS = ("png", "svg", "pdf")
OUTCOME_NAMES = {"goal": OUTCOME_GOAL, "fail": OUTCOME_FAIL, "timeout": OUTCOME_TIMEOUT}

FigureMaker = Callable[[RunData], Figure]


# The world-specific figures of each world (by World.name): world, policy, paths_noise_free,
# trajectories_noisy. A new world adds its report module here.
def _no_map(data: RunData) -> Figure:
    raise MissingInput(Missing("map", f"a world with a map (a {data.world.name} model has none)"))


# The figures each world (env.type) draws in the slots of ``figure_makers``.
WORLD_FIGURES: dict[str, dict[str, FigureMaker]] = {
    "grid": grid.FIGURES,
    "continuous": continuous.FIGURES,
    "racetrack": racetrack.FIGURES,
    "finite": dict.fromkeys(grid.FIGURES, _no_map),
}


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


# --------------------------------------------------------------------------------------------
# Figures shared by both worlds


def _diverged_runs(df, key: str) -> set[tuple[float, int]]:
    """(group, seed) of runs flagged diverged in a train.csv / risk_summary.csv frame."""
    if "diverged" not in df:
        return set()
    bad = df[df["diverged"].astype(bool)]
    return set(zip(bad[key].astype(float), bad["seed"].astype(int), strict=True))


def _drop_runs(df, runs: set[tuple[float, int]], key: str):
    if not runs:
        return df
    keys = list(zip(df[key].astype(float), df["seed"].astype(int), strict=True))
    return df[[k not in runs for k in keys]]


def fig_q_convergence(data: RunData) -> Figure:
    train = data.need("train")
    exact = data.optimal
    diverged = _diverged_runs(train, data.key)  # their weights ran away: left out of the bands
    followed = data.world.report_actions
    # The actor-critic follows no action: its critic's value at I, V(I) (train.csv's q_start_v).
    name = "Q(I, {a})" if followed or "q_start_v" not in train else "V(I)"
    followed = followed or (() if "q_start_v" not in train else ("v",))
    fig, axes = panels(len(data.groups), CURVE_PANEL)
    for ax, eta in zip(axes, data.groups, strict=True):
        mine = _drop_runs(data.frame(train, eta), diverged, data.key)
        n_bad = sum(1 for e, _ in diverged if e == eta)
        bands = {a: seed_band(mine, f"q_start_{a}", data.key) for a in followed}
        ref = {a: exact[eta].q_start[a] for a in followed} if eta in exact else None
        title = data.label(eta) + (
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
            ax.set_title(data.label(eta))
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        F.plot_q_convergence(bands, data.n_seeds - n_bad, ref, ax=ax, title=title, name=name)
    ref_text = "; exact Q* dashed (value iteration)" if exact else ""
    curves = " and ".join(name.format(a=a) for a in followed)
    suptitle(
        fig,
        f"{data.exp.name}: {curves} while learning, mean ± 1 sd over {seeds_text(data)} (band){ref_text}",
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
        blank = set(zip(bad[data.key].astype(float), bad["seed"].astype(int), strict=True))
    bands = {
        eta: seed_band(_drop_runs(data.frame(risk, eta), blank, data.key), "p_fail_td", data.key)
        for eta in data.groups
    }
    mc, exact, traces = {}, {}, {}
    if rs is not None:
        for eta in data.groups:
            mine = data.frame(rs, eta)
            mc[eta] = float(mine["p_fail_mc"].mean())
            if "start_action" in mine and mine["start_action"].nunique() > 1:
                # Seeds split between routes: the band lies between them, so draw each seed too.
                keep = mine[["seed", "start_action"]]
                traces[eta] = _drop_runs(data.frame(risk, eta), blank, data.key).merge(keep, on="seed")
            if "p_fail_exact" in mine and mine["p_fail_exact"].notna().any():
                # TD with timeout=fail estimates P(unsafe or still running at the cap).
                ex = mine["p_fail_exact"]
                if data.exp.risk.timeout == "fail" and "p_timeout_exact" in mine:
                    ex = ex + mine["p_timeout_exact"].fillna(0.0)
                exact[eta] = float(ex.mean())
    fig, (ax,) = panels(1, (7.5, 5.8))
    F.plot_p_fail_td(bands, data.n_seeds, mc, exact, ax=ax, seed_traces=traces, label=data.label)
    refs = (
        "\ndotted: Monte Carlo"
        + (", wide pale: exact" if exact else "")
        + " (means over the seeds' policies)"
        + ("; thin: seeds grouped by action at I" if traces else "")
    )
    title = (
        f"{data.exp.name}: P_fail of the greedy policy by TD(0), mean ± 1 sd over "
        f"{seeds_text(data)} (band){refs if mc else ''}"
    )
    ax.set_title("\n".join(textwrap.fill(t, 95) for t in title.split("\n")), fontsize=10)
    return fig


def fig_training_outcomes(data: RunData) -> Figure:
    train = data.need("train")
    fig, axes = panels(len(data.groups), CURVE_PANEL)
    for ax, eta in zip(axes, data.groups, strict=True):
        mine = data.frame(train, eta)
        bands = {OUTCOME_NAMES[o]: seed_band(mine, f"{o}_frac", data.key) for o in OUTCOMES}
        F.plot_outcome_rates(bands, data.n_seeds, ax=ax, title=data.label(eta))
    suptitle(
        fig,
        f"{data.exp.name}: outcomes of training episodes (blocks of {data.exp.train.log_every}), "
        f"mean ± 1 sd over {seeds_text(data)}; truncated = hit the {data.exp.train.max_steps}-step cap",
        fontsize=10,
    )
    return fig


def fig_p_fail_methods(data: RunData) -> Figure:
    rs = data.need("risk_summary")
    table = summary_table(data).set_index(data.key)
    fig, axes = panels(len(data.groups), (max(5.5, 0.45 * data.n_seeds + 2.5), 4.6))
    for ax, eta in zip(axes, data.groups, strict=True):
        mine = data.frame(rs, eta).sort_values("seed")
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
        F.plot_p_fail_methods(mine, pooled, ax=ax, title=data.label(eta))
    suptitle(
        fig,
        f"{data.exp.name}: P_fail of each seed's greedy policy by method ({seeds_text(data)}; "
        f"MC {data.exp.risk.mc_episodes:,} rollouts per seed)",
        fontsize=10,
    )
    return fig


# --------------------------------------------------------------------------------------------


def figure_makers(data: RunData) -> dict[str, FigureMaker]:
    """Figure name -> function, in the order of the paper."""
    own = WORLD_FIGURES[data.world.name]
    makers = {
        "world": own["world"],
        "q_convergence": fig_q_convergence,
        "policy": own["policy"],
        "paths_noise_free": own["paths_noise_free"],
        "p_fail_td": fig_p_fail_td,
        "trajectories_noisy": own["trajectories_noisy"],
        "training_outcomes": fig_training_outcomes,
        "p_fail_methods": fig_p_fail_methods,
    }
    if data.exp.constraint is not None:  # eta learned online: its course and the greedy P_fail
        makers |= online.FIGURES
    return makers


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
    progress: Callable[[str], None] | None = None,
) -> Report:
    """Write every figure and the tables of one run directory; returns what was written/skipped.
    ``progress``: a line per slow step (a free-angle run's DP paths)."""
    data = load_run(run)
    data.progress = progress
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
