"""`riskrl evaluate`: foreign policies against exact values computed independently here, a run's
own policy.csv against estimate-risk, every bad-policy case, and the continuous helpers."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from riskrl.cli import app
from riskrl.envs.continuous import COMPASS_HEADINGS, classify, classify_many, move, move_many
from tests.conftest import grid_raw

cli = CliRunner()

# Free cells around the start, so policies can wander; one unsafe cell '#' inside.
LAYOUT = "......\n.S..#.\n......\n...G.."
MOVES = {0: (-1, 0), 1: (0, -1), 2: (1, 0), 3: (0, 1)}
SLIPS = {0: ((-1, -1), (-1, 1)), 1: ((-1, -1), (1, -1)), 2: ((1, -1), (1, 1)), 3: ((-1, 1), (1, 1))}


def invoke(*args):
    return cli.invoke(app, [str(a) for a in args])


def _exp(write_yaml, layout=LAYOUT, **risk):
    raw = grid_raw(layout)
    raw["risk"].update(risk)
    return write_yaml(raw)


def dense_chain(layout: str, pi: np.ndarray, p: float = 0.9, cap: int = 20):
    """Independent absorbing-chain values from the layout text: eq. 3 written out, a dense
    linear solve (I - Q) x = R for the uncapped P_fail, and the capped one by a distribution
    pushed ``cap`` steps. pi: (S, 4) action probabilities. Returns (uncapped, capped)."""
    rows = layout.split("\n")
    n_r, n_c = len(rows), len(rows[0])
    S = n_r * n_c
    T = np.zeros((S, S))
    kinds = "".join(rows)
    for s in range(S):
        if kinds[s] in "#G":
            continue
        r, c = divmod(s, n_c)
        for a in range(4):
            for (dr, dc), q in zip((MOVES[a], *SLIPS[a]), (p, (1 - p) / 2, (1 - p) / 2), strict=True):
                r2, c2 = min(max(r + dr, 0), n_r - 1), min(max(c + dc, 0), n_c - 1)
                T[s, r2 * n_c + c2] += pi[s, a] * q
    live = [s for s in range(S) if kinds[s] not in "#G"]
    unsafe = [s for s in range(S) if kinds[s] == "#"]
    Q = T[np.ix_(live, live)]
    R = T[np.ix_(live, unsafe)].sum(axis=1)
    uncapped = np.linalg.solve(np.eye(len(live)) - Q, R)
    start = live.index(kinds.index("S"))
    d = np.zeros(len(live))
    d[start] = 1.0
    capped = 0.0
    for _ in range(cap):
        capped += d @ R
        d = d @ Q
    return uncapped[start], capped


def _row(out):
    frame = pd.read_csv(out / "evaluation.csv")
    assert len(frame) == 1
    return frame.iloc[0]


def test_hand_made_policies_match_an_independent_chain(write_yaml, tmp_path):
    exp = _exp(write_yaml)
    S = 24
    rng = np.random.default_rng(5)
    actions = rng.integers(0, 4, S)
    actions[7] = 2  # S at (1, 1): start south, away from the unsafe cell
    np.save(tmp_path / "det.npy", actions)
    res = invoke("evaluate", exp, tmp_path / "det.npy", "--out", tmp_path / "e1", "--method", "exact")
    assert res.exit_code == 0, res.output
    unc, cap = dense_chain(LAYOUT, np.eye(4)[actions])
    r = _row(tmp_path / "e1")
    assert r.policy_kind == "deterministic" and r.start_action == "S"
    assert r.p_fail_exact_uncapped == pytest.approx(unc, abs=1e-10)
    assert r.p_fail_exact == pytest.approx(cap, abs=1e-10)
    # A randomised policy as a probability CSV (row, col, p_N..p_E), all safe cells listed.
    pi = rng.dirichlet(np.ones(4), S)
    cells = [(s // 6, s % 6) for s in range(S) if LAYOUT.replace("\n", "")[s] not in "#G"]
    frame = pd.DataFrame({"row": [c[0] for c in cells], "col": [c[1] for c in cells]})
    for i, a in enumerate("NWSE"):
        frame[f"p_{a}"] = [pi[r * 6 + c, i] for r, c in cells]
    frame.to_csv(tmp_path / "stoch.csv", index=False)
    res = invoke(
        "evaluate", exp, tmp_path / "stoch.csv", "--out", tmp_path / "e2", "--set", "risk.mc_episodes=20000"
    )
    assert res.exit_code == 0, res.output
    unc, cap = dense_chain(LAYOUT, pi)
    r = _row(tmp_path / "e2")
    assert r.policy_kind == "stochastic"
    assert r.p_fail_exact_uncapped == pytest.approx(unc, abs=1e-10)
    assert r.p_fail_exact == pytest.approx(cap, abs=1e-10)
    # Monte Carlo of the randomised policy (mc_grid_stochastic): seed 0's stream, 20,000
    # episodes; the exact capped value within 4.5 binomial standard errors (false alarm < 1e-5).
    se = np.sqrt(cap * (1 - cap) / 20_000)
    assert abs(r.p_fail_mc - cap) < 4.5 * se
    assert r.p_fail_mc_low <= r.p_fail_mc <= r.p_fail_mc_high
    # TD(0) is for deterministic policies here.
    res = invoke("evaluate", exp, tmp_path / "stoch.csv", "--out", tmp_path / "e3", "--method", "td")
    assert res.exit_code == 2 and "deterministic" in res.output and not (tmp_path / "e3").exists()


def test_a_runs_own_policy_gives_estimate_risks_numbers(write_yaml, tmp_path):
    exp = _exp(write_yaml, layout=grid_raw()["env"]["layout"])
    run = tmp_path / "run"
    assert invoke("run", exp, "--out", run).exit_code == 0
    summary = pd.read_csv(run / "risk_summary.csv")
    for seed in (0, 1):
        out = tmp_path / f"ev{seed}"
        res = invoke(
            "evaluate", run, run / "policy.csv", "--seed", seed, "--out", out, "--method", "exact,mc,td"
        )
        assert res.exit_code == 0, res.output
        r = _row(out)
        want = summary[summary.seed == seed].iloc[0]
        for col in ("p_fail_exact", "p_fail_exact_uncapped", "p_timeout_exact", "p_fail_mc", "p_fail_td"):
            assert r[col] == want[col], col  # exactly: same policy, same streams
        assert r.start_action == want.start_action
    res = invoke("evaluate", run, run / "policy.csv", "--out", tmp_path / "ev")
    assert res.exit_code == 2 and "several policies (seed 0, 1)" in res.output


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("row,col,action\n1,1,E\n", "no action for safe cell"),
        ("row,col,action\n1,1,X\n1,2,E\n", "'X' is not one of N, W, S, E"),
        ("row,col,action\n9,1,E\n", "outside the 3x5 map"),
        ("row,col,action\n1,1,E\n1,1,E\n1,2,E\n", "appears 2 times"),
        ("row,col,p_N,p_W,p_S,p_E\n1,1,0.5,0.6,0,0\n1,2,1,0,0,0\n", "sum to 1.1, not 1"),
        ("a,b\n1,2\n", "expected row, col and action"),
    ],
)
def test_bad_grid_csv_policies(write_yaml, tmp_path, content, message):
    exp = _exp(write_yaml, layout=grid_raw()["env"]["layout"])
    (tmp_path / "p.csv").write_text(content)
    res = invoke("evaluate", exp, tmp_path / "p.csv", "--out", tmp_path / "out")
    assert res.exit_code == 2 and message in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_bad_npy_policies(write_yaml, tmp_path):
    exp = _exp(write_yaml, layout=grid_raw()["env"]["layout"])
    for name, arr, message in (
        ("shape.npy", np.zeros(7, int), "shape (7,)"),
        ("range.npy", np.full(15, 4), "action 4 is not one of 0..3"),
    ):
        np.save(tmp_path / name, arr)
        res = invoke("evaluate", exp, tmp_path / name, "--out", tmp_path / "out")
        assert res.exit_code == 2 and message in res.output, res.output
    res = invoke("evaluate", exp, tmp_path / "missing.npy", "--out", tmp_path / "out")
    assert res.exit_code == 2 and "no such file" in res.output
    assert not (tmp_path / "out").exists()


CONT = {
    "name": "tiny-cont",
    "env": {"type": "continuous", "box": [0, 0, 1, 1], "obstacles": [[0.4, 0.0, 0.6, 0.5]],
            "goals": [[0.8, 0.0, 1.0, 0.2]], "start": [0.2, 0.3], "step": [0.1, 0.1], "noise_std": 0.03},
    "rewards": {"eta": [10.0]},
    "train": {"algorithm": "sarsa", "episodes": 100, "seeds": 1, "log_every": 10},
    "risk": {"episodes": 100, "log_every": 10, "mc_episodes": 4000, "max_steps": 60},
}  # fmt: skip

POLICY_MODULE = """
import numpy as np

def up_over(states):
    # N until above the obstacle, then E, then S into the goal once past it
    x, y = states[:, 0], states[:, 1]
    return np.where(x > 0.75, 2, np.where(y < 0.65, 0, 3))

def lattice(states):
    # the same policy read at the centres of a 10 x 10 lattice of the box
    c = (np.floor(np.clip(states, 0, 0.999) * 10) + 0.5) / 10
    return up_over(c)

def hover(states):
    # towards (0.27, 0.3) along the larger displacement: it hovers there until the noise pushes
    # it into the obstacle (x >= 0.4): P_timeout 0.81 within 60 steps, E[T] ~ 280
    dx, dy = states[:, 0] - 0.27, states[:, 1] - 0.3
    return np.where(np.abs(dx) > np.abs(dy), np.where(dx < 0, 3, 1), np.where(dy < 0, 0, 2))

def wrong_shape(states):
    return np.zeros((len(states), 1), dtype=int)

def raises(states):
    raise ValueError("no idea")

def bad_action(states):
    return np.full(len(states), 5)
"""


@pytest.fixture
def cont(write_yaml, tmp_path, monkeypatch):
    (tmp_path / "mypolicy.py").write_text(POLICY_MODULE)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield write_yaml(CONT)
    sys.modules.pop("mypolicy", None)


def test_continuous_callable_and_lattice(cont, tmp_path):
    res = invoke("evaluate", cont, "mypolicy:lattice", "--out", tmp_path / "c1")
    assert res.exit_code == 0, res.output
    a = _row(tmp_path / "c1")
    # The same cell policy as a lattice CSV, evaluated in the Numba kernel.
    c = (np.arange(10) + 0.5) / 10
    gx, gy = np.meshgrid(c, c, indexing="ij")
    acts = np.where(gx > 0.75, 2, np.where(gy < 0.65, 0, 3)).ravel()
    pd.DataFrame({"x": gx.ravel(), "y": gy.ravel(), "action": np.array(list("NWSE"))[acts]}).to_csv(
        tmp_path / "lat.csv", index=False
    )
    res = invoke("evaluate", cont, tmp_path / "lat.csv", "--out", tmp_path / "c2")
    assert res.exit_code == 0, res.output
    b = _row(tmp_path / "c2")
    assert (a.policy_kind, b.policy_kind) == ("callable", "lattice")
    assert a.p_fail_dp == b.p_fail_dp  # the same cell policy in the DP model
    # Two Monte Carlo estimates (different noise streams, 4,000 episodes each) of one policy:
    # within 4.5 standard errors of their difference (false alarm < 1e-5).
    p = 0.5 * (a.p_fail_mc + b.p_fail_mc)
    assert abs(a.p_fail_mc - b.p_fail_mc) <= 4.5 * np.sqrt(2 * p * (1 - p) / 4000) + 1e-9
    assert a.mc_episodes == b.mc_episodes == 4000


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        ("mypolicy:wrong_shape", "returned shape (1, 1) for 1 states"),
        ("mypolicy:raises", "raised ValueError: no idea"),
        ("mypolicy:bad_action", "action 5 is not one of 0..3"),
        ("mypolicy:absent", "has no function absent"),
        ("nomodule:f", "importing nomodule failed"),
    ],
)
def test_bad_callables(cont, tmp_path, policy, message):
    res = invoke("evaluate", cont, policy, "--out", tmp_path / "out")
    assert res.exit_code == 2 and message in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_a_lattice_must_cover_the_box(cont, tmp_path):
    c = (np.arange(5) + 0.5) / 10  # cells over [0, 0.5] only
    gx, gy = np.meshgrid(c, c, indexing="ij")
    pd.DataFrame({"x": gx.ravel(), "y": gy.ravel(), "action": "N"}).to_csv(
        tmp_path / "small.csv", index=False
    )
    res = invoke("evaluate", cont, tmp_path / "small.csv", "--out", tmp_path / "out")
    assert res.exit_code == 2 and "not the box" in res.output and not (tmp_path / "out").exists()


def test_vectorised_move_and_classify_are_the_scalar_ones():
    """1,000 random steps around the tiny world (seed 0), segment test on and off."""
    rng = np.random.default_rng(0)
    box = np.array(CONT["env"]["box"], float)
    obstacles = np.array(CONT["env"]["obstacles"], float)
    goals = np.array(CONT["env"]["goals"], float)
    beta = 0.1 * np.array(COMPASS_HEADINGS)  # the (A, 2) moves table of step (0.1, 0.1)
    x, y = rng.uniform(-0.1, 1.1, (2, 1000))
    a = rng.integers(0, 4, 1000)
    n1, n2 = rng.standard_normal((2, 1000))
    x2, y2 = move_many(beta, 0.03, x, y, a, n1, n2)
    for i in range(1000):
        assert (x2[i], y2[i]) == move(beta, 0.03, x[i], y[i], a[i], n1[i], n2[i])
    for segment in (False, True):
        kinds = classify_many(box, obstacles, goals, segment, x, y, x2, y2)
        want = [classify(box, obstacles, goals, segment, x[i], y[i], x2[i], y2[i]) for i in range(1000)]
        np.testing.assert_array_equal(kinds, want)
        assert len(set(want)) == 3  # every kind occurs: the test is not vacuous


def dense_horizon_values(layout: str, actions: np.ndarray, p: float = 0.9, cap: int = 20) -> dict:
    """Independent exact values of a deterministic policy from the layout text (as
    ``dense_chain``): within the cap, the distribution pushed ``cap`` steps -- P(goal), P(unsafe),
    P(running) and E[min(T, cap)] = sum over t < cap of P(T > t) -- and uncapped, from the
    fundamental matrix N = (I - Q)^-1: P(goal) = N R_goal, E[T] = N 1."""
    rows = layout.split("\n")
    n_r, n_c = len(rows), len(rows[0])
    kinds = "".join(rows)
    S = n_r * n_c
    T = np.zeros((S, S))
    for s in range(S):
        if kinds[s] in "#G":
            continue
        r, c = divmod(s, n_c)
        a = int(actions[s])
        for (dr, dc), q in zip((MOVES[a], *SLIPS[a]), (p, (1 - p) / 2, (1 - p) / 2), strict=True):
            r2, c2 = min(max(r + dr, 0), n_r - 1), min(max(c + dc, 0), n_c - 1)
            T[s, r2 * n_c + c2] += q
    live = [s for s in range(S) if kinds[s] not in "#G"]
    Q = T[np.ix_(live, live)]
    to_goal = T[np.ix_(live, [s for s in range(S) if kinds[s] == "G"])].sum(axis=1)
    to_unsafe = T[np.ix_(live, [s for s in range(S) if kinds[s] == "#"])].sum(axis=1)
    start = live.index(kinds.index("S"))
    d = np.zeros(len(live))
    d[start] = 1.0
    out = {"p_goal": 0.0, "p_fail": 0.0, "steps": 0.0}
    for _ in range(cap):
        out["steps"] += d.sum()
        out["p_goal"] += d @ to_goal
        out["p_fail"] += d @ to_unsafe
        d = d @ Q
    out["p_timeout"] = d.sum()
    N = np.linalg.inv(np.eye(len(live)) - Q)
    out["p_goal_uncapped"] = (N @ to_goal)[start]
    out["steps_uncapped"] = N[start].sum()
    return out


# Around S a 4-cycle (S -> W -> N -> E -> S) that only slips let out; elsewhere S, then along
# the bottom row to G. Cells 0-23 of LAYOUT, row-major.
CYCLE = np.array([3, 2, 2, 2, 2, 2, 0, 1, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 3, 3, 3, 1, 1, 1])


def test_exact_values_say_their_horizon_and_capped_ones_match_monte_carlo(write_yaml, tmp_path):
    """A looping policy (P_timeout 0.66 within the 20-step cap): evaluate's travel_return_exact
    and steps_exact are the capped episode's, as travel_return_mc and steps_mc estimate, and the
    uncapped travel return is beside them, each equal to the independent chain above (1e-9).
    Monte Carlo: seed of the policy's own streams, 20,000 episodes; a capped travel return lies
    in [-20, 4] and steps in [1, 20], so their standard errors are at most 12 / sqrt(20,000) and
    9.5 / sqrt(20,000): each within 4.5 of those of the exact value (false alarm < 1e-5)."""
    exp = _exp(write_yaml)
    np.save(tmp_path / "cycle.npy", CYCLE)
    res = invoke(
        "evaluate", exp, tmp_path / "cycle.npy", "--out", tmp_path / "e", "--set", "risk.mc_episodes=20000"
    )
    assert res.exit_code == 0, res.output
    r = _row(tmp_path / "e")
    want = dense_horizon_values(LAYOUT, CYCLE)
    travel = -want["steps"] + 5.0 * want["p_goal"]  # step cost 1, goal reward 5
    travel_uncapped = -want["steps_uncapped"] + 5.0 * want["p_goal_uncapped"]
    assert want["p_timeout"] > 0.5 and travel - travel_uncapped > 20  # it loops: the cap matters
    assert r.p_timeout_exact == pytest.approx(want["p_timeout"], abs=1e-9)
    assert r.steps_exact == pytest.approx(want["steps"], abs=1e-9)
    assert r.travel_return_exact == pytest.approx(travel, abs=1e-9)
    assert r.travel_return_exact_uncapped == pytest.approx(travel_uncapped, abs=1e-9)
    n = 20_000
    assert abs(r.travel_return_mc - r.travel_return_exact) <= 4.5 * 12 / np.sqrt(n)
    assert abs(r.steps_mc - r.steps_exact) <= 4.5 * 9.5 / np.sqrt(n)
    # The summary says which value is for which horizon.
    assert f"exact, within 20 steps: P_fail 0.000000, P_timeout {r.p_timeout_exact:.6f}, " in res.output
    assert f"travel return {travel:.4f}" in res.output
    assert f"exact, uncapped: P_fail 0.000000, travel return {travel_uncapped:.4f}" in res.output
    assert "Monte Carlo, within 20 steps: " in res.output
    assert list(pd.read_csv(tmp_path / "e" / "evaluation.csv").columns[-3:]) == [
        "travel_return_exact", "steps_exact", "travel_return_exact_uncapped"
    ]  # fmt: skip


def test_dp_values_within_the_cap_and_uncapped(cont):
    """The DP model's values of a policy that hovers (most episodes reach the 60-step cap):
    within the cap the outcomes add up to 1 and the travel return is the capped episode's,
    far from the uncapped one; evaluate_dp's horizon H (the Monte Carlo event): one step at
    H = 1, and E[min(T, H + 1)] - E[min(T, H)] = P(still running after H steps), each
    horizon from its own pass (1e-12). A coarse 30 x 30 DP grid keeps it fast."""
    from riskrl.base.config import load_experiment
    from riskrl.exact.continuous_dp import DPSolution, evaluate_dp
    from riskrl.worlds import world_of
    from riskrl.worlds.continuous_eval import actions_of, dp_values
    from riskrl.worlds.foreign import Selection

    world = world_of(load_experiment(cont))
    pol = world.foreign.read_policy("mypolicy:hover", Selection())
    dp = dp_values(world, pol, lambda _: None, resolution=30)
    assert dp["p_fail_dp"] + dp["p_goal_dp"] + dp["p_timeout_dp"] == pytest.approx(1.0, abs=1e-9)
    assert dp["p_timeout_dp"] > 0.5 and dp["steps_dp"] <= 60 < dp["steps_dp_uncapped"]
    assert dp["p_fail_dp_uncapped"] > dp["p_fail_dp"] + 0.5
    assert dp["travel_return_dp"] == pytest.approx(-dp["steps_dp"] + 5.0 * dp["p_goal_dp"], abs=1e-12)
    ref = world.dp_reference(30)
    cx, cy = ref.grid.centres()
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    cells = actions_of(pol, np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    sol = DPSolution(0.0, cells, 3, np.zeros(4), np.zeros(gx.shape), 0)  # E at I, as hover
    at = [evaluate_dp(ref.grid, ref.kernel, sol, max_steps=10, horizon=h) for h in range(1, 8)]
    assert at[0]["steps_dp_capped"] == 1.0
    for h in range(6):
        step = at[h + 1]["steps_dp_capped"] - at[h]["steps_dp_capped"]
        assert step == pytest.approx(at[h]["p_timeout_dp_capped"], abs=1e-12)
        assert at[h + 1]["p_fail_dp_capped"] >= at[h]["p_fail_dp_capped"]
