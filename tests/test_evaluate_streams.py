"""`riskrl evaluate`'s random streams: without --seed each policy's own (seed index
``base.rng.content_seed`` of the SHA-256 of what it does), with --seed J seed J's, as before;
and the Wilson coverage that was lost when every policy of one route got the same draw."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from riskrl.base import rng as rngmod
from riskrl.base.config import load_experiment
from riskrl.base.errors import BadInput
from riskrl.cli import app
from riskrl.envs.grid import CELL_SAFE
from riskrl.exact.breakpoints import optimal_policy
from riskrl.exact.grid import reachable
from riskrl.pipelines.evaluate import with_streams
from riskrl.worlds import world_of
from riskrl.worlds.foreign import ForeignPolicy, Selection
from riskrl.worlds.runs import mc_table
from tests.conftest import PAPER_GRID

cli = CliRunner()
EPISODES = 2000
MC = ["--set", f"risk.mc_episodes={EPISODES}"]


def invoke(*args):
    return cli.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def west():
    """The paper grid's optimal policy at eta 15 (the West route, exact P_fail 0.46083 within
    the cap) and its 20 safe cells the route never visits: any actions there give another
    policy table with the same behaviour and the same exact values."""
    exp = load_experiment(PAPER_GRID)
    world = world_of(exp)
    m = world.model
    policy, _ = optimal_policy(m, exp.rewards.step_cost, exp.rewards.goal_reward, 15.0)
    free = np.flatnonzero((m.kind == CELL_SAFE) & ~reachable(m, policy))
    assert free.size == 20
    return world, policy, free


def variant(west, seed: int) -> np.ndarray:
    _, policy, free = west
    out = policy.copy()
    out[free] = np.random.default_rng(seed).integers(0, 4, free.size)
    return out


def _row(out):
    return pd.read_csv(out / "evaluation.csv").iloc[0]


def _as_policy_csv(world, actions: np.ndarray, path, seed: int = 0) -> None:
    """actions as a policy.csv (row, col, action), safe cells in a shuffled order."""
    safe = np.flatnonzero(world.model.kind == CELL_SAFE)
    safe = np.random.default_rng(seed).permutation(safe)
    frame = pd.DataFrame(world.state_columns(safe))
    frame["action"] = np.asarray(world.action_names)[actions[safe]]
    frame.to_csv(path, index=False)


def test_one_policy_gives_one_output_and_another_policy_other_draws(west, tmp_path):
    world, _, _ = west
    a, b = variant(west, 1), variant(west, 2)
    assert not np.array_equal(a, b)
    np.save(tmp_path / "a.npy", a)
    np.save(tmp_path / "b.npy", b)
    for name, policy in (("a1", "a.npy"), ("a2", "a.npy"), ("b", "b.npy")):
        res = invoke("evaluate", PAPER_GRID, tmp_path / policy, "--out", tmp_path / name, *MC)
        assert res.exit_code == 0, res.output
    # The same file twice: byte-identical outputs.
    for f in ("evaluation.csv", "config.yaml"):
        assert (tmp_path / "a1" / f).read_bytes() == (tmp_path / "a2" / f).read_bytes(), f
    ra, rb = _row(tmp_path / "a1"), _row(tmp_path / "b")
    # Another table with the same behaviour: the same exact values, its own draw.
    assert ra.p_fail_exact == rb.p_fail_exact and ra.travel_return_exact == rb.travel_return_exact
    assert ra.policy_sha256 != rb.policy_sha256 and ra.stream_seed != rb.stream_seed
    assert ra.steps_mc != rb.steps_mc  # 2,000 episodes of ~5 steps: equal totals by chance ~1%
    assert ra.stream_seed == rngmod.content_seed(bytes.fromhex(ra.policy_sha256)) >= rngmod.CONTENT_SEEDS
    assert (
        "random streams: the policy's own (SHA-256 "
        in invoke("evaluate", PAPER_GRID, tmp_path / "a.npy", "--out", tmp_path / "a3", *MC).output
    )
    # The policy's content, not its file: the same table as a policy.csv, rows shuffled.
    _as_policy_csv(world, a, tmp_path / "a.csv")
    res = invoke("evaluate", PAPER_GRID, tmp_path / "a.csv", "--out", tmp_path / "a_csv", *MC)
    assert res.exit_code == 0, res.output
    rc = _row(tmp_path / "a_csv")
    assert rc.policy_sha256 == ra.policy_sha256 and rc.stream_seed == ra.stream_seed
    for col in ("p_fail_mc", "p_fail_mc_low", "p_fail_mc_high", "steps_mc", "travel_return_mc"):
        assert rc[col] == ra[col], col


def test_an_explicit_seed_gives_seed_js_streams_as_before(west, tmp_path):
    """--seed J: the Monte Carlo of seed index J's stream of train.seed (estimate-risk's for a
    run's seed J), the kernel called here directly; two tables of one route then share the draw
    (common random numbers), as every default evaluation did before."""
    world, _, _ = west
    a, b = variant(west, 1), variant(west, 2)
    np.save(tmp_path / "a.npy", a)
    np.save(tmp_path / "b.npy", b)
    master = world.exp.train.seed
    for j in (0, 3):
        want = mc_table(world.mc(a[None], rngmod.stream_states(master, [j], rngmod.PHASE_MC), EPISODES))
        rows = []
        for name in ("a", "b"):
            out = tmp_path / f"{name}{j}"
            res = invoke("evaluate", PAPER_GRID, tmp_path / f"{name}.npy", "--seed", j, "--out", out, *MC)
            assert res.exit_code == 0, res.output
            assert f"random streams: seed {j}'s" in res.output
            rows.append(_row(out))
        for r in rows:
            assert r.stream_seed == j and r.seed == j
            for col in ("p_fail_mc", "p_fail_mc_low", "p_fail_mc_high", "p_timeout_mc", "steps_mc"):
                assert r[col] == want[col][0], col


def test_policies_of_one_route_get_independent_draws_and_95_percent_coverage(west, tmp_path):
    """The client's failure: 100 policy tables of the West route (random actions off the
    route, seeds 0..99), each judged with its default streams (2,000 episodes): the 95% Wilson
    interval covers the exact P_fail 0.46083 in 88..99 of them. Wilson's coverage at p = 0.46,
    n = 2,000 is ~0.95, so the count is ~Binomial(100, 0.95), outside [88, 99] with probability
    ~1%; one shared draw (the old default) covers in 0 or 100 of them."""
    world, policy, _ = west
    p_exact = world.exact_values(policy[None])["p_fail_exact"][0]
    assert p_exact == pytest.approx(0.46083, abs=1e-5)
    world = world_of(load_experiment(PAPER_GRID, [f"risk.mc_episodes={EPISODES}"]))
    covered, draws = 0, set()
    for seed in range(100):
        np.save(tmp_path / "p.npy", variant(west, seed))
        pol = world.foreign.read_policy(str(tmp_path / "p.npy"), Selection())
        drawn, _ = with_streams(world, pol, Selection())
        r = world.foreign.evaluate_policy(drawn, ["mc"])
        covered += bool(r["p_fail_mc_low"] <= p_exact <= r["p_fail_mc_high"])
        draws.add(float(r["p_fail_mc"]))
    assert 88 <= covered <= 99, covered
    assert len(draws) >= 30  # measured: 97 covered, 52 distinct estimates


def test_a_kind_without_a_digest_needs_a_seed(west):
    world, _, _ = west
    pol = ForeignPolicy("opaque", object(), "model.zip")
    with pytest.raises(BadInput, match="policy model.zip: riskrl cannot derive random streams .* --seed"):
        with_streams(world, pol, Selection())
    drawn, stream = with_streams(world, pol, Selection(seed=2))
    assert drawn.seed == 2 and stream == {"policy_sha256": "", "stream_seed": 2}


CALLABLES = """
import numpy as np

def east(states):
    return np.full(len(states), 3)

def also_east(states):  # another name, the same behaviour
    return np.full(len(states), 3)

def north_then_east(states):
    return np.where(states[:, 1] < 0.5, 0, 3)
"""


def test_a_callables_digest_is_its_behaviour(tmp_path, monkeypatch, write_yaml):
    from tests.test_evaluate import CONT

    (tmp_path / "pols.py").write_text(CALLABLES)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    world = world_of(load_experiment(write_yaml(CONT)))
    try:
        digest = {
            name: world.foreign.policy_digest(world.foreign.read_policy(f"pols:{name}", Selection()))
            for name in ("east", "also_east", "north_then_east")
        }
    finally:
        sys.modules.pop("pols", None)
    assert digest["east"] == digest["also_east"] != digest["north_then_east"]
