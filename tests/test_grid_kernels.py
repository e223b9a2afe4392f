"""Grid kernels against tests/naive.py on the same random draws, and their determinism."""

import numba
import numpy as np
import pytest

from riskrl.algorithms.common import RewardSpec, TDSpec, TrainSpec
from riskrl.algorithms.mc import mc_grid
from riskrl.algorithms.q_learning import q_learning
from riskrl.algorithms.schedules import schedule_values
from riskrl.algorithms.td import td_grid
from riskrl.base import rng
from riskrl.base.config import Schedule, validate
from riskrl.envs.grid import GridModel, build_grid, kernel_model
from riskrl.worlds import Runs, world_of
from riskrl.worlds.risk import estimate_risk
from riskrl.worlds.training import runs_of, train
from tests import naive
from tests.conftest import grid_raw

MASTER = 11


@pytest.fixture
def model(paper_grid):
    return build_grid(paper_grid.env)[0]


def _model_variant(model: GridModel, variant: str) -> GridModel:
    """The paper grid as built (one slip row shared by every (s, a): the kernels' 1-D cdf path),
    with slip probabilities that differ by state (the (S, A, 3) table path), or with two
    successors only (padded by kernel_model)."""
    if variant == "varied":
        prob = model.prob.copy()
        prob[::3] = [0.8, 0.15, 0.05]
        cdf = np.cumsum(prob, axis=2)
        cdf[:, :, -1] = 1.0
        return model._replace(prob=prob, cdf=cdf)
    if variant == "two":
        prob = np.broadcast_to([0.9, 0.1], model.prob.shape[:2] + (2,)).copy()
        return model._replace(
            next_state=model.next_state[:, :, :2].copy(), prob=prob, cdf=np.cumsum(prob, axis=2)
        )
    return model


@pytest.fixture(params=["paper", "varied", "two"])
def variant_model(request, model):
    return _model_variant(model, request.param)


def test_kernel_model_shapes(model):
    assert kernel_model(model).cdf.shape == (3,)
    assert kernel_model(_model_variant(model, "varied")).cdf.shape == model.cdf.shape
    two = kernel_model(_model_variant(model, "two"))
    assert two.next_state.shape == model.next_state.shape and two.cdf.shape == (3,)
    np.testing.assert_array_equal(two.next_state[:, :, 2], two.next_state[:, :, 1])
    for bad in (
        model._replace(next_state=model.next_state[:, :3]),
        model._replace(next_state=np.tile(model.next_state, 2)),
    ):
        with pytest.raises(ValueError, match="grid kernels take 4 actions"):
            kernel_model(bad)


def test_q_learning_matches_reference(variant_model):
    model = variant_model
    episodes, every, max_steps = 300, 50, 200
    values = schedule_values(Schedule(type="harmonic", every=every), episodes)
    etas = np.array([15.0, 50.0])
    streams = Runs(etas, np.array([0, 1])).streams(MASTER, rng.PHASE_TRAIN)
    settings = TrainSpec(gamma=1.0, max_steps=max_steps, log_every=every)
    q, log = q_learning(model, RewardSpec(1.0, 5.0), np.repeat(etas, 2), values, values, settings, streams)
    for r, (eta, seed) in enumerate([(15.0, 0), (15.0, 1), (50.0, 0), (50.0, 1)]):
        gen = naive.generator(MASTER, seed, rng.PHASE_TRAIN)
        q_ref, episodes_ref = naive.q_learning(model, 1.0, 5.0, 1.0, eta, values, values, max_steps, gen)
        np.testing.assert_array_equal(q[r], q_ref)
        outcomes = np.array([e[0] for e in episodes_ref]).reshape(-1, every)
        for o in range(3):
            np.testing.assert_array_equal(log.counts[r, :, o], (outcomes == o).sum(axis=1))
        np.testing.assert_array_equal(
            log.steps[r], np.array([e[1] for e in episodes_ref]).reshape(-1, every).sum(1)
        )
        np.testing.assert_allclose(
            log.ret[r], np.array([e[2] for e in episodes_ref]).reshape(-1, every).sum(1)
        )
    assert np.any(q[0] != q[2])  # eta matters


@pytest.mark.parametrize("timeout_fail", [True, False])
def test_td_matches_reference(variant_model, timeout_fail):
    model = variant_model
    # Bit-for-bit against the reference only: these random policies fail at once (~1 step per
    # episode), so the cap is hardly ever hit; test_td_timeout_modes_estimate_the_exact_values
    # exercises both timeout modes in a world whose P_timeout is 0.36.
    policy = np.random.default_rng(0).integers(0, 4, size=(2, model.kind.size))
    alpha = schedule_values(Schedule(type="harmonic", every=100), 500)
    max_steps = 7
    streams = rng.stream_states(MASTER, [0, 1], rng.PHASE_TD)
    v, trace, steps = td_grid(model, policy, alpha, TDSpec(max_steps, timeout_fail, 100), streams)
    for r in range(2):
        gen = naive.generator(MASTER, r, rng.PHASE_TD)
        v_ref, trace_ref = naive.td0(model, policy[r], alpha, max_steps, timeout_fail, gen)
        np.testing.assert_array_equal(v[r], v_ref)
        np.testing.assert_array_equal(trace[r], np.array(trace_ref)[99::100])
    assert steps >= 1000  # at least one step per episode


def test_mc_matches_reference(variant_model):
    model = variant_model
    policy = np.random.default_rng(1).integers(0, 4, size=(2, model.kind.size))
    streams = rng.stream_states(MASTER, [0, 1], rng.PHASE_MC)
    out = mc_grid(model, policy, RewardSpec(1.0, 5.0), 400, 9, streams)
    for r in range(2):
        counts, steps = naive.monte_carlo(model, policy[r], 400, 9, naive.generator(MASTER, r, rng.PHASE_MC))
        np.testing.assert_array_equal(out.counts[r], counts)
        assert out.steps[r] == steps
    travel = -1.0 * out.steps + 5.0 * out.counts[:, 0]
    np.testing.assert_allclose(out.travel[:, 0], travel)


# A one-row corridor: unsafe | . S . | goal. The policy N walks into the map's top edge (a
# move off the map is clamped, so the agent stays put with p = 0.8) and slips NW / NE, i.e. one
# cell W or E, with 0.1 each: a symmetric random walk that is still running at the 20-step cap
# with probability 0.361. Exact values (exact.grid): P(unsafe within 20) = 0.3196,
# P_timeout = 0.3609, uncapped P_fail = 0.5 (gambler's ruin from the middle).
WALK = "#.S.G"


def _walk_experiment(timeout: str):
    raw = grid_raw(WALK, seed=4)
    raw["env"]["success_prob"] = 0.8
    raw["risk"] = {
        "episodes": 20_000,
        "max_steps": 20,
        "timeout": timeout,
        "mc_episodes": 20_000,
        "log_every": 100,
        "schedule": {"type": "harmonic", "every": 100},
    }
    return validate(raw, "walk")


@pytest.mark.parametrize("timeout", ["fail", "exclude"])
def test_td_timeout_modes_estimate_the_exact_values(timeout):
    """TD(0) in a world where the cap binds (P_timeout = 0.361): ``timeout: fail`` estimates
    p_fail_exact + p_timeout_exact (0.680), ``timeout: exclude`` the uncapped P_fail (0.500);
    the three candidate answers (0.320 within the cap, 0.500, 0.680) are 0.18 apart.

    Master seed 4, 8 seeds x 20,000 episodes, alpha = 1/k in block k of 100 episodes (final
    1/200). Measured over 30 master seeds: per-seed sd ~0.015, sd of the 8-seed mean 0.005 /
    0.006. Tolerance: the mean within 0.03 of the exact value (5 sd), every seed within 0.08.
    Monte Carlo (20,000 episodes per seed, pooled: sd 0.0012) within 0.006 of the exact P_fail and
    P_timeout within the cap. Also bit for bit against tests/naive.py on the same draws.
    """
    exp = _walk_experiment(timeout)
    world = world_of(exp)
    runs = Runs(np.array([10.0]), np.arange(8))
    policy = np.zeros((runs.n, world.model.kind.size), dtype=np.int64)  # N everywhere
    risk = estimate_risk(world, runs, policy, ["td", "mc", "exact"])
    exact = {k: v[0] for k, v in risk.exact.items()}
    assert exact["p_fail_exact"] == pytest.approx(0.3196, abs=1e-4)
    assert exact["p_timeout_exact"] == pytest.approx(0.3609, abs=1e-4)
    assert exact["p_fail_exact_uncapped"] == pytest.approx(0.5, abs=1e-12)
    target = (
        exact["p_fail_exact"] + exact["p_timeout_exact"]
        if timeout == "fail"
        else exact["p_fail_exact_uncapped"]
    )
    assert abs(risk.p_fail_td.mean() - target) <= 0.03, (risk.p_fail_td, target)
    assert np.all(np.abs(risk.p_fail_td - target) <= 0.08), (risk.p_fail_td, target)
    mc = risk.mc_table()
    n = mc["mc_episodes"].sum()
    assert abs((mc["p_fail_mc"] * mc["mc_episodes"]).sum() / n - exact["p_fail_exact"]) <= 0.006
    assert abs((mc["p_timeout_mc"] * mc["mc_episodes"]).sum() / n - exact["p_timeout_exact"]) <= 0.006
    # The kernel's step at the cap, against the reference on the same draws (500 episodes).
    alpha = schedule_values(exp.risk.schedule, 500)
    streams = rng.stream_states(MASTER, [0], rng.PHASE_TD)
    settings = TDSpec(exp.risk.max_steps, timeout == "fail", 100)
    v, trace, steps = td_grid(world.model, policy[:1], alpha, settings, streams)
    v_ref, trace_ref = naive.td0(
        world.model,
        policy[0],
        alpha,
        exp.risk.max_steps,
        timeout == "fail",
        naive.generator(MASTER, 0, rng.PHASE_TD),
    )
    np.testing.assert_array_equal(v[0], v_ref)
    np.testing.assert_array_equal(trace[0], np.array(trace_ref)[99::100])
    assert steps > 500 * 10  # ~14 steps per episode (measured 6,939): the walk runs to the cap often


def _train_and_risk(exp, seeds=None):
    res = train(world_of(exp), runs_of(world_of(exp).exp, seeds))
    risk = estimate_risk(world_of(exp), res.runs, res.policy, ["td", "mc"])
    return res, risk


def test_same_results_on_1_and_2_threads(paper_grid):
    exp = paper_grid.model_copy(
        update={
            "train": paper_grid.train.model_copy(update={"episodes": 3000, "seeds": 4}),
            "risk": paper_grid.risk.model_copy(update={"episodes": 2000, "mc_episodes": 2000}),
        }
    )
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a, ra = _train_and_risk(exp)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        b, rb = _train_and_risk(exp)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(a.params, b.params)
    np.testing.assert_array_equal(a.log.counts, b.log.counts)
    np.testing.assert_array_equal(ra.td_trace, rb.td_trace)
    np.testing.assert_array_equal(ra.mc.counts, rb.mc.counts)


def test_seed_alone_equals_seed_inside_a_larger_run(paper_grid):
    exp = paper_grid.model_copy(
        update={
            "train": paper_grid.train.model_copy(update={"episodes": 2000, "seeds": 10}),
            "risk": paper_grid.risk.model_copy(update={"episodes": 1000, "mc_episodes": 1000}),
        }
    )
    full, rfull = _train_and_risk(exp)
    part, rpart = _train_and_risk(exp, seeds=np.arange(3))
    n = len(exp.rewards.eta)
    idx = np.concatenate([np.arange(3) + 10 * e for e in range(n)])
    np.testing.assert_array_equal(full.params[idx], part.params)
    np.testing.assert_array_equal(full.log.q_start[idx], part.log.q_start)
    np.testing.assert_array_equal(rfull.td_trace[idx], rpart.td_trace)
    np.testing.assert_array_equal(rfull.mc.counts[idx], rpart.mc.counts)


def test_seed_alone_equals_seed_among_1000_seeds(paper_grid):
    """The README's "alone or among 1,000 seeds": the paper grid, both etas, 1,000 seeds x 200
    training episodes, 100 TD(0) and 100 MC episodes (cheap: ~1 s); seeds 0, 1, 537 and 999 run
    alone give bit-identical Q tables, logs, TD traces and MC counts."""
    exp = paper_grid.model_copy(
        update={
            "train": paper_grid.train.model_copy(
                update={"episodes": 200, "seeds": 1000, "schedule": Schedule(type="harmonic", every=20)}
            ),
            "risk": paper_grid.risk.model_copy(update={"episodes": 100, "mc_episodes": 100}),
        }
    )
    full, rfull = _train_and_risk(exp)
    assert full.runs.n == 2000
    n = len(exp.rewards.eta)
    for seed in (0, 1, 537, 999):
        alone, ralone = _train_and_risk(exp, seeds=np.array([seed]))
        idx = seed + 1000 * np.arange(n)
        np.testing.assert_array_equal(full.params[idx], alone.params)
        np.testing.assert_array_equal(full.log.counts[idx], alone.log.counts)
        np.testing.assert_array_equal(full.log.q_start[idx], alone.log.q_start)
        np.testing.assert_array_equal(rfull.td_trace[idx], ralone.td_trace)
        np.testing.assert_array_equal(rfull.mc.counts[idx], ralone.mc.counts)
    assert len({full.params[r].tobytes() for r in range(0, 1000, 100)}) == 10  # seeds differ


def test_logs_are_written_inside_parallel_kernels(model):
    """Guards the Numba NamedTuple-in-prange pitfall (docs/DEVELOPING.md): logs must not be 0."""
    values = schedule_values(Schedule(type="constant", value=0.5), 100)
    streams = rng.stream_states(0, range(4), 0)
    settings = TrainSpec(gamma=1.0, max_steps=100, log_every=10)
    q, log = q_learning(model, RewardSpec(1.0, 5.0), np.full(4, 15.0), values, values, settings, streams)
    assert log.counts.sum() == 400
    assert np.all(log.q_start[:, -1] == q[:, model.start])
    assert np.any(log.q_start != 0)


def test_kernel_specs_are_typed_once_and_checked():
    """The wrappers pass their settings through typed(): one cached specialisation per kernel
    whatever scalar types the caller used, and a zero step cap or log interval is refused."""
    typed = TrainSpec(np.float32(1), np.int32(5), 2.0, 3).typed()
    assert [type(x) for x in typed] == [float, int, int, float] and typed == (1.0, 5, 2, 3.0)
    td = TDSpec(np.int64(7), np.bool_(True), 10).typed()
    assert [type(x) for x in td] == [int, bool, int, float] and td.max_weight == np.inf
    assert [type(x) for x in RewardSpec(1, np.float32(5)).typed()] == [float, float]
    for bad in (TrainSpec(1.0, 0, 10), TDSpec(10, True, 0)):
        with pytest.raises(ValueError, match="must be >= 1"):
            bad.typed()
