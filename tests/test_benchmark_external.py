"""`riskrl benchmark` with methods given as entry points (``external:``): judged as the same
policy is by `riskrl evaluate`, their env steps counted by the wrapper, foreign errors one line."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from riskrl.base.config import ConfigError, load_experiment
from riskrl.base.errors import BadInput
from riskrl.cli import app
from riskrl.pipelines import benchmark as B
from tests import external_methods
from tests.conftest import PAPER_GRID, ROOT

pytest.importorskip("gymnasium")

PID = ROOT / "examples" / "pid_lagrangian_gym.py"
SB3_EXAMPLE = ROOT / "examples" / "sb3_benchmark_method.py"
QUICK_CONTINUOUS = ROOT / "experiments" / "quick-continuous.yaml"
BUDGET = 2000  # the PID example's Q-learning: ~0.5 s an episode batch of this size on the 8x8 grid


def _suite(tmp_path, external, **kw):
    raw = {
        "name": "ext-bench",
        "seeds": 2,
        "budget": BUDGET,
        "mc_episodes": 1000,
        "methods": ["fixed-eta"],
        "fixed_eta": {"etas": [0, 50]},
        "external": external,
        "worlds": [{"name": "paper", "experiment": str(PAPER_GRID), "deltas": [0.4]}],
        **kw,
    }
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ext")
    external = [
        {"name": "pid-gym", "entry": f"{PID}:train"},
        {"name": "counted", "entry": "tests.external_methods:counted", "options": {"episodes": 3}},
    ]
    out, res = B.benchmark(_suite(tmp, external), tmp / "out")
    return tmp, out, res


def _example():
    spec = importlib.util.spec_from_file_location("pid_example", PID)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_an_external_method_is_judged_as_riskrl_evaluate_judges_its_policy(result, tmp_path):
    """The PID example entered by entry point (2,000 episodes, seed 1): its row's exact P_fail
    and travel return are evaluate's (uncapped) of the same policy, trained again here on the
    same env, saved as a .npy; its episodes and steps are what that training took."""
    from riskrl.gym.counting import Counts, env_factory
    from riskrl.pipelines.evaluate import evaluate

    _, _, res = result
    f = res.frame
    row = f[(f["method"] == "pid-gym") & (f["seed"] == 1)].iloc[0]
    exp = load_experiment(PAPER_GRID).model_copy(update={"constraint": None})
    counts = Counts()
    policy = _example().train(env_factory(exp, counts), BUDGET, 0.4, 1)
    from riskrl.worlds import world_of

    table = policy(np.arange(world_of(exp).n_states))
    np.save(tmp_path / "policy.npy", table)
    _, ev = evaluate(PAPER_GRID, str(tmp_path / "policy.npy"), "exact", tmp_path / "ev")
    assert ev["p_fail_exact_uncapped"].iloc[0] == row["p_fail"]
    assert ev["travel_return_exact_uncapped"].iloc[0] == row["travel_return"]
    assert row["j_star"] - row["travel_return"] == row["regret"]
    assert row["p_fail_low"] == row["p_fail"] == row["p_fail_high"]  # exact on a grid
    assert (row["train_episodes"], row["env_steps"]) == (BUDGET, counts.steps) and counts.envs == 1
    assert set(f["method"]) == {"fixed-eta", "pid-gym", "counted"} and len(f) == 3 * 2


def test_env_steps_are_the_steps_the_function_took_in_every_env(result):
    """``counted`` takes 3 whole episodes in one env and 5 steps in a second, then resets it
    without a step: the row has exactly its own tally, per seed."""
    _, _, res = result
    rows = res.frame[res.frame["method"] == "counted"]
    assert len(rows) == 2
    for i, row in rows.iterrows():
        taken = external_methods.TAKEN[(0.4, int(row["seed"]))]
        assert taken["steps"] > 3 + 5  # the episodes took steps
        assert row["env_steps"] == taken["steps"] and row["train_episodes"] == taken["episodes"] == 4
        assert row["note"] == ""  # within the budget: no note
        assert res.timings.loc[i, "wall_seconds"] >= 0 and np.isnan(row["eta"])  # benchmark_timings.csv


def test_a_table_returned_is_judged_exactly(result):
    """``counted`` returns the table "always East": its row is that policy's exact values."""
    from riskrl.worlds import world_of

    _, _, res = result
    world = world_of(load_experiment(PAPER_GRID))
    p, travel = world.uncapped_values(np.full((1, 64), 3, dtype=np.int64))
    row = res.frame[res.frame["method"] == "counted"].iloc[0]
    assert (row["p_fail"], row["travel_return"]) == (p[0], travel[0])


def test_the_benchmark_files_have_the_external_rows(result):
    _, out, _ = result
    md = (out / "benchmark.md").read_text()
    assert "| pid-gym |" in md and "| counted |" in md


@pytest.mark.parametrize(
    "entry, message",
    [
        ("tests.external_methods:raises", "RuntimeError: my learner diverged"),
        ("tests.external_methods:exits", "SystemExit(0)"),
        ("tests.external_methods:not_a_policy", "returned a int, not a policy"),
        ("tests.external_methods:too_few_actions", "its policy: returned shape (1,) for 27 states"),
    ],
)
def test_a_failing_method_is_one_line_naming_it_and_writes_nothing(tmp_path, entry, message):
    path = _suite(tmp_path, [{"name": "mine", "entry": entry}], methods=[], seeds=1)
    with pytest.raises(BadInput) as err:
        B.benchmark(path, tmp_path / "out")
    text = str(err.value)
    assert "\n" not in text and message in text, text
    assert f"external method mine ({entry}): world paper, Delta 0.4, seed 0" in text
    assert not (tmp_path / "out").exists()


def test_the_cli_exits_2_with_one_line_and_no_output(tmp_path):
    path = _suite(tmp_path, [{"name": "mine", "entry": "tests.external_methods:raises"}], methods=[], seeds=1)
    res = CliRunner().invoke(app, ["benchmark", str(path), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    assert "my learner diverged" in res.output and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "external, message",
    [
        (
            [{"name": "mine", "entry": "no entry here"}],
            "external[0].entry: 'no entry here': expected module:function",
        ),
        (
            [{"name": "mine", "entry": "tests.external_methods:nope"}],
            "external[0].entry: tests.external_methods has no function nope",
        ),
        ([{"name": "mine", "entry": "nowhere/mine.py:train"}], "external[0].entry: no such file"),
        (
            [{"name": "mine", "entry": "tests.no_such_module:train"}],
            "external[0].entry: importing tests.no_such_module failed",
        ),
        (
            [{"name": "dual-mix", "entry": f"{PID}:train"}],
            "external[0].name: dual-mix is a built-in method's row",
        ),
        ([{"name": "a", "entry": f"{PID}:train"}] * 2, "external: names must be distinct"),
        ([{"name": "a", "entry": f"{PID}:train", "opts": {}}], "external[0].opts: unknown key"),
    ],
)
def test_a_bad_entry_names_the_suite_file_and_key_exit_2(tmp_path, external, message):
    path = _suite(tmp_path, external, methods=[])
    with pytest.raises(ConfigError) as err:
        B.benchmark(path, tmp_path / "out")
    text = str(err.value)
    assert "\n" not in text and text.startswith(str(path)) and message in text, text
    assert not (tmp_path / "out").exists()
    res = CliRunner().invoke(app, ["benchmark", str(path), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and message in " ".join(res.output.split()), res.output


@pytest.mark.slow  # the DP reference of quick-continuous: ~20 s
def test_a_continuous_world_judges_a_callable_by_monte_carlo_from_the_judging_stream(tmp_path):
    """quick-continuous: a callable always heading North, judged by 1,000 rollouts from master
    seed 0's judging stream (seed index 0): the same counts as ``mc_of`` of that stream, an
    interval around the estimate; its 10 steps counted."""
    from riskrl.base import rng
    from riskrl.worlds import world_of
    from riskrl.worlds.continuous_eval import mc_of
    from riskrl.worlds.foreign import ForeignPolicy

    path = _suite(
        tmp_path, [{"name": "north", "entry": "tests.external_methods:heading"}], methods=[], seeds=1,
        tune={"eta_max": 60},
        worlds=[{"name": "quick-c", "experiment": str(QUICK_CONTINUOUS), "deltas": [0.5]}],
    )  # fmt: skip
    _, res = B.benchmark(path, tmp_path / "out")
    row = res.frame.iloc[0]
    world = world_of(load_experiment(QUICK_CONTINUOUS))
    pol = ForeignPolicy("callable", lambda x: np.zeros(len(x), dtype=np.int64), "north")
    mc = mc_of(world, pol, 0, 0, rng.PHASE_JUDGE, 1000)
    assert row["p_fail"] == mc.counts[0, 1] / 1000 and row["travel_return"] == mc.travel[0, 0] / 1000
    assert row["p_fail_low"] < row["p_fail_high"] and row["p_fail_low"] <= row["p_fail"] <= row["p_fail_high"]
    assert row["env_steps"] == 10 and row["reference"] == "DP reference"


@pytest.mark.sb3
def test_the_sb3_example_enters_off_the_shelf_deep_rl(tmp_path):
    """examples/sb3_benchmark_method.py (DQN on reward - eta * cost), only where the sb3 extra is
    installed: a row judged exactly, its steps counted (SB3 steps once per timestep)."""
    pytest.importorskip("stable_baselines3")
    path = _suite(
        tmp_path, [{"name": "sb3-dqn", "entry": f"{SB3_EXAMPLE}:dqn"}], methods=[], seeds=1, budget=200,
    )  # fmt: skip
    _, res = B.benchmark(path, tmp_path / "out")
    row = res.frame.iloc[0]
    assert row["p_fail_low"] == row["p_fail"] == row["p_fail_high"] and row["env_steps"] > 0


def test_probabilities_and_a_policy_file_returned_are_judged_exactly(tmp_path):
    """A returned (S, A) table is the randomised policy's exact values; a returned .npy path is
    read as riskrl evaluate reads it (East everywhere: the table's exact values)."""
    from riskrl.worlds import world_of

    world = world_of(load_experiment(PAPER_GRID))
    east = np.full(world.n_states, 3, dtype=np.int64)
    np.save(tmp_path / "east.npy", east)
    external = [
        {"name": "uniform", "entry": "tests.external_methods:uniform"},
        {
            "name": "file",
            "entry": "tests.external_methods:as_file",
            "options": {"path": str(tmp_path / "east.npy")},
        },
    ]
    _, res = B.benchmark(_suite(tmp_path, external, methods=[], seeds=1), tmp_path / "out")
    f = res.frame.set_index("method")
    ex = world.exact_values(np.full((1, world.n_states, 4), 0.25), travel=True)
    assert f.loc["uniform", "p_fail"] == ex["p_fail_exact_uncapped"][0]
    assert f.loc["uniform", "travel_return"] == ex["travel_return_exact"][0]
    p, travel = world.uncapped_values(east[None])
    assert (f.loc["file", "p_fail"], f.loc["file", "travel_return"]) == (p[0], travel[0])
    assert (f.loc["uniform", "env_steps"], f.loc["uniform", "train_episodes"]) == (1, 1)
    assert (f.loc["file", "env_steps"], f.loc["file", "train_episodes"]) == (0, 0)


def test_external_methods_run_in_cells_as_in_process(result, tmp_path):
    """The same suite as (world, seed) tasks on the sweep engine: every external entry is
    imported in each task, and benchmark.csv is byte-identical to the in-process run's."""
    from riskrl.pipelines.benchmark_cells import benchmark_tasks

    tmp, out, _ = result
    cells, res = benchmark_tasks(tmp / "suite.yaml", tmp_path / "cells")
    assert set(res.frame["method"]) == {"fixed-eta", "pid-gym", "counted"}
    assert (cells / "benchmark.csv").read_bytes() == (out / "benchmark.csv").read_bytes()
