"""One-step Lagrangian actor-critic for the free heading angle (``env.actions: {type:
continuous}``), many runs in parallel.

Sutton & Barto (2nd ed.), section 13.5, "One-step Actor-Critic (episodic)", line by line:

- the policy is Gaussian over the heading theta, ``pi(theta | s) = N(theta; mu(s), sigma^2)``,
  with a mean linear in the tile features, ``mu(s) = u . x(s)`` (``w[r, 0]``), and a fixed
  ``sigma`` (``ActorCriticSpec.std``, the option ``train.actor_critic.std``);
- the critic is TD(0) on the same features, ``v(s) = v . x(s)`` (``w[r, 1]``);
- the reward is the Lagrangian one SARSA learns from: ``-step_cost`` per step, ``+goal_reward``
  on entering a goal, ``-eta`` on a failure (terminal states have value 0);
- per step: ``delta = R + gamma v(S') - v(S)``; ``v += alpha_v delta x(S)``; ``u += alpha_u I
  delta (theta - mu(S)) / sigma^2 x(S)`` (the gradient of ``log N(theta; mu, sigma^2)`` in u);
  ``I *= gamma``. ``alpha_v`` is the schedule's alpha times ``FeatureSpec.alpha_scale``,
  ``alpha_u`` that times ``ActorCriticSpec.actor_ratio``;
- ``natural`` (default in the config): the actor's factor is ``(theta - mu)`` instead of
  ``(theta - mu) / sigma^2``, the natural gradient of the mean (the inverse Fisher information of
  a Gaussian's mean is sigma^2; Degris, Pilarski & Sutton 2012 scale the mean's update the same
  way). The plain factor's step is ``1 / sigma^2`` times larger: at sigma 0.35 and a failure's
  delta of ~eta = 70 it moved mu by radians per update;
- ``explore`` (exploring starts, Sutton & Barto 5.3): that share of the episodes starts at a
  uniform safe point of the box instead of I. From I alone the sampled headings never reached the
  goal in 20,000 episodes of the paper world (6 runs), so the critic never saw it and failing at
  once was the best the policy knew.

Measured on experiments/quick-continuous-ac.yaml (docs/continuous-results.md, "The
actor-critic"): without both options every run learns to fail at once.

The sampled theta is what the gradient uses; it is wrapped to [-pi, pi) only for the move
(``envs.continuous.move_angle``), never for the update. An episode capped at ``max_steps``
bootstraps its last update from ``v(S')`` and counts as truncated, never as a failure.

Draws per step, from the run's SFC64 stream (``riskrl.base.rng``, as ``sarsa.py``): one
ziggurat ``normal`` for the heading (``theta = mu + sigma z``), then two for the noise (n1, n2).
Per episode, only if ``explore > 0``: one uniform (below ``explore``: an exploring start), then
for an exploring start two uniforms (x, then y) until the point is safe (not in an obstacle or a
goal, inside the open box). The log's outcome counts and returns are of the episodes from I only
(so are train.csv's fractions and an online multiplier's cost), its steps of every episode (the
env steps a run took; train.csv's mean_steps, steps over episodes from I, then overstates the
episodes from I); its blocks are still ``log_every`` episodes of training.
Runs are independent (``prange``), so a run's result does not depend on the thread count or on
which other runs are trained with it.

Divergence, as SARSA's: after every update the touched weights of both rows are checked; a
non-finite weight or one with ``|w| > max_weight`` stops the run and sets ``diverged[r]``.

The log's ``q_start`` (R, L, 2) holds ``v(I)`` and ``mu(I)`` at the end of each block.

A speed factor (``env.actions: {type: continuous, speed: true}``, ``ContinuousModel.speed``):
the weights grow a third row ``SPEED`` (R, 3, F), the mean of a second Gaussian head over an
unconstrained u, ``mu_u(s) = w_u . x(s)``, u ~ N(mu_u(s), sigma^2) with the same fixed sigma,
and the speed is v = logistic(u) = 1 / (1 + exp(-u)) (``speed_of``), in (0, 1). Logistic, not
clip(u, 0, 1): under a clip every u >= 1 is the same action, so where full speed is best the
samples above 1 carry no signal and the head's mean random-walks without bound (and its
greedy speed jumps between 1 and less as it drifts back); the logistic maps every u to its own
speed, so the gradient always says which way is better, at the price of reaching v = 1 only in
the limit (u = 4 is v = 0.982). Its update is the heading's with its own sample: ``w_u +=
alpha_u I delta (u - mu_u) x(S)`` (natural; ``/ sigma^2`` plain), the same delta. The step is
``envs.continuous.move_heading`` (theta, v). Draws per step: the heading's normal, then one more
for u, then the noise pair; without a speed factor the draws are exactly as above. The greedy
policy is (mu(s), logistic(mu_u(s))); the log's q_start gains a third column, the greedy speed
at I. Divergence checks the third row too.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from riskrl.algorithms.common import (
    OUTCOME_FAIL,
    OUTCOME_GOAL,
    OUTCOME_TIMEOUT,
    ChunkedRuns,
    Chunker,
    EpisodeLog,
    RewardSpec,
    empty_log,
)
from riskrl.algorithms.features import FeatureSpec, action_value, active_features
from riskrl.algorithms.mc import MCCounts, ordered_rollouts, tally
from riskrl.base.jit import jit, jit_parallel
from riskrl.base.rng import ZIG, draw, load, normal, store
from riskrl.envs.continuous import (
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    ContinuousModel,
    classify,
    has_speed,
    move_heading,
)

ACTOR, CRITIC = 0, 1  # rows of a run's weights (2, F): the policy mean's, the critic's
SPEED = 2  # with a speed factor, the third row (3, F): the speed head's mean mu_u
LOG_COLUMNS = ("v_start", "mu_start")  # the log's q_start columns


def n_rows(model: ContinuousModel) -> int:
    """Rows of a run's weights: 2 (ACTOR, CRITIC), 3 with a speed factor (and SPEED)."""
    return 3 if has_speed(model) else 2


@jit
def speed_of(u):
    """The speed factor of the unconstrained u: logistic(u) = 1 / (1 + exp(-u)), in (0, 1)."""
    return 1.0 / (1.0 + np.exp(-u))


@jit
def _log_start(q_start, r, block, wr, idx, val, n_active):
    """q_start[r, block]: v(I), mu(I) and, with a speed row, logistic(mu_u(I)) (idx row 2 is I)."""
    for b in range(2):
        q_start[r, block, 1 - b] = action_value(wr, b, idx, val, 2, n_active)
    if wr.shape[0] == 3:
        q_start[r, block, 2] = speed_of(action_value(wr, SPEED, idx, val, 2, n_active))


class ActorCriticSpec(NamedTuple):
    """Settings of the actor-critic (``TrainSpec``'s fields and the policy's).

    gamma, max_steps, log_every, max_weight: as ``common.TrainSpec``.
    std:         sigma of the Gaussian policy over theta (radians): fixed, or the first
                 episode's when annealed.
    actor_ratio: the actor's step size over the critic's.
    std_final:   > 0: sigma anneals geometrically from ``std`` (the first episode) to
                 ``std_final`` (the last; ``std_values``); 0: fixed.
    """

    gamma: float
    max_steps: int
    log_every: int
    max_weight: float
    std: float
    actor_ratio: float
    explore: float = 0.0
    natural: bool = False
    std_final: float = 0.0

    def typed(self) -> ActorCriticSpec:
        if (
            self.max_steps < 1 or self.log_every < 1 or not self.std > 0 or not 0 <= self.explore <= 1
            or not self.std_final >= 0
        ):  # fmt: skip
            raise ValueError(
                f"max_steps, log_every must be >= 1, std > 0, explore in [0, 1], std_final >= 0, got {self}"
            )
        return ActorCriticSpec(
            float(self.gamma), int(self.max_steps), int(self.log_every), float(self.max_weight),
            float(self.std), float(self.actor_ratio), float(self.explore), bool(self.natural),
            float(self.std_final),
        )  # fmt: skip


@jit_parallel
def _actor_critic(model, spec, rewards, eta, schedule, settings, rng, w, log, diverged):
    """One-step actor-critic for every run r (one eta, one seed) in parallel.

    model: ContinuousModel (its ``step`` moves a heading angle). spec: FeatureSpec. rewards:
    RewardSpec. eta: (R,). schedule: (2, episodes), row 0 the policy's std per episode
    (``std_values``), row 1 the critic's alpha per episode. settings: ActorCriticSpec. rng:
    (R, 4) uint64 SFC64 states, advanced in place.
    w: (R, 2, F) weights (ACTOR, CRITIC rows), updated in place. log: EpisodeLog (A = 2) written
    in place. diverged: (R,) bool written in place. w (R, 3, F): with the speed head (SPEED).
    """
    step_cost = rewards.step_cost
    goal_reward = rewards.goal_reward
    gamma = settings.gamma
    max_weight = settings.max_weight
    max_steps = settings.max_steps
    log_every = settings.log_every
    natural = settings.natural
    explore = settings.explore
    episodes = schedule.shape[1]
    n_active = spec.n_active
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.step
    noise_std, segment = model.noise_std, model.segment
    x0 = model.start[0]
    y0 = model.start[1]
    counts, steps_log, ret_log, q_start = log.counts, log.steps, log.ret, log.q_start
    zig = ZIG
    speed = w.shape[1] == 3
    for r in prange(w.shape[0]):
        wr = w[r]
        rs = load(rng, r)
        # Rows 0 and 1 alternate as S_t and S_{t+1}; row 2 holds the start point I.
        idx = np.empty((3, n_active), dtype=np.int64)
        val = np.empty((3, n_active))
        active_features(spec, x0, y0, idx, val, 2)
        block = 0
        in_block = 0
        stop = False
        for ep in range(episodes):
            alpha_v = schedule[1, ep] * spec.alpha_scale
            alpha_u = alpha_v * settings.actor_ratio
            std = schedule[0, ep]  # the policy's std in this episode (fixed, or annealed)
            # The actor's gradient factor: (theta - mu) / sigma^2 (the plain gradient) or,
            # natural, (theta - mu) (the natural gradient of the mean: the plain one times
            # sigma^2, the inverse Fisher information of a Gaussian's mean; Degris, Pilarski &
            # Sutton 2012).
            inv_var = 1.0 if natural else 1.0 / (std * std)
            x = x0
            y = y0
            cur = 2
            cur_start = True
            if explore > 0.0:  # exploring starts: one uniform, then uniforms until a safe point
                rs, u = draw(rs)
                if u < explore:
                    kind = CELL_UNSAFE
                    while kind != CELL_SAFE:
                        rs, u = draw(rs)
                        x = box[0] + (box[2] - box[0]) * u
                        rs, u = draw(rs)
                        y = box[1] + (box[3] - box[1]) * u
                        kind = classify(box, obstacles, goals, False, x, y, x, y)
                    cur = 0
                    cur_start = False
                    active_features(spec, x, y, idx, val, cur)
            discount = 1.0  # I
            t = 0
            ret = 0.0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                mu = action_value(wr, ACTOR, idx, val, cur, n_active)
                v_s = action_value(wr, CRITIC, idx, val, cur, n_active)
                rs, z = normal(rs, zig)
                theta = mu + std * z  # A ~ pi(. | S)
                mu_u = 0.0
                uu = 0.0
                v = 1.0  # no speed factor: move_heading at v = 1 is move_angle bit for bit
                if speed:
                    mu_u = action_value(wr, SPEED, idx, val, cur, n_active)
                    rs, z = normal(rs, zig)
                    uu = mu_u + std * z
                    v = speed_of(uu)
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
                x2, y2 = move_heading(beta, noise_std, x, y, theta, v, n1, n2)
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                nxt = 1 if cur == 0 else 0
                if kind == CELL_GOAL:
                    step_reward = -step_cost + goal_reward
                    v_next = 0.0
                    outcome = OUTCOME_GOAL
                elif kind == CELL_UNSAFE:
                    step_reward = -step_cost - eta[r]
                    v_next = 0.0
                    outcome = OUTCOME_FAIL
                else:
                    step_reward = -step_cost
                    active_features(spec, x2, y2, idx, val, nxt)
                    v_next = action_value(wr, CRITIC, idx, val, nxt, n_active)
                delta = step_reward + gamma * v_next - v_s
                critic_step = alpha_v * delta
                actor_step = alpha_u * discount * delta * ((theta - mu) * inv_var)
                for k in range(n_active):
                    j = idx[cur, k]
                    wr[CRITIC, j] += critic_step * val[cur, k]
                    wr[ACTOR, j] += actor_step * val[cur, k]
                    if not (abs(wr[CRITIC, j]) <= max_weight and abs(wr[ACTOR, j]) <= max_weight):
                        stop = True  # also catches NaN
                if speed:
                    speed_step = alpha_u * discount * delta * ((uu - mu_u) * inv_var)
                    for k in range(n_active):
                        j = idx[cur, k]
                        wr[SPEED, j] += speed_step * val[cur, k]
                        if not abs(wr[SPEED, j]) <= max_weight:
                            stop = True
                discount *= gamma
                ret += step_reward
                if stop or kind != CELL_SAFE:
                    break
                x = x2
                y = y2
                cur = nxt
            if stop:
                diverged[r] = True
                _log_start(q_start, r, block, wr, idx, val, n_active)
                break
            steps_log[r, block] += t  # every env step (speeds, the benchmark's env steps)
            if cur_start:  # outcomes and returns (train.csv, a multiplier's cost): from I only
                counts[r, block, outcome] += 1
                ret_log[r, block] += ret
            in_block += 1
            if ep == episodes - 1 or in_block == log_every:
                _log_start(q_start, r, block, wr, idx, val, n_active)
                block += 1
                in_block = 0
        store(rng, r, rs)


def std_values(settings: ActorCriticSpec, episodes: int) -> np.ndarray:
    """The policy's std in each of ``episodes`` episodes: ``std`` throughout (``std_final`` 0),
    or annealed geometrically, std * (std_final / std) ** (k / (episodes - 1)) in episode k:
    ``std`` in the first, ``std_final`` in the last."""
    if settings.std_final == 0.0 or episodes < 2:
        return np.full(episodes, float(settings.std))
    k = np.arange(episodes) / (episodes - 1)
    return settings.std * (settings.std_final / settings.std) ** k


class ActorCriticLearner(ChunkedRuns):
    """Actor-critic runs kept in place between chunks of episodes (as ``sarsa.SarsaLearner``):
    weights (R, 2, F) (R, 3, F with a speed factor) and divergence flags survive between ``run``
    calls, and a run that diverged in one chunk is not resumed in the next."""

    def __init__(self, model, spec, rewards, alpha, settings, rng, group):
        alpha = np.asarray(alpha, float)
        rows = n_rows(model)
        super().__init__(rewards, std_values(settings, alpha.size), alpha, settings, rng, group, rows)
        self.model, self.spec = model, spec
        self.w = np.zeros((len(group), rows, spec.n_features))
        self.diverged = np.zeros(len(group), dtype=np.bool_)

    def run(self, eta: np.ndarray, first: int, last: int) -> EpisodeLog:
        """Episodes [first, last) of every run at prices ``eta`` (R,); their log blocks (empty
        for runs that have diverged)."""
        eta = np.asarray(eta, float)[self.order]
        settings = self.settings
        if first == 0 and last == self.episodes:
            _actor_critic(
                self.model, self.spec, self.rewards, eta, self.schedule, settings, self.rng, self.w,
                self.log, self.diverged,
            )  # fmt: skip
            return self.in_run_order(self.log)
        alive = np.flatnonzero(~self.diverged)
        part = empty_log(alive.size, last - first, settings.log_every, self.n_actions)
        chunk = np.ascontiguousarray(self.schedule[:, first:last])
        sub_rng, sub_w, sub_div = self.rng[alive], self.w[alive], self.diverged[alive]
        _actor_critic(
            self.model, self.spec, self.rewards, eta[alive], chunk, settings, sub_rng, sub_w, part, sub_div
        )
        self.rng[alive], self.w[alive], self.diverged[alive] = sub_rng, sub_w, sub_div
        b0 = first // settings.log_every
        whole = empty_log(len(eta), last - first, settings.log_every, self.n_actions)
        for all_runs, piece, log in zip(whole, part, self.log, strict=True):
            all_runs[alive] = piece
            log[alive, b0 : b0 + piece.shape[1]] = piece
        return self.in_run_order(whole)

    def greedy(self) -> np.ndarray:
        """(R, 2, F) a copy of each run's weights now (the mean-heading policy and critic)."""
        return self.w[self.inverse].copy()

    def result(self) -> tuple[np.ndarray, EpisodeLog, np.ndarray]:
        """Weights (R, 2, F), the whole EpisodeLog (A = 2: ``LOG_COLUMNS``), diverged (R,)."""
        inv = self.inverse
        return self.w[inv], self.in_run_order(self.log), self.diverged[inv]


def actor_critic(
    model: ContinuousModel,
    spec: FeatureSpec,
    rewards: RewardSpec,
    eta: np.ndarray,
    alpha: np.ndarray,
    settings: ActorCriticSpec,
    rng: np.ndarray,
    chunker: Chunker | None = None,
) -> tuple[np.ndarray, EpisodeLog, np.ndarray]:
    """Train ``len(eta)`` runs from zero weights: weights (R, 2, F) (row ``ACTOR`` the policy
    mean's, ``CRITIC`` the value's), EpisodeLog (q_start: ``LOG_COLUMNS``), diverged (R,) bool.

    alpha: (episodes,) the critic's step size per episode. ``rng`` (R, 4) is copied, not advanced.
    ``chunker``: as ``sarsa``'s; the results do not depend on it.
    """
    eta = np.asarray(eta, float)
    learner = ActorCriticLearner(model, spec, rewards, alpha, settings, rng, eta)
    learner.run_all(eta, chunker)
    return learner.result()


@jit_parallel
def _mc_heading(model, spec, std, weights, rewards, episodes, max_steps, rng, out):
    """Roll out the policy of weights[r] (2, F) ``episodes`` times from I for every run r: std 0
    the greedy (mean-heading) policy theta = mu(s), two ``normal`` draws per step (the noise; no
    heading draw); std > 0 the stochastic policy theta = mu(s) + std z, one ``normal`` for z
    before the noise pair (the training kernel's order). weights (R, 3, F): with the speed head,
    the speed logistic(mu_u(s)) (std 0) or logistic(mu_u(s) + std z_u), z_u drawn after the
    heading's z (the training kernel's order). out: MCCounts (counts (R, 3), steps (R,), travel
    (R, 2) sum and sum of squares), accumulated in place."""
    step_cost = rewards.step_cost
    goal_reward = rewards.goal_reward
    counts, steps, travel_sums = out.counts, out.steps, out.travel
    box, obstacles, goals, beta = model.box, model.obstacles, model.goals, model.step
    noise_std, segment = model.noise_std, model.segment
    n_active = spec.n_active
    zig = ZIG
    speed = weights.shape[1] == 3
    for r in prange(weights.shape[0]):
        wr = weights[r]
        rs = load(rng, r)
        idx = np.empty((1, n_active), dtype=np.int64)
        val = np.empty((1, n_active))
        for _ in range(episodes):
            x = model.start[0]
            y = model.start[1]
            t = 0
            outcome = OUTCOME_TIMEOUT
            while t < max_steps:
                active_features(spec, x, y, idx, val, 0)
                mu = action_value(wr, ACTOR, idx, val, 0, n_active)
                if std > 0.0:
                    rs, z = normal(rs, zig)
                    mu = mu + std * z
                v = 1.0
                if speed:
                    mu_u = action_value(wr, SPEED, idx, val, 0, n_active)
                    if std > 0.0:
                        rs, z = normal(rs, zig)
                        mu_u = mu_u + std * z
                    v = speed_of(mu_u)
                rs, n1 = normal(rs, zig)
                rs, n2 = normal(rs, zig)
                x2, y2 = move_heading(beta, noise_std, x, y, mu, v, n1, n2)
                kind = classify(box, obstacles, goals, segment, x, y, x2, y2)
                t += 1
                if kind != CELL_SAFE:
                    outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                    break
                x = x2
                y = y2
            tally(counts, steps, travel_sums, r, outcome, t, step_cost, goal_reward)
        store(rng, r, rs)


def mc_mean_heading(
    model: ContinuousModel,
    spec: FeatureSpec,
    weights: np.ndarray,
    rewards: RewardSpec,
    episodes: int,
    max_steps: int,
    rng: np.ndarray,
    group: np.ndarray | None = None,
    chunker: Chunker | None = None,
    std: float = 0.0,
) -> MCCounts:
    """Monte Carlo rollouts of each run's greedy, mean-heading policy (theta = mu(s), no
    sampling) or, ``std > 0``, of its stochastic policy N(mu(s), std^2); weights (R, 2, F) (or
    (R, 3, F): with the speed head, ``_mc_heading``), rng
    (R, 4) (copied). ``group``, ``chunker``: as ``mc.mc_continuous``'s (speed and progress only:
    results do not depend on them)."""
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    args = (weights, rewards, episodes, max_steps, rng, group, chunker)
    return ordered_rollouts(_mc_heading, (model, spec, float(std)), *args)


def mean_heading(spec: FeatureSpec, weights: np.ndarray, x: float, y: float) -> float:
    """mu(x, y) of one run's weights (2, F): the greedy heading, unwrapped (radians)."""
    idx = np.empty((1, spec.n_active), dtype=np.int64)
    val = np.empty((1, spec.n_active))
    active_features(spec, float(x), float(y), idx, val, 0)
    return float(sum(weights[ACTOR, idx[0, k]] * val[0, k] for k in range(spec.n_active)))


__all__ = [
    "ACTOR",
    "CRITIC",
    "SPEED",
    "LOG_COLUMNS",
    "n_rows",
    "speed_of",
    "ActorCriticLearner",
    "ActorCriticSpec",
    "actor_critic",
    "mc_mean_heading",
    "mean_heading",
]
