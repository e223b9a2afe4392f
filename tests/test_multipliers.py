"""Online multipliers: the chunked learner is the plain kernel when eta is held, the updates
are rlpyt's / OmniSafe's formulas, and on the paper grid eta lands near the LP's eta*."""

from __future__ import annotations

import numpy as np
import pytest

from riskrl.algorithms.common import RewardSpec, TrainSpec
from riskrl.algorithms.multipliers import MultiplierSpec, initial_state, q_learning_online, update
from riskrl.algorithms.q_learning import q_learning
from riskrl.algorithms.schedules import schedule_values
from riskrl.base import rng
from riskrl.base.config import load_experiment
from riskrl.exact.constrained import solve_constrained
from riskrl.exact.grid import evaluate_policy
from riskrl.worlds import world_of
from tests.conftest import PAPER_GRID


def _setup(episodes: int, seeds: int):
    exp = load_experiment(PAPER_GRID, [f"train.episodes={episodes}"])
    world = world_of(exp)
    values = schedule_values(exp.train.schedule, episodes)
    streams = rng.stream_states(0, np.arange(seeds), rng.PHASE_TRAIN)
    return exp, world, values, RewardSpec.from_config(exp.rewards), TrainSpec.from_config(exp.train), streams


@pytest.mark.parametrize("update_every", [100, 1000])
def test_chunked_learner_with_a_fixed_eta_is_the_kernel(update_every):
    """lr = 0 from eta_init = 15: every chunk boundary is invisible, bit for bit."""
    exp, world, values, rewards, settings, streams = _setup(5000, 3)
    spec = MultiplierSpec(method="dual", lr=0.0, eta_init=15.0, update_every=update_every)
    online = q_learning_online(world.model, rewards, np.full(3, 0.4), values, values, settings, spec, streams)
    q, log = q_learning(world.model, rewards, np.full(3, 15.0), values, values, settings, streams)
    np.testing.assert_array_equal(online.params, q)
    for a, b in zip(online.log, log, strict=True):
        np.testing.assert_array_equal(a, b)
    assert (online.eta == 15.0).all() and online.eta.shape == (3, 5000 // update_every)


def test_updates_follow_the_published_rules():
    """Dual: one clipped step. PID: rlpyt's cppo_pid recursion, written out independently."""
    dual = MultiplierSpec(method="dual", lr=10.0, eta_max=3.0)
    s = update(dual, initial_state(dual, 2), np.array([0.5, 0.1]), np.array([0.4, 0.4]))
    np.testing.assert_allclose(s.eta, [1.0, 0.0])  # 0 + 10 * 0.1; 0 + 10 * (-0.3) clipped at 0
    s = update(dual, s, np.array([0.9, 0.1]), np.array([0.4, 0.4]))
    np.testing.assert_allclose(s.eta, [3.0, 0.0])  # clipped at eta_max
    pid = MultiplierSpec(method="pid", kp=2.0, ki=0.5, kd=3.0, ema=0.9, d_delay=2, eta_max=100.0)
    costs = [0.9, 0.2, 0.6, 0.7, 0.1]
    state = initial_state(pid, 1)
    i_term, p_ema, c_ema, delayed = 0.0, 0.0, 0.0, []
    for c in costs:
        state = update(pid, state, np.array([c]), np.array([0.4]))
        e = c - 0.4
        i_term = max(0.0, i_term + 0.5 * e)
        p_ema = 0.9 * p_ema + 0.1 * e
        c_ema = 0.9 * c_ema + 0.1 * c
        delayed.append(c_ema)
        d_term = max(0.0, c_ema - delayed[-3] if len(delayed) >= 3 else c_ema - delayed[0])
        expected = min(100.0, max(0.0, 2.0 * p_ema + i_term + 3.0 * d_term))
        assert state.eta[0] == pytest.approx(expected, abs=1e-12)


def _optimum_routes(world, delta: float) -> tuple[float, float]:
    """The exact P_fail of the two deterministic policies the LP optimum mixes (its one
    randomised state set to each of its actions), safer first."""
    sol = solve_constrained(world.model, 1.0, 5.0, delta)
    assert len(sol.randomized_states) == 1
    (s,) = sol.randomized_states
    base = np.argmax(sol.policy, axis=1)
    p = []
    for a in np.flatnonzero(sol.policy[s] > 0):
        pure = base.copy()
        pure[s] = a
        p.append(float(evaluate_policy(world.model, pure).p_fail[world.model.start]))
    return min(p), max(p)


# The README's online table at Delta 0.40: eta at the end (mean, sd), mixture P_fail, feasible.
README_ONLINE_040 = {"dual": (21.02, 4.04, 0.338, 10), "pid": (18.06, 5.21, 0.364, 8)}


@pytest.mark.parametrize("method", ["dual", "pid"])
def test_eta_converges_near_the_lp_multiplier(method):
    """Paper grid, Delta = 0.40, 10 seeds (master seed 0) x 100,000 episodes, the defaults.

    The LP's eta* is 26.51 and its optimum mixes two routes, exact P_fail 0.342 and 0.461
    (computed here from the LP's policy); the world's smallest P_fail is 0.336. Sized from the
    observed spread, in at least 7 of 10 seeds each: the eta of the last update within
    [eta*/2, 2 eta*]; the exact P_fail of the uniform mixture of the last 20 greedy policies no
    riskier than the optimum's riskier route (+0.005), so within 0.066 of Delta; and that
    mixture feasible (P_fail <= Delta). That is all the test claims. The mixture does not recover
    the optimum's mix: measured, dual ascent's last 20 greedy policies are a safe route in all
    10 seeds (mixture 0.337-0.340: once safe, the cost is just below Delta, eta falls ~0.2 per
    update and the risky route's Q values, seen only by exploration at epsilon 0.01, lag behind);
    PID's mixture mixes the routes in 3 of 10 seeds (0.383-0.437).
    """
    exp, world, values, rewards, settings, streams = _setup(100_000, 10)
    star = solve_constrained(world.model, 1.0, 5.0, 0.40).eta_dual
    assert star == pytest.approx(26.51, abs=0.01)
    safe, risky = _optimum_routes(world, 0.40)
    assert safe == pytest.approx(0.3416, abs=1e-4) and risky == pytest.approx(0.4608, abs=1e-4)
    res = q_learning_online(
        world.model,
        rewards,
        np.full(10, 0.4),
        values,
        values,
        settings,
        MultiplierSpec(method=method),
        streams,
    )
    final = res.eta[:, -1]
    assert ((final >= star / 2) & (final <= 2 * star)).sum() >= 7, final
    mix = np.array([world.exact_values(res.snapshots[r])["p_fail_exact_uncapped"].mean() for r in range(10)])
    # Feasible (mix <= Delta) implies "no riskier than the risky route + 0.005" (0.466), so that
    # bound is not asserted on its own; instead the README table's numbers (deterministic, master
    # seed 0, at its rounding): dual 21.02 +- 4.04, mixture 0.338, 10 of 10 feasible; pid
    # 18.06 +- 5.21, mixture 0.364, 8 of 10.
    eta_mean, eta_sd, p_mix, feasible = README_ONLINE_040[method]
    assert (round(float(final.mean()), 2), round(float(final.std(ddof=1)), 2)) == (eta_mean, eta_sd), final
    assert round(float(mix.mean()), 3) == p_mix, mix
    assert (mix <= 0.4).sum() == feasible, mix


def test_a_greedy_cost_is_the_tracked_value_not_the_training_episodes():
    """constraint.cost: greedy (MultiplierSpec.greedy_cost): the update's cost is track's value
    of each chunk's greedy policy. With track = 0.9 everywhere, dual ascent (lr 2, Delta 0.4,
    eta_init 5) must climb exactly 2 * (0.9 - 0.4) = 1.0 per update: eta_k = 5 + k, whatever
    the training episodes did; fail_frac still logs the training episodes' failure fraction
    (the same as without greedy_cost in the first chunk). Without track: refused. Fails if the
    cost is still the training fraction, or the tracked value is used one chunk late."""
    exp, world, values, rewards, settings, streams = _setup(3000, 2)
    spec = MultiplierSpec(method="dual", lr=2.0, eta_init=5.0, update_every=500, greedy_cost=True)
    track = lambda policy, k: np.full(len(policy), 0.9)  # noqa: E731
    delta = np.full(2, 0.4)
    res = q_learning_online(world.model, rewards, delta, values, values, settings, spec, streams, track)
    np.testing.assert_allclose(res.eta, np.tile(5.0 + np.arange(6), (2, 1)), rtol=0, atol=1e-12)
    assert res.final_eta == pytest.approx([11.0, 11.0])
    plain = q_learning_online(
        world.model, rewards, delta, values, values, settings, spec._replace(greedy_cost=False), streams
    )
    np.testing.assert_array_equal(res.fail_frac[:, 0], plain.fail_frac[:, 0])
    assert not np.allclose(plain.eta, res.eta)
    with pytest.raises(ValueError, match="greedy_cost needs track"):
        q_learning_online(world.model, rewards, delta, values, values, settings, spec, streams)
