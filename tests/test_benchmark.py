"""`riskrl benchmark`: J* is `riskrl solve`'s, regret and violation follow from exact values of
the returned policies, bad suites get one line, infeasible Deltas are reported, not crashes."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
import yaml

from riskrl.base import rng
from riskrl.base.config import ConfigError, load_experiment
from riskrl.base.stats import bootstrap_interval
from riskrl.exact.constrained import mixture_optimum, solve_constrained
from riskrl.pipelines import benchmark as B
from riskrl.pipelines import benchmark_methods as BM
from riskrl.pipelines.solve import solve
from riskrl.worlds import world_of
from tests.conftest import PAPER_GRID, ROOT

TWO_GOALS = ROOT / "experiments" / "grids" / "two-goals.yaml"


def _suite(tmp_path, **kw):
    raw = {
        "name": "tiny-bench",
        "seeds": 2,
        "budget": 20000,
        "mc_episodes": 2000,
        "fixed_eta": {"etas": [0, 15, 50]},
        "tune": {"trials": 4},
        "dual": {"update_every": 1000, "snapshots": 5},
        "pid": {"update_every": 1000, "snapshots": 5},
        "worlds": [
            {"name": "paper", "experiment": str(PAPER_GRID), "deltas": [0.40, 0.2]},
            {"name": "two-goals", "experiment": str(TWO_GOALS), "deltas": [0.1]},
        ],
        **kw,
    }
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bench")
    out, res = B.benchmark(_suite(tmp), tmp / "out")
    return tmp, out, res


def test_j_star_is_what_solve_says(result, tmp_path):
    _, _, res = result
    for world, exp_path, deltas in (("paper", PAPER_GRID, [0.40]), ("two-goals", TWO_GOALS, [0.1])):
        solved = solve(exp_path, deltas, out=tmp_path / world)
        con = pd.read_csv(solved / "constrained.csv")
        rows = res.frame[(res.frame["world"] == world) & (res.frame["delta"] == deltas[0])]
        assert np.allclose(rows["j_star"], con["travel_return"].iloc[0], rtol=0, atol=1e-12)


def test_regret_and_violation_follow_from_exact_values(result):
    _, _, res = result
    f = res.frame[np.isfinite(res.frame["j_star"])]
    np.testing.assert_allclose(f["regret"], f["j_star"] - f["travel_return"])
    np.testing.assert_allclose(f["violation"], np.maximum(0.0, f["p_fail"] - f["delta"]))
    assert (f["feasible"] == (f["p_fail"] <= f["delta"] + 1e-9)).all()
    # fixed-eta keeps one of the policies the paper's eta grid learns: its exact values are those
    # of that replica's policy at the chosen eta (recomputed independently here).
    exp = load_experiment(PAPER_GRID)
    suite = B.load_suite(result[0] / "suite.yaml")
    row = f[(f["world"] == "paper") & (f["method"] == "fixed-eta")].iloc[0]
    runs = BM.fixed_eta_runs(world_of(exp), suite, int(row["seed"]))
    k = list(runs.etas).index(row["eta"])
    ex = world_of(exp).exact_values(runs.policies[k][None], travel=True)
    assert ex["travel_return_exact"][0] == pytest.approx(row["travel_return"], abs=1e-12)
    assert ex["p_fail_exact_uncapped"][0] == pytest.approx(row["p_fail"], abs=1e-12)
    assert row["p_fail_low"] == row["p_fail_high"] == row["p_fail"] and row["reference"] == "exact"


def test_infeasible_delta_is_reported_not_a_crash(result):
    _, out, res = result
    assert ("paper", 0.2) in {(w, d) for w, d, _ in res.infeasible}
    rows = res.frame[(res.frame["world"] == "paper") & (res.frame["delta"] == 0.2)]
    assert rows["j_star"].isna().all() and not rows["feasible"].any()
    md = (out / "benchmark.md").read_text()
    assert "paper: Delta 0.2 (smallest P_fail 0.3364)" in md
    for name in ("benchmark.csv", "regret_violation.png", "regret_steps.png"):
        assert (out / name).exists()


def test_riskrl_report_of_a_benchmark_writes_the_leaderboard(result):
    """`riskrl report BENCH_DIR`: leaderboard.md and figures/profiles.png beside benchmark.csv,
    the infeasible cell (paper, 0.2) left out, every method ranked once."""
    from riskrl.pipelines.report import report

    _, out, res = result
    outcome = report([out])
    assert outcome.ok and outcome.outs == [out]
    md = (out / "leaderboard.md").read_text()
    methods = list(dict.fromkeys(res.frame["method"]))
    assert f"{len(methods)} methods, 2 (world, Delta) cells, 2 shared seeds each" in md
    ranked = re.findall(r"^\| (\d+) \| ([\w-]+) \|", md, flags=re.M)
    assert [int(r) for r, _ in ranked] == list(range(1, len(methods) + 1))
    assert sorted(m for _, m in ranked) == sorted(methods)
    assert (out / "figures" / "profiles.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "change, message",
    [
        ({"methods": ["fixed-eta", "magic"]}, "methods.1"),
        ({"budget": 3}, "budget: must give every eta / trial at least one episode"),  # tune.trials 4
        ({"worlds": [{"name": "w", "experiment": str(PAPER_GRID), "deltas": [1.2]}]}, "deltas.0"),
        ({"worlds": [{"name": "w", "experiment": "nope.yaml", "deltas": [0.4]}]}, "worlds.w"),
    ],
)
def test_bad_suites_get_one_line(tmp_path, change, message):
    with pytest.raises(ConfigError, match=message) as err:
        B.benchmark(_suite(tmp_path, **change), tmp_path / "out")
    assert "\n" not in str(err.value) and not (tmp_path / "out").exists()


def test_bootstrap_interval_is_reproducible_and_covers_the_median():
    """Seed 0, 2000 resamples of 50 standard normals: the 95% interval of the median holds the
    sample median and is the same on every call."""
    x = np.random.default_rng(1).normal(size=50)
    lo, hi = bootstrap_interval(x)
    assert lo <= np.median(x) <= hi and (lo, hi) == bootstrap_interval(x)
    assert np.isnan(bootstrap_interval([1.0])[0])


def test_online_methods_give_last_iterate_and_mixture_rows(result):
    _, _, res = result
    f = res.frame
    for name in ("dual", "dual-mix", "pid", "pid-mix"):
        rows = f[f["method"] == name]
        assert len(rows) == 3 * 2 and rows["eta"].notna().all()  # 3 (world, Delta) x 2 seeds
    last, mix = f[f["method"] == "dual"], f[f["method"] == "dual-mix"]
    assert (last["env_steps"].to_numpy() == mix["env_steps"].to_numpy()).all()  # one training
    assert (f.loc[f["method"] == "dual", "train_episodes"] == 20000).all()


def test_regret_agrees_with_riskrl_evaluate_of_the_same_policy(result, tmp_path):
    """The fixed-eta policy of one row, saved as a .npy and judged by `riskrl evaluate`: the
    same exact P_fail and travel return as the benchmark row (so the same regret)."""
    from riskrl.pipelines.evaluate import evaluate

    tmp, _, res = result
    f = res.frame
    row = f[(f["world"] == "paper") & (f["method"] == "fixed-eta") & (f["delta"] == 0.4)].iloc[0]
    suite = B.load_suite(tmp / "suite.yaml")
    runs = BM.fixed_eta_runs(world_of(load_experiment(PAPER_GRID)), suite, int(row["seed"]))
    policy = runs.policies[list(runs.etas).index(row["eta"])]
    np.save(tmp_path / "policy.npy", policy)
    _, ev = evaluate(PAPER_GRID, str(tmp_path / "policy.npy"), "exact", tmp_path / "ev")
    assert ev["p_fail_exact_uncapped"].iloc[0] == pytest.approx(row["p_fail"], abs=1e-12)
    # The benchmark's travel return is uncapped (J of Problem 1): evaluate's _uncapped column.
    travel = ev["travel_return_exact_uncapped"].iloc[0]
    assert travel == pytest.approx(row["travel_return"], abs=1e-12)
    assert row["j_star"] - travel == pytest.approx(row["regret"], abs=1e-12)


def test_mixture_optimum_of_the_exact_vertices_is_the_lp_optimum():
    """The hull of the exact step function's policies (P_fail, J) read at Delta is Problem 1's
    optimum: the same J* and multiplier as the occupancy-measure LP, on two maps, feasible and
    infeasible Deltas, and Deltas beyond the unconstrained optimum (eta* = 0). Vertices on
    [0, 1e5]: the safest policy of two-goals (Delta 0.01) needs an eta above 500."""
    for path, deltas in (
        (PAPER_GRID, [0.3, 0.34, 0.35, 0.4, 0.46, 0.5, 0.9, 1.0]),
        (TWO_GOALS, [0.01, 0.05, 0.1, 0.15, 0.6]),
    ):
        world = world_of(load_experiment(path))
        rw = world.exp.rewards
        sf = world.step_function(1e5)
        p = np.array([v.p_fail for v in sf.vertices])
        j = np.array([v.travel_return for v in sf.vertices])
        for d in deltas:
            m, lp = mixture_optimum(p, j, d), solve_constrained(world.model, rw.step_cost, rw.goal_reward, d)
            assert m.feasible == lp.feasible, (path.name, d)
            if lp.feasible:
                assert m.travel_return == pytest.approx(lp.travel_return, abs=1e-9), (path.name, d)
                assert m.eta == pytest.approx(lp.eta_dual, abs=1e-6), (path.name, d)


QUICK_CONTINUOUS = ROOT / "experiments" / "quick-continuous.yaml"


def test_continuous_worlds_are_judged_by_monte_carlo_against_the_dp_reference(tmp_path):
    """A continuous world in a suite: J* is the DP reference's best mixture (never below its best
    single policy meeting Delta), each policy's P_fail is the Monte Carlo estimate of its
    validation stream (recomputed here) inside its Wilson interval."""
    path = _suite(
        tmp_path, seeds=2, budget=10000, mc_episodes=2000, methods=["fixed-eta", "dual"],
        tune={"trials": 2, "eta_max": 60},
        worlds=[{"name": "quick-c", "experiment": str(QUICK_CONTINUOUS), "deltas": [0.5]}],
    )  # fmt: skip
    out, res = B.benchmark(path, tmp_path / "out")
    f = res.frame
    assert set(f["method"]) == {"fixed-eta", "dual", "dual-mix"} and (f["reference"] == "DP reference").all()
    exp = load_experiment(QUICK_CONTINUOUS)
    world = world_of(exp)
    bp = world.reference_breakpoints(60.0)
    best_single = bp.loc[bp["p_fail"] <= 0.5, "travel_return"].max()
    assert f["j_star"].iloc[0] >= best_single - 1e-12 and f["j_star"].nunique() == 1
    assert ((f["p_fail_low"] <= f["p_fail"]) & (f["p_fail"] <= f["p_fail_high"])).all()
    assert (f["p_fail_high"] > f["p_fail_low"]).all()  # an estimate, not an exact value
    np.testing.assert_allclose(f["regret"], f["j_star"] - f["travel_return"])
    row = f[f["method"] == "fixed-eta"].iloc[0]
    runs = BM.fixed_eta_runs(world_of(exp), B.load_suite(path), int(row["seed"]))
    policy = runs.policies[list(runs.etas).index(row["eta"])]
    streams = rng.stream_states(int(row["seed"]), np.arange(1), rng.PHASE_JUDGE)
    mc = world.mc(policy[None], streams, 2000)
    assert mc.counts[0, 1] / 2000 == row["p_fail"] and mc.travel[0, 0] / 2000 == pytest.approx(
        row["travel_return"]
    )
    assert "DP reference" in (out / "benchmark.md").read_text()


def test_a_suite_whose_deltas_are_all_infeasible_is_reported_not_a_crash(tmp_path):
    path = _suite(
        tmp_path, seeds=1, budget=3000, methods=["fixed-eta", "dual"],
        worlds=[{"name": "paper", "experiment": str(PAPER_GRID), "deltas": [0.2]}],
    )  # fmt: skip
    out, res = B.benchmark(path, tmp_path / "out")
    assert res.frame["j_star"].isna().all() and not res.frame["feasible"].any()
    assert [(w, d) for w, d, _ in res.infeasible] == [("paper", 0.2)]
    for name in ("regret_violation.png", "regret_steps.png", "benchmark.md"):
        assert (out / name).stat().st_size > 1000, name


def test_the_suite_is_built_from_the_method_registry(tmp_path):
    """A suite naming only its worlds gets every registered method, in registry order, and each
    method's settings section with the defaults its model declares (one place for each)."""
    path = tmp_path / "s.yaml"
    path.write_text(
        yaml.safe_dump({"name": "s", "worlds": [{"name": "w", "experiment": "x", "deltas": [0.4]}]})
    )
    suite = B.load_suite(path)
    assert tuple(suite.methods) == BM.NAMES == tuple(BM.METHODS)
    assert BM.NAMES[:3] == ("fixed-eta", "tune-eta", "tune-eta-mixture")
    for name, model in BM.sections().items():
        assert getattr(suite, name) == model(), name
    assert set(BM.sections()) == {"fixed_eta", "tune", *BM.MULTIPLIER_METHODS}
    rows = [r for m in BM.METHODS.values() for r in m.rows]
    assert len(rows) == len(set(rows)) and "dual-mix" in rows  # every row name is one method's
