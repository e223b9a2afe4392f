"""The report: figures and tables from run directories made by the real CLI on a tiny config."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from typer.testing import CliRunner

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_GOAL, OUTCOME_TIMEOUT, RewardSpec
from riskrl.algorithms.mc import mc_grid, trajectories_grid
from riskrl.base import rng as rngmod
from riskrl.base.config import load_experiment
from riskrl.cli import app
from riskrl.envs.grid import build_grid
from riskrl.exact.grid import value_iteration
from riskrl.report import build as B
from riskrl.report import continuous as C
from riskrl.report import figures as F
from riskrl.report import grid as G
from riskrl.report import maps as M
from riskrl.report.data import load_run, policy_agreement, seed_band
from riskrl.report.panels import panels
from riskrl.worlds import world_of
from tests.conftest import PAPER_GRID

cli = CliRunner()
SEEDS = 3
# The paper grid, small: 3 seeds x 2,000 episodes, both etas (runs in well under a second).
TINY = [
    f"train.seeds={SEEDS}",
    "train.episodes=2000",
    "train.schedule.every=200",
    "train.log_every=100",
    "risk.episodes=1000",
    "risk.mc_episodes=2000",
    "risk.log_every=100",
]
GRID_FIGURES = (
    "world",
    "q_convergence",
    "policy",
    "paths_noise_free",
    "p_fail_td",
    "trajectories_noisy",
    "training_outcomes",
    "p_fail_methods",
)


def invoke(*args):
    return cli.invoke(app, [str(a) for a in args])


def _sets():
    out = []
    for s in TINY:
        out += ["--set", s]
    return out


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "grid"
    res = invoke("run", PAPER_GRID, "--out", out, *_sets())
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def train_only_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "train-only"
    res = invoke("train", PAPER_GRID, "--out", out, *_sets())
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def grid_data(grid_run):
    return load_run(grid_run)


@pytest.fixture(scope="module")
def grid_report(grid_run):
    """``riskrl report RUN --format png,svg`` once, into the run directory (the default)."""
    res = invoke("report", grid_run, "--format", "png,svg")
    assert res.exit_code == 0, res.output
    return res


def test_report_writes_every_figure_and_table(grid_run, grid_report):
    for name in GRID_FIGURES:
        for fmt in ("png", "svg"):
            path = grid_run / "figures" / f"{name}.{fmt}"
            assert path.exists() and path.stat().st_size > 1000, path
    assert (grid_run / "summary.csv").exists()
    md = (grid_run / "summary.md").read_text()
    assert md.count("\n| 15 |") == 1 and md.count("\n| 50 |") == 1
    assert "estimate-risk" not in grid_report.output  # nothing missing
    assert f"wrote {2 * len(GRID_FIGURES) + 2} files" in grid_report.output


def test_several_runs_go_to_out_by_name(grid_run, train_only_run, tmp_path, monkeypatch):
    import riskrl.pipelines.report as build_mod

    calls = []

    def fake(run, dest, formats, progress=None):
        calls.append((run, dest, formats))
        return B.Report(run, dest)

    monkeypatch.setattr(build_mod, "build_report", fake)
    res = invoke("report", grid_run, train_only_run, "--out", tmp_path / "many", "--format", "pdf")
    assert res.exit_code == 0, res.output
    # each drawn in a staging directory inside its destination, then moved into place
    assert [c[1].parent for c in calls] == [tmp_path / "many" / "grid", tmp_path / "many" / "train-only"]
    assert calls[0][2] == ("pdf",)


def test_missing_risk_phase_gives_what_it_can_and_one_line(train_only_run):
    res = invoke("report", train_only_run)
    assert res.exit_code == 0, res.output
    figs = train_only_run / "figures"
    for name in (
        "world",
        "q_convergence",
        "policy",
        "paths_noise_free",
        "trajectories_noisy",
        "training_outcomes",
    ):
        assert (figs / f"{name}.png").exists(), name
    assert not (figs / "p_fail_td.png").exists() and not (figs / "p_fail_methods.png").exists()
    lines = [ln for ln in res.output.splitlines() if "estimate-risk" in ln]
    assert len(lines) == 1, res.output
    assert (
        "risk.csv" in lines[0]
        and "p_fail_td" in lines[0]
        and f"riskrl estimate-risk {train_only_run}" in lines[0]
    )
    table = pd.read_csv(train_only_run / "summary.csv")
    assert "p_fail_td_mean" not in table and table["q_I_W_mean"].notna().all()


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: p / "nope", "no such run directory"),
        (lambda p: (p / "file.txt").write_text("x") and p / "file.txt", "not a directory"),
        (lambda p: (p / "empty").mkdir() or p / "empty", "not a run directory"),
    ],
)
def test_bad_paths_exit_2(tmp_path, make, message):
    res = invoke("report", make(tmp_path))
    assert res.exit_code == 2
    assert message in res.output and res.output.count("\n") == 1


def test_bad_format_exit_2(grid_run):
    res = invoke("report", grid_run, "--format", "png,gif")
    assert res.exit_code == 2 and "--format" in res.output


def test_bad_path_among_good_exits_2_before_writing(grid_run, tmp_path):
    res = invoke("report", grid_run, tmp_path / "nope", "--out", tmp_path / "x")
    assert res.exit_code == 2
    assert not (tmp_path / "x").exists()


# --------------------------------------------------------------------------------------------
# Figures: panels and legend entries


def _legend_texts(ax: Axes) -> list[str]:
    leg = ax.get_legend()
    assert leg is not None
    return [t.get_text() for t in leg.get_texts()]


def test_figures_have_expected_panels_and_legends(grid_data):
    d = grid_data
    fig = B.fig_q_convergence(d)
    assert len(fig.axes) == 2
    for ax, eta in zip(fig.axes, (15, 50), strict=True):
        texts = _legend_texts(ax)
        assert f"Q(I, W), mean ± 1 sd of {SEEDS} seeds" in texts
        assert any(t.startswith("Q*(I, E) exact = ") for t in texts)
        assert ax.get_title() == f"η = {eta}"
    assert f"{SEEDS} seeds" in fig.get_suptitle()

    fig = B.fig_p_fail_td(d)
    (ax,) = fig.axes
    texts = _legend_texts(ax)
    assert {f"η = {e}: TD(0), mean ± 1 sd of {SEEDS} seeds" for e in (15, 50)} <= set(texts)
    assert sum(t.startswith("η = 15: Monte Carlo") for t in texts) == 1
    assert sum(t.startswith("η = 50: exact") for t in texts) == 1

    fig = B.fig_p_fail_methods(d)
    assert len(fig.axes) == 2
    texts = _legend_texts(fig.axes[0])
    assert "Monte Carlo, 95% Wilson interval" in texts and "TD(0), mean ± 1 sd over seeds" in texts
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()][-1] == "all"

    fig = B.fig_training_outcomes(d)
    assert len(fig.axes) == 2 and _legend_texts(fig.axes[1]) == ["goal", "failure", "truncated"]

    fig = G.fig_trajectories(d)
    assert len(fig.axes) == 2
    counts = [int(t.split()[-1]) for t in _legend_texts(fig.axes[0])]
    assert sum(counts) == 100

    fig = G.fig_paths(d)
    texts = _legend_texts(fig.axes[0])
    for eta in (15, 50):  # the groups of each eta cover every seed
        assert sum(int(t.split(": ")[1].split("/")[0]) for t in texts if t.startswith(f"η = {eta}:")) == SEEDS

    fig = G.fig_policy(d)
    assert len(fig.axes) == 2 and f"{SEEDS} seeds agree" in " ".join(_legend_texts(fig.axes[0]))

    fig = G.fig_world(d)
    assert "start I" in _legend_texts(fig.axes[0])


def test_plot_functions_take_and_return_axes(grid_data):
    d = grid_data
    band = seed_band(d.train[d.train["eta"] == 15], "q_start_W")
    ax = F.plot_q_convergence({"W": band}, SEEDS)
    assert isinstance(ax, Axes)
    fig, (ax2,) = panels(1, (4, 3))
    assert F.plot_q_convergence({"W": band}, SEEDS, ax=ax2) is ax2
    kind = np.zeros((3, 4), dtype=int)
    kind[0] = 1
    kind[2, 3] = 2
    assert isinstance(M.plot_grid_map(kind, (1, 0)), Axes)


def test_seed_band_is_mean_and_sample_sd(grid_data):
    tr = grid_data.train
    band = seed_band(tr, "fail_frac")
    row = band.iloc[7]
    vals = tr[(tr["eta"] == row["eta"]) & (tr["episode"] == row["episode"])]["fail_frac"]
    assert len(vals) == SEEDS
    assert row["mean"] == pytest.approx(np.mean(vals))
    assert row["sd"] == pytest.approx(np.std(vals, ddof=1))


# --------------------------------------------------------------------------------------------
# Summary numbers equal those computed directly from the CSVs


def test_summary_matches_csvs(grid_run, grid_report):
    summary = pd.read_csv(grid_run / "summary.csv").set_index("eta")
    train = pd.read_csv(grid_run / "train.csv")
    risk = pd.read_csv(grid_run / "risk_summary.csv")
    policy = pd.read_csv(grid_run / "policy.csv")
    last = train[train["episode"] == train["episode"].max()]
    for eta in (15.0, 50.0):
        row = summary.loc[eta]
        t = last[last["eta"] == eta]
        r = risk[risk["eta"] == eta]
        assert row["seeds"] == SEEDS and row["diverged"] == 0
        for a in ("W", "E"):
            assert row[f"q_I_{a}_mean"] == pytest.approx(t[f"q_start_{a}"].mean(), rel=1e-12)
            assert row[f"q_I_{a}_sd"] == pytest.approx(t[f"q_start_{a}"].std(), rel=1e-12)
        assert row["p_fail_td_mean"] == pytest.approx(r["p_fail_td"].mean(), rel=1e-12)
        assert row["p_fail_td_sd"] == pytest.approx(r["p_fail_td"].std(), rel=1e-12)
        assert row["p_fail_mc_mean"] == pytest.approx(r["p_fail_mc"].mean(), rel=1e-12)
        assert row["p_fail_exact_mean"] == pytest.approx(r["p_fail_exact"].mean(), rel=1e-12)
        assert row["return_mc_mean"] == pytest.approx(r["travel_return_mc"].mean(), rel=1e-12)
        assert row["steps_mc_mean"] == pytest.approx(r["steps_mc"].mean(), rel=1e-12)
        # Pooled Wilson interval, by hand: z = 1.959964 for 95%.
        n = r["mc_episodes"].sum()
        p = (r["p_fail_mc"] * r["mc_episodes"]).round().sum() / n
        z = 1.959963984540054
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        assert row["p_fail_mc_pooled_low"] == pytest.approx(centre - half, rel=1e-9)
        assert row["p_fail_mc_pooled_high"] == pytest.approx(centre + half, rel=1e-9)
        # Greedy action at I (row 1, col 2) from policy.csv.
        at_i = policy[(policy["eta"] == eta) & (policy["row"] == 1) & (policy["col"] == 2)]["action"]
        for a in "NWSE":
            assert row[f"start_{a}"] == (at_i == a).sum()
    # Exact references of the paper (../shared/reference/README.md).
    assert summary.loc[15.0, "q_I_W_exact"] == pytest.approx(-9.6384, abs=1e-4)
    assert summary.loc[50.0, "q_I_E_exact"] == pytest.approx(-22.9556, abs=1e-4)
    assert summary.loc[15.0, "p_fail_exact_optimal"] == pytest.approx(0.46083, abs=1e-5)
    assert summary.loc[50.0, "p_fail_exact_optimal"] == pytest.approx(0.33660, abs=1e-5)


# --------------------------------------------------------------------------------------------
# Computations behind the figures


def test_policy_agreement_majority_and_count():
    policy = np.array([[0, 3, 1], [0, 1, 1], [2, 3, 1]])
    majority, count = policy_agreement(policy)
    assert majority.tolist() == [0, 3, 1] and count.tolist() == [2, 2, 3]


@pytest.mark.parametrize("eta, steps, first_move", [(15, 7, (1, 1)), (50, 11, (1, 3))])
def test_noise_free_path_of_optimal_policy(eta, steps, first_move):
    """Optimal policy (value iteration): eta = 15 goes West (7 steps), eta = 50 East (11)."""
    exp = load_experiment(PAPER_GRID)
    world = world_of(exp)
    q, _ = value_iteration(world.model, 1.0, 5.0, eta)
    cells, outcome = G.noise_free_path(world, np.argmax(q, axis=1))
    assert outcome == OUTCOME_GOAL and len(cells) - 1 == steps
    assert tuple(cells[0]) == (1, 2) and tuple(cells[1]) == first_move and tuple(cells[-1]) == (6, 2)


def test_trajectories_grid_repeats_mc_grid_draws():
    """Same stream (PHASE_MC, seed 0) -> the same first 300 episodes as mc_grid: equal counts."""
    exp = load_experiment(PAPER_GRID)
    model, shape = build_grid(exp.env)
    q, _ = value_iteration(model, 1.0, 5.0, 15.0)
    policy = np.argmax(q, axis=1)
    stream = rngmod.stream_states(0, [0], rngmod.PHASE_MC)
    states, outcomes = trajectories_grid(model, policy, 300, 100, stream[0])
    mc = mc_grid(model, policy[None], RewardSpec(1.0, 5.0), 300, 100, stream)
    assert np.bincount(outcomes, minlength=3).tolist() == mc.counts[0].tolist()
    lengths = (states >= 0).sum(axis=1) - 1
    assert lengths.sum() == mc.steps[0]
    assert (states[:, 0] == model.start).all()
    ends = states[np.arange(300), lengths]
    assert (model.kind[ends[outcomes == OUTCOME_GOAL]] == 2).all() and (
        model.kind[ends[outcomes == OUTCOME_FAIL]] == 1
    ).all()
    assert not (outcomes == OUTCOME_TIMEOUT).any()
    assert stream[0].tolist() == rngmod.stream_states(0, [0], rngmod.PHASE_MC)[0].tolist()  # not advanced


# --------------------------------------------------------------------------------------------
# Continuous runs

QUICK_CONTINUOUS = PAPER_GRID.parent / "quick-continuous.yaml"
CONTINUOUS_TINY = [
    f"train.seeds={SEEDS}",
    "train.episodes=1000",
    "train.schedule.every=100",
    "risk.episodes=500",
    "risk.mc_episodes=1000",
]


@pytest.fixture(scope="module")
def continuous_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "continuous"
    sets = [a for s in CONTINUOUS_TINY for a in ("--set", s)]
    res = invoke("run", QUICK_CONTINUOUS, "--out", out, *sets)
    assert res.exit_code == 0, res.output
    return out


def test_continuous_report_every_figure_and_summary(continuous_run):
    res = invoke("report", continuous_run)
    assert res.exit_code == 0, res.output
    for name in GRID_FIGURES:
        assert (continuous_run / "figures" / f"{name}.png").exists(), name
    summary = pd.read_csv(continuous_run / "summary.csv").set_index("eta")
    risk = pd.read_csv(continuous_run / "risk_summary.csv")
    for eta, row in summary.iterrows():
        r = risk[risk["eta"] == eta]  # diverged seeds' policies count in P_fail
        assert row["diverged"] == (risk[risk["eta"] == eta]["diverged"].astype(bool)).sum()
        assert row["p_fail_mc_mean"] == pytest.approx(r["p_fail_mc"].mean(), rel=1e-12)
        assert sum(row[f"start_{a}"] for a in "NWSE") == SEEDS
        assert np.isnan(row["p_fail_exact_optimal"])  # no exact solver for continuous worlds here


def test_continuous_figures_panels(continuous_run):
    d = load_run(continuous_run)
    fig = C.fig_policy(d)
    assert len(fig.axes) == 2
    leg = fig.axes[0].get_legend()
    assert f"fewer of the {SEEDS} seeds agree" in leg.get_title().get_text()
    assert set(_legend_texts(fig.axes[0])) <= set("NWSE")
    fig = C.fig_trajectories(d)
    assert sum(int(t.split()[-1]) for t in _legend_texts(fig.axes[1])) == 100
    fig = C.fig_paths(d)
    texts = _legend_texts(fig.axes[0])
    assert sum(int(t.split(": ")[1].split("/")[0]) for t in texts) == 2 * SEEDS
    fig = B.fig_q_convergence(d)
    assert not any(t.startswith("Q*") for t in _legend_texts(fig.axes[0]))  # no exact Q* line


# --------------------------------------------------------------------------------------------
# make reproduce-figures


def test_reproduce_runs_every_stage_and_reports_a_missing_experiment(tmp_path, capsys):
    import yaml

    from riskrl.pipelines.reproduce import reproduce

    raw = yaml.safe_load(PAPER_GRID.read_text())
    raw["train"].update(seeds=2, episodes=1000, schedule={"type": "harmonic", "every": 100})
    raw["risk"].update(episodes=500, mc_episodes=500)
    exp = tmp_path / "tiny-grid.yaml"
    exp.write_text(yaml.safe_dump(raw))
    failed = reproduce([exp, tmp_path / "absent.yaml"], tmp_path / "results")
    assert failed == ["absent"]
    out = tmp_path / "results" / "tiny-grid"
    assert (out / "summary.md").exists() and (out / "figures" / "p_fail_methods.png").exists()
    err = capsys.readouterr().err
    for k in (1, 2, 3):
        assert f"done: [{k}/6] tiny-grid" in err
    assert "skipped absent" in err and "reproduce-figures finished" in err


# --------------------------------------------------------------------------------------------
# Seeds that split between routes; bounds of plotted probabilities; wording; stale files


def _split_data(grid_data):
    """grid_data with risk_summary rewritten so that at eta = 15 seeds 0, 1 go N (P_fail 1) and
    seed 2 goes W (P_fail 0.46): a mean of 0.82 +/- 0.31 where no policy is; at eta = 50 all
    three go E."""
    import dataclasses

    rs = grid_data.risk_summary.copy()
    at15 = rs["eta"] == 15
    rs.loc[at15, "start_action"] = ["N", "N", "W"]
    rs.loc[at15, "p_fail_mc"] = [1.0, 1.0, 0.46]
    rs.loc[rs["eta"] == 50, "start_action"] = "E"  # these agree
    return dataclasses.replace(grid_data, risk_summary=rs)


def test_summary_shows_median_and_per_start_action_split(grid_data):
    from riskrl.report.tables import summary_markdown, summary_table

    d = _split_data(grid_data)
    table = summary_table(d).set_index("eta")
    row = table.loc[15.0]
    assert row["p_fail_mc_mean"] == pytest.approx(0.82)
    assert row["p_fail_mc_median"] == pytest.approx(1.0)
    assert row["p_fail_mc_sd"] == pytest.approx(np.std([1.0, 1.0, 0.46], ddof=1))
    assert row["p_fail_mc_start_N"] == pytest.approx(1.0) and row["p_fail_mc_start_W"] == pytest.approx(0.46)
    assert np.isnan(row["p_fail_mc_start_E"])
    assert row["p_fail_mc_by_start"] == "N 2: 1.000; W 1: 0.460"
    r = d.risk_summary[d.risk_summary["eta"] == 50]
    assert table.loc[50.0, "p_fail_td_median"] == pytest.approx(r["p_fail_td"].median(), rel=1e-12)
    md = summary_markdown(d, table.reset_index())
    assert "| 15 | N 2: 1.000; W 1: 0.460 |" in md and "P_fail MC median" in md


def _errorbar_x_extent(ax: Axes) -> tuple[float, float]:
    xs = [
        seg[:, 0]
        for c in ax.containers
        for lc in c.lines[2]
        for seg in lc.get_segments()
        if np.ptp(seg[:, 0]) > 0  # horizontal (P_fail) bars
    ]
    xs = np.concatenate(xs)
    return float(xs.min()), float(xs.max())


def test_frontier_crosses_per_start_action_and_clipped():
    from riskrl.report.exact_plots import plot_frontier

    rows = [(6.0, 0, "N", 1.0, -1.0), (6.0, 1, "N", 1.0, -1.0), (6.0, 2, "W", 0.458, -2.7)]
    rows += [(40.0, s, "E", 0.30 + 0.5 * s, -6.0 + s) for s in range(3)]  # sd 0.5: bar past 1
    frontier = pd.DataFrame(rows, columns=["eta", "seed", "start_action", "p_fail_mc", "travel_return_mc"])
    ax = plot_frontier(frontier)
    centres = sorted((round(float(c.lines[0].get_xdata()[0]), 3)) for c in ax.containers)
    assert centres == [0.458, 0.8, 1.0]  # eta 6: a cross at each route, none at 0.82
    lo, hi = _errorbar_x_extent(ax)
    assert lo >= 0.0 and hi <= 1.0
    assert any("split on the action at I" in t for t in _legend_texts(ax))
    one = plot_frontier(frontier[frontier["seed"] == 0])
    assert "1 seed per eta" in one.get_title()


def test_probability_bands_stay_within_0_1(grid_data):
    """A fraction band past 1 and a TD(0) estimate of 1 + 4e-16 are drawn within [0, 1]."""
    band = pd.DataFrame(
        {"episode": [100, 200, 300], "mean": [0.9, 1.0000000000000004, 0.1], "sd": [0.3, 0.0, 0.3], "n": 3}
    )
    for ax in (F.plot_outcome_rates({OUTCOME_FAIL: band}, 3), F.plot_p_fail_td({15.0: band}, 3)):
        ys = np.concatenate([p.vertices[:, 1] for c in ax.collections for p in c.get_paths()])
        ys = np.concatenate([ys, *[ln.get_ydata() for ln in ax.get_lines() if len(ln.get_ydata()) == 3]])
        assert ys.min() >= 0.0 and ys.max() <= 1.0


def test_p_fail_td_shows_routes_when_seeds_split(grid_data):
    d = _split_data(grid_data)
    (ax,) = B.fig_p_fail_td(d).axes
    texts = _legend_texts(ax)
    assert "η = 15: mean of the seeds of each action at I (right)" in texts
    assert not any(t.startswith("η = 50: mean of the seeds") for t in texts)  # seeds agree there
    labels = {t.get_text() for t in ax.texts}
    assert {"η = 15: N 2", "η = 15: W 1"} <= labels


def test_p_fail_td_mc_and_exact_lines_differ(grid_data):
    (ax,) = B.fig_p_fail_td(grid_data).axes
    (mc,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("η = 15: Monte Carlo = ")]
    (ex,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("η = 15: exact = ")]
    assert (mc.get_linestyle(), mc.get_linewidth(), mc.get_alpha()) != (
        ex.get_linestyle(),
        ex.get_linewidth(),
        ex.get_alpha(),
    )
    assert ex.get_linewidth() >= 2 * mc.get_linewidth() and ex.get_alpha() < 1  # wide, pale


def test_one_seed_wording():
    band = pd.DataFrame({"episode": [1, 2], "mean": [0.0, 1.0], "sd": [0.0, 0.0], "n": 1})
    ax = F.plot_q_convergence({"W": band}, 1)
    assert "Q(I, W), mean ± 1 sd of 1 seed" in _legend_texts(ax)
    ax = F.plot_p_fail_td({15.0: band}, 1)
    assert "η = 15: TD(0), mean ± 1 sd of 1 seed" in _legend_texts(ax)
    ax = F.plot_outcome_rates({OUTCOME_GOAL: band}, 1)
    assert ax.get_legend().get_title().get_text() == "mean ± 1 sd over 1 seed"


def test_continuous_summary_has_no_exact_footnote(continuous_run):
    from riskrl.report.tables import summary_markdown, summary_table

    d = load_run(continuous_run)
    md = summary_markdown(d, summary_table(d))
    assert "Exact" not in md and "exact" not in md


def test_train_csv_without_an_eta_exits_2_naming_it(grid_run, tmp_path):
    import shutil

    run = tmp_path / "stale"
    shutil.copytree(grid_run, run, ignore=shutil.ignore_patterns("figures", "summary.*"))
    train = pd.read_csv(run / "train.csv")
    train[train["eta"] != 50].to_csv(run / "train.csv", index=False)
    res = invoke("report", run)
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") == 1
    assert "train.csv" in res.output and "eta = 50" in res.output
    assert "KeyError" not in res.output
