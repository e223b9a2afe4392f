"""`riskrl benchmark`: J* is `riskrl solve`'s, regret and violation follow from exact values of
the returned policies, bad suites get one line, infeasible Deltas are reported, not crashes."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from riskrl.base.config import ConfigError, load_experiment
from riskrl.base.stats import bootstrap_interval
from riskrl.pipelines import benchmark as B
from riskrl.pipelines.solve import solve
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
    runs = B.fixed_eta_runs(exp, suite, int(row["seed"]))
    k = list(runs.etas).index(row["eta"])
    travel, p_fail = B._exact(exp, runs.policies[k])
    assert travel == pytest.approx(row["travel_return"], abs=1e-12)
    assert p_fail == pytest.approx(row["p_fail"], abs=1e-12)


def test_infeasible_delta_is_reported_not_a_crash(result):
    _, out, res = result
    assert ("paper", 0.2) in {(w, d) for w, d, _ in res.infeasible}
    rows = res.frame[(res.frame["world"] == "paper") & (res.frame["delta"] == 0.2)]
    assert rows["j_star"].isna().all() and not rows["feasible"].any()
    md = (out / "benchmark.md").read_text()
    assert "paper: Delta 0.2 (smallest P_fail 0.3364)" in md
    for name in ("benchmark.csv", "regret_violation.png", "regret_steps.png"):
        assert (out / name).exists()


@pytest.mark.parametrize(
    "change, message",
    [
        ({"methods": ["fixed-eta", "magic"]}, "methods.1"),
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
    runs = B.fixed_eta_runs(load_experiment(PAPER_GRID), suite, int(row["seed"]))
    policy = runs.policies[list(runs.etas).index(row["eta"])]
    np.save(tmp_path / "policy.npy", policy)
    _, ev = evaluate(PAPER_GRID, str(tmp_path / "policy.npy"), "exact", tmp_path / "ev")
    assert ev["p_fail_exact_uncapped"].iloc[0] == pytest.approx(row["p_fail"], abs=1e-12)
    assert ev["travel_return_exact"].iloc[0] == pytest.approx(row["travel_return"], abs=1e-12)
    assert row["j_star"] - ev["travel_return_exact"].iloc[0] == pytest.approx(row["regret"], abs=1e-12)
