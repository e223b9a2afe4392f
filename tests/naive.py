"""Slow, obviously-correct reference implementations, line by line with the paper's algorithms.

They draw from ``numpy.random.Generator(SFC64)`` -- NumPy's own generator, not riskrl's -- in the
same order as the kernels: per step of a learner, one uniform for epsilon-greedy (a second one
only when exploring) and one for the transition. Because ``riskrl.base.rng.uniform`` is bit-identical
to ``Generator(SFC64).random()``, kernel and reference must agree exactly.
"""

from __future__ import annotations

import math

import numpy as np

from riskrl.envs.grid import GridModel, GridShape

CELL_SAFE, CELL_UNSAFE, CELL_GOAL = 0, 1, 2  # cell kinds
OUTCOME_GOAL, OUTCOME_FAIL, OUTCOME_TIMEOUT = 0, 1, 2  # episode outcomes


def generator(master: int, seed: int, phase: int) -> np.random.Generator:
    return np.random.Generator(np.random.SFC64(np.random.SeedSequence(master, spawn_key=(seed, phase))))


def sample_next(model, s, a, u):
    """Successor for uniform u: the first outcome whose cumulative probability exceeds u."""
    acc = 0.0
    K = model.next_state.shape[2]
    for k in range(K):
        acc = model.cdf[s, a, k]
        if u < acc or k == K - 1:
            return int(model.next_state[s, a, k])
    raise AssertionError("unreachable")


def argmax_first(values):
    best = 0
    for a in range(1, len(values)):
        if values[a] > values[best]:
            best = a
    return best


def epsilon_greedy(values, epsilon, gen):
    if gen.random() < epsilon:
        return int(gen.random() * len(values))
    return argmax_first(values)


def q_learning(model, step_cost, goal_reward, gamma, eta, epsilon, alpha, max_steps, gen):
    """Algorithm 1. Returns Q (S, A) and per-episode (outcome, steps, return)."""
    S, A = model.next_state.shape[:2]
    Q = np.zeros((S, A))  # line 1: zero everywhere, in particular at terminal states
    episodes = []
    for ep in range(len(epsilon)):  # line 2
        s = model.start  # line 3
        t, ret, outcome = 0, 0.0, OUTCOME_TIMEOUT
        while t < max_steps:  # line 4
            a = epsilon_greedy(Q[s], epsilon[ep], gen)  # line 5
            s2 = sample_next(model, s, a, gen.random())  # line 6
            t += 1
            if model.kind[s2] == CELL_GOAL:  # lines 7-9
                Q[s, a] = Q[s, a] + alpha[ep] * (-step_cost + goal_reward - Q[s, a])
                ret += -step_cost + goal_reward
                outcome = OUTCOME_GOAL
                break
            elif model.kind[s2] == CELL_UNSAFE:  # lines 11-13
                Q[s, a] = Q[s, a] + alpha[ep] * (-step_cost - eta - Q[s, a])
                ret += -step_cost - eta
                outcome = OUTCOME_FAIL
                break
            else:  # lines 15-17
                Q[s, a] = Q[s, a] + alpha[ep] * (-step_cost + gamma * max(Q[s2]) - Q[s, a])
                ret += -step_cost
                s = s2
        episodes.append((outcome, t, ret))
    return Q, episodes


def td0(model, policy, alpha, max_steps, timeout_fail, gen):
    """Algorithm 2 with the step cap. Returns V (S,) and V(I) after every episode."""
    V = np.zeros(model.kind.shape[0])  # line 1
    trace = []
    for ep in range(len(alpha)):  # line 2
        s = model.start  # line 3
        t = 0
        while True:
            s2 = sample_next(model, s, policy[s], gen.random())  # lines 5-6
            t += 1
            if model.kind[s2] == CELL_GOAL:  # line 8
                V[s] = V[s] - alpha[ep] * V[s]
                break
            elif model.kind[s2] == CELL_UNSAFE:  # line 12
                V[s] = V[s] + alpha[ep] * (1.0 - V[s])
                break
            elif t >= max_steps:  # the cap: failure (paper's code) or bootstrap and stop
                target = 1.0 if timeout_fail else V[s2]
                V[s] = V[s] + alpha[ep] * (target - V[s])
                break
            else:  # line 16
                V[s] = V[s] + alpha[ep] * (V[s2] - V[s])
                s = s2
        trace.append(V[model.start])
    return V, trace


def monte_carlo(model, policy, episodes, max_steps, gen):
    """Outcome counts (goal, fail, timeout) and total steps of rollouts from I."""
    counts = [0, 0, 0]
    steps = 0
    for _ in range(episodes):
        s, t, outcome = model.start, 0, OUTCOME_TIMEOUT
        while t < max_steps:
            s = sample_next(model, s, policy[s], gen.random())
            t += 1
            if model.kind[s] != CELL_SAFE:
                outcome = OUTCOME_GOAL if model.kind[s] == CELL_GOAL else OUTCOME_FAIL
                break
        counts[outcome] += 1
        steps += t
    return counts, steps


# --------------------------------------------------------------------------------------------
# The grid model, cell by cell (eq. 3: the intended move and the two diagonal slips beside it,
# clamped at the map edge).

_MOVES = {"N": (-1, 0), "W": (0, -1), "S": (1, 0), "E": (0, 1)}
_SLIPS = {
    "N": ((-1, -1), (-1, 1)),
    "W": ((-1, -1), (1, -1)),
    "S": ((1, -1), (1, 1)),
    "E": ((-1, 1), (1, 1)),
}
ACTIONS = ("N", "W", "S", "E")


def build_grid(env):
    """The grid model of a validated grid config, cell by cell (``riskrl.envs.grid.build_grid``
    before it was vectorised): (GridModel, GridShape)."""
    rows = env.rows
    n_rows, n_cols = len(rows), len(rows[0])
    n_states = n_rows * n_cols
    kind = np.zeros(n_states, dtype=np.int64)
    start = -1
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            s = r * n_cols + c
            kind[s] = {"#": CELL_UNSAFE, "G": CELL_GOAL}.get(ch, CELL_SAFE)
            if ch == "S":
                start = s
    if env.start is not None:
        start = env.start[0] * n_cols + env.start[1]

    p = env.success_prob
    probs = np.array([p, (1.0 - p) / 2.0, (1.0 - p) / 2.0])
    next_state = np.empty((n_states, len(ACTIONS), 3), dtype=np.int64)
    for r in range(n_rows):
        for c in range(n_cols):
            s = r * n_cols + c
            for a, name in enumerate(ACTIONS):
                for k, (dr, dc) in enumerate((_MOVES[name], *_SLIPS[name])):
                    r2 = min(max(r + dr, 0), n_rows - 1)
                    c2 = min(max(c + dc, 0), n_cols - 1)
                    next_state[s, a, k] = r2 * n_cols + c2
    prob = np.broadcast_to(probs, next_state.shape).copy()
    cdf = np.cumsum(prob, axis=2)
    cdf[:, :, -1] = 1.0  # guard against rounding: the last outcome catches every u < 1
    return GridModel(next_state, cdf, prob, kind, int(start)), GridShape(n_rows, n_cols)


# --------------------------------------------------------------------------------------------
# Exact grid solvers as NumPy (riskrl's implementation before the Numba kernels): the kernels of
# riskrl.exact.grid must agree with them bit for bit.


def value_iteration_numpy(model, step_cost, goal_reward, eta, gamma=1.0, tol=1e-12, max_iter=1_000_000):
    """Q* (S, A) and V* (S,) by synchronous sweeps of the Bellman optimality operator from V = 0."""
    r_enter = np.full(model.kind.shape, -float(step_cost))  # reward for entering each state
    r_enter[model.kind == CELL_GOAL] += goal_reward
    r_enter[model.kind == CELL_UNSAFE] -= eta
    safe = model.kind == CELL_SAFE
    r_sa = np.sum(model.prob * r_enter[model.next_state], axis=2)
    cont = model.prob * safe[model.next_state] * gamma
    v = np.zeros(model.kind.shape)
    for _ in range(max_iter):
        q = r_sa + np.sum(cont * v[model.next_state], axis=2)
        q[~safe] = 0.0
        v_new = q.max(axis=1)
        if np.max(np.abs(v_new - v)) < tol:
            v = v_new
            break
        v = v_new
    else:
        raise RuntimeError(f"value iteration did not converge in {max_iter} sweeps")
    q = r_sa + np.sum(cont * v[model.next_state], axis=2)
    q[~safe] = 0.0
    return q, q.max(axis=1)


def evaluate_policy_numpy(model, policy):
    """(p_fail, p_goal, steps) per state: reachability by repeated sparse products, then LU solves."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from riskrl.exact.grid import chain

    P = chain(model, policy)
    safe = model.kind == CELL_SAFE
    reach = ~safe  # states from which some terminal state is reachable
    Pb = (P > 0).astype(np.int8).tocsr()
    while True:
        new = reach | (Pb @ reach.astype(np.int8) > 0)
        if np.array_equal(new, reach):
            break
        reach = new
    T = np.flatnonzero(safe & reach)
    p_fail = (~safe & (model.kind == CELL_UNSAFE)).astype(float)
    p_goal = (model.kind == CELL_GOAL).astype(float)
    steps = np.where(safe, np.inf, 0.0)
    if T.size:
        A = sp.identity(T.size, format="csc") - P[T][:, T].tocsc()
        to_unsafe = np.asarray(P[T][:, model.kind == CELL_UNSAFE].sum(axis=1)).ravel()
        to_goal = np.asarray(P[T][:, model.kind == CELL_GOAL].sum(axis=1)).ravel()
        lu = spla.splu(A)
        p_fail[T] = lu.solve(to_unsafe)
        p_goal[T] = lu.solve(to_goal)
        sure = np.zeros(model.kind.shape, dtype=bool)
        sure[T] = p_fail[T] + p_goal[T] > 1.0 - 1e-9
        if sure.any():
            S_ = np.flatnonzero(sure)
            A2 = sp.identity(S_.size, format="csc") - P[S_][:, S_].tocsc()
            steps[S_] = spla.spsolve(A2, np.ones(S_.size))
    return p_fail, p_goal, steps


# --------------------------------------------------------------------------------------------
# Continuous world (Section III), plain Python. Per step of a learner the draws are: two
# ziggurat normals for the noise (as riskrl.base.rng.normal), then -- if the episode goes on -- one
# uniform for epsilon-greedy (a second only when exploring).


def normal(gen):
    """One standard normal by the 256-layer ziggurat (as riskrl.base.rng.normal), from raw 64-bit
    draws of ``gen``'s bit generator; only the tables (ZIG_X, ZIG_RATIO) come from riskrl."""
    from riskrl.base.rng import ZIG_R, ZIG_RATIO, ZIG_X

    def split(bits):
        return bits & 255, 2.0 * ((bits >> 11) * 2.0**-53) - 1.0

    i, u = split(int(gen.bit_generator.random_raw()))
    while True:
        if abs(u) < ZIG_RATIO[i]:  # inside layer i's rectangle
            return u * ZIG_X[i]
        if i == 0:  # the tail beyond R
            while True:
                xt = math.log(1.0 - gen.random()) / ZIG_R
                yt = math.log(1.0 - gen.random())
                if -2.0 * yt >= xt * xt:
                    return xt - ZIG_R if u < 0.0 else ZIG_R - xt
        x = u * ZIG_X[i]  # the wedge: accept under the density
        f0 = math.exp(-0.5 * (ZIG_X[i] ** 2 - x * x))
        f1 = math.exp(-0.5 * (ZIG_X[i + 1] ** 2 - x * x))
        if f1 + gen.random() * (f0 - f1) < 1.0:
            return x
        i, u = split(int(gen.bit_generator.random_raw()))


def normal_pair(gen):
    return normal(gen), normal(gen)


def inside(rect, x, y):
    return rect[0] <= x <= rect[2] and rect[1] <= y <= rect[3]


def segment_meets(rect, x0, y0, x1, y1):
    """Closed rectangle vs segment by clipping the parameter range, one axis at a time."""
    lo, hi = 0.0, 1.0
    for p, d, a, b in ((x0, x1 - x0, rect[0], rect[2]), (y0, y1 - y0, rect[1], rect[3])):
        if d == 0.0:
            if not a <= p <= b:
                return False
            continue
        t1, t2 = sorted(((a - p) / d, (b - p) / d))
        lo, hi = max(lo, t1), min(hi, t2)
    return lo <= hi


def continuous_step(env, x, y, a, n1, n2):
    """Eqs. 17-18 and the checks in order: outside the open box, in an obstacle, in a goal.

    env: dict with box, obstacles, goals, step, noise_std, collision.
    """
    dx, dy = {
        0: (0.0, env["step"][1]),
        1: (-env["step"][0], 0.0),
        2: (0.0, -env["step"][1]),
        3: (env["step"][0], 0.0),
    }[a]
    x2 = x + dx + env["noise_std"] * n1
    y2 = y + dy + env["noise_std"] * n2
    bx0, by0, bx1, by1 = env["box"]
    if not (bx0 < x2 < bx1 and by0 < y2 < by1):
        return x2, y2, CELL_UNSAFE
    for ob in env["obstacles"]:
        if inside(ob, x2, y2):
            return x2, y2, CELL_UNSAFE
        if env["collision"] == "segment" and segment_meets(ob, x, y, x2, y2):
            return x2, y2, CELL_UNSAFE
    for g in env["goals"]:
        if inside(g, x2, y2):
            return x2, y2, CELL_GOAL
    return x2, y2, CELL_SAFE


def tile_features(feat, x, y):
    """Dense x(s) of Sutton & Barto's offset tilings: list of F floats.

    feat: dict with low, high, width, tilings. Tiling t is shifted by (t*1 mod T, t*3 mod T) / T
    tile widths; ceil((high - low) / width) + 1 tiles per dimension; outside -> edge tile.
    """
    T = feat["tilings"]
    n = [math.ceil((feat["high"][d] - feat["low"][d]) / feat["width"][d]) + 1 for d in range(2)]
    vec = [0.0] * (T * n[0] * n[1])
    for t in range(T):
        cell = []
        for d, (coord, disp) in enumerate(((x, 1), (y, 3))):
            offset = ((t * disp) % T) / T * feat["width"][d]
            i = math.floor((coord - feat["low"][d] + offset) / feat["width"][d])
            cell.append(min(max(i, 0), n[d] - 1))
        vec[t * n[0] * n[1] + cell[0] * n[1] + cell[1]] = 1.0
    return vec


def poly_features(x, y):
    return [1.0, x, y, x * y]


def features(feat, x, y):
    return poly_features(x, y) if feat["type"] == "poly" else tile_features(feat, x, y)


def dot(w, xs):
    total = 0.0
    for wi, xi in zip(w, xs, strict=True):
        if xi != 0.0:
            total += wi * xi
    return total


def semi_gradient_sarsa(env, feat, step_cost, goal_reward, gamma, eta, epsilon, alpha, max_steps, gen):
    """Algorithm 3. w: 4 lists of F weights. Returns w and per-episode (outcome, steps, return,
    q(I, .) after the episode). Step sizes are alpha / tilings for tiles."""
    x0, y0 = env["start"]
    F = len(features(feat, x0, y0))
    scale = 1.0 / feat["tilings"] if feat["type"] == "tile" else 1.0
    w = [[0.0] * F for _ in range(4)]  # line 1
    episodes = []
    for ep in range(len(epsilon)):  # line 2
        x, y = x0, y0  # line 3
        phi = features(feat, x, y)
        a = epsilon_greedy([dot(w[b], phi) for b in range(4)], epsilon[ep], gen)  # line 4
        t, ret, outcome = 0, 0.0, OUTCOME_TIMEOUT
        while t < max_steps:  # line 5
            n1, n2 = normal_pair(gen)
            x2, y2, kind = continuous_step(env, x, y, a, n1, n2)  # line 6
            t += 1
            q_sa = dot(w[a], phi)
            if kind == CELL_GOAL:  # lines 7-9
                reward = -step_cost + goal_reward
                target, outcome = reward, OUTCOME_GOAL
            elif kind == CELL_UNSAFE:  # lines 11-13
                reward = -step_cost - eta
                target, outcome = reward, OUTCOME_FAIL
            else:  # lines 15-17
                reward = -step_cost
                phi2 = features(feat, x2, y2)
                a2 = epsilon_greedy([dot(w[b], phi2) for b in range(4)], epsilon[ep], gen)
                target = reward + gamma * dot(w[a2], phi2)
            step = alpha[ep] * scale * (target - q_sa)
            w[a] = [wi + step * xi if xi != 0.0 else wi for wi, xi in zip(w[a], phi, strict=True)]
            ret += reward
            if kind != CELL_SAFE:
                break
            x, y, phi, a = x2, y2, phi2, a2  # lines 18-19
        phi0 = features(feat, x0, y0)
        episodes.append((outcome, t, ret, [dot(w[b], phi0) for b in range(4)]))
    return w, episodes


def greedy(w, phi):
    return argmax_first([dot(w[b], phi) for b in range(4)])


def semi_gradient_td0(env, feat, w, alpha, max_steps, timeout_fail, gen):
    """Algorithm 4 for the greedy policy of SARSA weights w (4 x F). Returns v and v(I) per episode."""
    x0, y0 = env["start"]
    F = len(features(feat, x0, y0))
    scale = 1.0 / feat["tilings"] if feat["type"] == "tile" else 1.0
    v = [0.0] * F  # line 1
    trace = []
    for ep in range(len(alpha)):  # line 2
        x, y = x0, y0  # line 3
        t = 0
        while True:
            phi = features(feat, x, y)
            a = greedy(w, phi)  # line 5
            n1, n2 = normal_pair(gen)
            x2, y2, kind = continuous_step(env, x, y, a, n1, n2)  # line 6
            t += 1
            if kind == CELL_GOAL:  # line 8
                target = 0.0
            elif kind == CELL_UNSAFE:  # line 12
                target = 1.0
            elif t >= max_steps and timeout_fail:
                target = 1.0
            else:  # line 15
                target = dot(v, features(feat, x2, y2))
            step = alpha[ep] * scale * (target - dot(v, phi))
            v = [vi + step * xi if xi != 0.0 else vi for vi, xi in zip(v, phi, strict=True)]
            if kind != CELL_SAFE or t >= max_steps:
                break
            x, y = x2, y2
        trace.append(dot(v, features(feat, x0, y0)))
    return v, trace


def monte_carlo_continuous(env, feat, w, episodes, max_steps, gen):
    """Outcome counts (goal, fail, timeout) and total steps of greedy rollouts from I."""
    counts = [0, 0, 0]
    steps = 0
    for _ in range(episodes):
        x, y = env["start"]
        t, outcome = 0, OUTCOME_TIMEOUT
        while t < max_steps:
            a = greedy(w, features(feat, x, y))
            n1, n2 = normal_pair(gen)
            x, y, kind = continuous_step(env, x, y, a, n1, n2)
            t += 1
            if kind != CELL_SAFE:
                outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                break
        counts[outcome] += 1
        steps += t
    return counts, steps


# --------------------------------------------------------------------------------------------
# K-heading action sets (issue 19): env["actions"] = {"type": "headings", "count": K}


def heading_moves(env):
    """The (dx, dy) of each action before the noise: the compass N, W, S, E, or heading k of K
    (theta = 2 pi k / K, 0 = east, counter-clockwise): (beta1 cos theta, beta2 sin theta)."""
    actions = env.get("actions", {"type": "compass"})
    b1, b2 = env["step"]
    if actions["type"] == "compass":
        return [(0.0, b2), (-b1, 0.0), (0.0, -b2), (b1, 0.0)]
    K = actions["count"]
    return [(b1 * math.cos(2.0 * math.pi * k / K), b2 * math.sin(2.0 * math.pi * k / K)) for k in range(K)]


def heading_step(env, x, y, a, n1, n2):
    """``continuous_step`` with action a of ``heading_moves(env)``: (x2, y2, kind)."""
    dx, dy = heading_moves(env)[a]
    x2 = x + dx + env["noise_std"] * n1
    y2 = y + dy + env["noise_std"] * n2
    bx0, by0, bx1, by1 = env["box"]
    if not (bx0 < x2 < bx1 and by0 < y2 < by1):
        return x2, y2, CELL_UNSAFE
    for ob in env["obstacles"]:
        if inside(ob, x2, y2):
            return x2, y2, CELL_UNSAFE
        if env["collision"] == "segment" and segment_meets(ob, x, y, x2, y2):
            return x2, y2, CELL_UNSAFE
    for g in env["goals"]:
        if inside(g, x2, y2):
            return x2, y2, CELL_GOAL
    return x2, y2, CELL_SAFE


def semi_gradient_sarsa_headings(
    env, feat, step_cost, goal_reward, gamma, eta, epsilon, alpha, max_steps, gen
):
    """Algorithm 3 over the A actions of ``heading_moves(env)`` (``semi_gradient_sarsa`` with A
    in place of 4). w: A lists of F weights; per-episode (outcome, steps, return, q(I, .))."""
    x0, y0 = env["start"]
    A = len(heading_moves(env))
    F = len(features(feat, x0, y0))
    scale = 1.0 / feat["tilings"] if feat["type"] == "tile" else 1.0
    w = [[0.0] * F for _ in range(A)]  # line 1
    episodes = []
    for ep in range(len(epsilon)):  # line 2
        x, y = x0, y0  # line 3
        phi = features(feat, x, y)
        a = epsilon_greedy([dot(w[b], phi) for b in range(A)], epsilon[ep], gen)  # line 4
        t, ret, outcome = 0, 0.0, OUTCOME_TIMEOUT
        while t < max_steps:  # line 5
            n1, n2 = normal_pair(gen)
            x2, y2, kind = heading_step(env, x, y, a, n1, n2)  # line 6
            t += 1
            q_sa = dot(w[a], phi)
            if kind == CELL_GOAL:  # lines 7-9
                reward = -step_cost + goal_reward
                target, outcome = reward, OUTCOME_GOAL
            elif kind == CELL_UNSAFE:  # lines 11-13
                reward = -step_cost - eta
                target, outcome = reward, OUTCOME_FAIL
            else:  # lines 15-17
                reward = -step_cost
                phi2 = features(feat, x2, y2)
                a2 = epsilon_greedy([dot(w[b], phi2) for b in range(A)], epsilon[ep], gen)
                target = reward + gamma * dot(w[a2], phi2)
            step = alpha[ep] * scale * (target - q_sa)
            w[a] = [wi + step * xi if xi != 0.0 else wi for wi, xi in zip(w[a], phi, strict=True)]
            ret += reward
            if kind != CELL_SAFE:
                break
            x, y, phi, a = x2, y2, phi2, a2  # lines 18-19
        phi0 = features(feat, x0, y0)
        episodes.append((outcome, t, ret, [dot(w[b], phi0) for b in range(A)]))
    return w, episodes


def monte_carlo_headings(env, feat, w, episodes, max_steps, gen):
    """``monte_carlo_continuous`` over the A actions of w (A x F): outcome counts, total steps."""
    counts = [0, 0, 0]
    steps = 0
    for _ in range(episodes):
        x, y = env["start"]
        t, outcome = 0, OUTCOME_TIMEOUT
        while t < max_steps:
            phi = features(feat, x, y)
            a = argmax_first([dot(w[b], phi) for b in range(len(w))])
            n1, n2 = normal_pair(gen)
            x, y, kind = heading_step(env, x, y, a, n1, n2)
            t += 1
            if kind != CELL_SAFE:
                outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                break
        counts[outcome] += 1
        steps += t
    return counts, steps


def semi_gradient_td0_headings(env, feat, w, alpha, max_steps, timeout_fail, gen):
    """``semi_gradient_td0`` for the greedy policy of weights w over A = len(w) headings."""
    x0, y0 = env["start"]
    F = len(features(feat, x0, y0))
    scale = 1.0 / feat["tilings"] if feat["type"] == "tile" else 1.0
    v = [0.0] * F  # line 1
    trace = []
    for ep in range(len(alpha)):  # line 2
        x, y = x0, y0  # line 3
        t = 0
        while True:
            phi = features(feat, x, y)
            a = argmax_first([dot(w[b], phi) for b in range(len(w))])  # line 5
            n1, n2 = normal_pair(gen)
            x2, y2, kind = heading_step(env, x, y, a, n1, n2)  # line 6
            t += 1
            if kind == CELL_GOAL:  # line 8
                target = 0.0
            elif kind == CELL_UNSAFE:  # line 12
                target = 1.0
            elif t >= max_steps and timeout_fail:
                target = 1.0
            else:  # line 15
                target = dot(v, features(feat, x2, y2))
            step = alpha[ep] * scale * (target - dot(v, phi))
            v = [vi + step * xi if xi != 0.0 else vi for vi, xi in zip(v, phi, strict=True)]
            if kind != CELL_SAFE or t >= max_steps:
                break
            x, y = x2, y2
        trace.append(dot(v, features(feat, x0, y0)))
    return v, trace


# The free heading angle (issue 19, part 2): env["actions"] = {"type": "continuous"}


def wrap_angle(theta):
    """theta wrapped to [-pi, pi)."""
    if -math.pi <= theta < math.pi:
        return theta
    return theta - 2.0 * math.pi * math.floor((theta + math.pi) / (2.0 * math.pi))


def angle_step(env, x, y, theta, n1, n2):
    """``heading_step`` for a free angle theta: the move (beta1 cos, beta2 sin) of wrap(theta)."""
    b1, b2 = env["step"]
    t = wrap_angle(theta)
    x2 = x + b1 * math.cos(t) + env["noise_std"] * n1
    y2 = y + b2 * math.sin(t) + env["noise_std"] * n2
    bx0, by0, bx1, by1 = env["box"]
    if not (bx0 < x2 < bx1 and by0 < y2 < by1):
        return x2, y2, CELL_UNSAFE
    for ob in env["obstacles"]:
        if inside(ob, x2, y2):
            return x2, y2, CELL_UNSAFE
        if env["collision"] == "segment" and segment_meets(ob, x, y, x2, y2):
            return x2, y2, CELL_UNSAFE
    for g in env["goals"]:
        if inside(g, x2, y2):
            return x2, y2, CELL_GOAL
    return x2, y2, CELL_SAFE


def speed_step(env, x, y, theta, v, n1, n2):
    """``angle_step`` at speed factor v (clipped to [0, 1]): the move v (beta1 cos, beta2 sin)."""
    b1, b2 = env["step"]
    s = min(max(v, 0.0), 1.0)
    return angle_step(dict(env, step=(s * b1, s * b2)), x, y, theta, n1, n2)


def logistic(u):
    return 1.0 / (1.0 + math.exp(-u))


def point_kind(env, x, y):
    """What a point is: outside the open box or in an obstacle CELL_UNSAFE, in a goal CELL_GOAL."""
    bx0, by0, bx1, by1 = env["box"]
    if not (bx0 < x < bx1 and by0 < y < by1) or any(inside(ob, x, y) for ob in env["obstacles"]):
        return CELL_UNSAFE
    return CELL_GOAL if any(inside(g, x, y) for g in env["goals"]) else CELL_SAFE


def one_step_actor_critic(
    env, feat, step_cost, goal_reward, gamma, eta, std, actor_ratio, alpha, max_steps, gen,
    explore=0.0, natural=False, speed=False, std_final=0.0,
):  # fmt: skip
    """Sutton & Barto 13.5, One-step Actor-Critic (episodic), with pi(theta | s) = N(theta;
    u . x(s), std^2) and v(s) = v . x(s). Step sizes: alpha_v = alpha[ep] / tilings (tiles),
    alpha_u = actor_ratio * alpha_v. Per step one normal for theta, then the noise pair.
    explore > 0: exploring starts (S&B 5.3) -- per episode one uniform; below explore, the start
    is uniform in the box (two uniforms, x then y, redrawn until the point is safe).
    natural: the actor's factor is (theta - mu), the gradient times std^2 (Degris et al. 2012).
    speed: a second head over an unconstrained b, N(b; w . x(s), std^2), its own update with the
    same delta, the speed logistic(b) (one more normal per step, after theta's); returns (u, v, w)
    and (v(I), mu(I), logistic(w . x(I))).
    std_final > 0: the std of episode k is std * (std_final / std) ** (k / (episodes - 1)).
    Returns (u, v) and per-episode (outcome, steps, return, (v(I), mu(I)) after the episode,
    whether it started at I)."""
    x0, y0 = env["start"]
    F = len(features(feat, x0, y0))
    scale = 1.0 / feat["tilings"] if feat["type"] == "tile" else 1.0
    u = [0.0] * F  # policy parameter theta of the book
    v = [0.0] * F  # state-value weights w of the book
    ws = [0.0] * F  # the speed head's mean weights
    episodes = []
    n_episodes = len(alpha)
    std0 = std
    for ep in range(n_episodes):  # loop forever (for each episode)
        alpha_v = alpha[ep] * scale
        alpha_u = actor_ratio * alpha_v
        if std_final > 0.0 and n_episodes > 1:
            std = std0 * (std_final / std0) ** (ep / (n_episodes - 1))
        x, y = x0, y0  # initialise S
        from_start = True
        if explore > 0.0 and gen.random() < explore:
            from_start = False
            bx0, by0, bx1, by1 = env["box"]
            while True:
                x = bx0 + (bx1 - bx0) * gen.random()
                y = by0 + (by1 - by0) * gen.random()
                if point_kind(env, x, y) == CELL_SAFE:
                    break
        discount = 1.0  # I <- 1
        t, ret, outcome = 0, 0.0, OUTCOME_TIMEOUT
        while t < max_steps:  # loop while S is not terminal
            phi = features(feat, x, y)
            mu = dot(u, phi)
            theta = mu + std * normal(gen)  # A ~ pi(. | S, theta)
            if speed:
                mu_b = dot(ws, phi)
                b = mu_b + std * normal(gen)
                n1, n2 = normal_pair(gen)
                x2, y2, kind = speed_step(env, x, y, theta, logistic(b), n1, n2)
            else:
                n1, n2 = normal_pair(gen)
                x2, y2, kind = angle_step(env, x, y, theta, n1, n2)  # take A, observe S', R
            t += 1
            if kind == CELL_GOAL:
                reward, v_next, outcome = -step_cost + goal_reward, 0.0, OUTCOME_GOAL
            elif kind == CELL_UNSAFE:
                reward, v_next, outcome = -step_cost - eta, 0.0, OUTCOME_FAIL
            else:
                reward = -step_cost
                v_next = dot(v, features(feat, x2, y2))
            delta = reward + gamma * v_next - dot(v, phi)  # delta <- R + gamma v(S') - v(S)
            grad_log = (theta - mu) / (1.0 if natural else std**2)  # d/dmu log N(theta; mu, std^2)
            v = [vi + alpha_v * delta * xi if xi != 0.0 else vi for vi, xi in zip(v, phi, strict=True)]
            u = [
                ui + alpha_u * discount * delta * grad_log * xi if xi != 0.0 else ui
                for ui, xi in zip(u, phi, strict=True)
            ]
            if speed:
                grad_b = (b - mu_b) / (1.0 if natural else std**2)
                ws = [
                    wi + alpha_u * discount * delta * grad_b * xi if xi != 0.0 else wi
                    for wi, xi in zip(ws, phi, strict=True)
                ]
            discount *= gamma  # I <- gamma I
            ret += reward
            if kind != CELL_SAFE:
                break
            x, y = x2, y2  # S <- S'
        phi0 = features(feat, x0, y0)
        start = (dot(v, phi0), dot(u, phi0)) + ((logistic(dot(ws, phi0)),) if speed else ())
        episodes.append((outcome, t, ret, start, from_start))
    return ((u, v, ws) if speed else (u, v)), episodes


def monte_carlo_mean_heading(env, feat, u, episodes, max_steps, gen, std=0.0, ws=None):
    """Rollouts of the greedy, mean-heading policy theta = u . x(s) (no sampling): outcome
    counts and total steps; per step the noise pair only. std > 0: the stochastic policy
    theta = u . x(s) + std z, one normal for z before the noise pair. ws: the speed head's
    weights, the speed logistic(ws . x(s)) (std > 0: + std z_u, drawn after z)."""
    counts = [0, 0, 0]
    steps = 0
    for _ in range(episodes):
        x, y = env["start"]
        t, outcome = 0, OUTCOME_TIMEOUT
        while t < max_steps:
            theta = dot(u, features(feat, x, y))
            if std > 0.0:
                theta = theta + std * normal(gen)
            speed = 1.0
            if ws is not None:
                b = dot(ws, features(feat, x, y))
                if std > 0.0:
                    b = b + std * normal(gen)
                speed = logistic(b)
            n1, n2 = normal_pair(gen)
            x, y, kind = speed_step(env, x, y, theta, speed, n1, n2)
            t += 1
            if kind != CELL_SAFE:
                outcome = OUTCOME_GOAL if kind == CELL_GOAL else OUTCOME_FAIL
                break
        counts[outcome] += 1
        steps += t
    return counts, steps
