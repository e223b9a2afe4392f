"""env.type finite: a model written by hand, solved by riskrl, against values computed here.

The hand model: from the start 0, three actions lead into three routes.

* action 0 "dash": one step, to the goal with 0.7, to the unsafe state with 0.3;
* action 1 "lane": five steps down a chain, the last one to the goal with 0.95, unsafe 0.05;
* action 2 "detour": ten steps down a longer chain, always to the goal.

With lambda = 1 and R^G = 10 the three deterministic policies have (P_fail, J) = (0.3, 6),
(0.05, 4.5) and (0, 0); every other policy is a mixture of them. The optimum of Problem 1 is
the upper concave hull of these points, whose slopes 6 and 90 are the breakpoints and the
multipliers eta*. These numbers are computed in this file from the routes above, not by riskrl.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from riskrl.base.config import load_experiment
from riskrl.envs.finite import as_finite, finite_model
from riskrl.worlds import world_of

REPO = Path(__file__).resolve().parents[1]
SAFE, UNSAFE, GOAL = 0, 1, 2
LANE, DETOUR = 5, 10  # steps of the two long routes
ROUTES = {"dash": (1, 0.3), "lane": (LANE, 0.05), "detour": (DETOUR, 0.0)}  # steps, P_fail
STEP_COST, GOAL_REWARD = 1.0, 10.0


def hand_model() -> dict[str, np.ndarray]:
    """The arrays of the module docstring's model (K = 2; a single successor padded with 0)."""
    lane = list(range(1, LANE))  # lane states 1..4 (step 1 enters state 1)
    detour = list(range(LANE, LANE + DETOUR - 1))  # detour states 5..13
    unsafe, goal = LANE + DETOUR - 1, LANE + DETOUR
    n = goal + 1
    nxt = np.zeros((n, 3, 2), dtype=np.int64)
    prob = np.zeros((n, 3, 2))
    kind = np.zeros(n, dtype=np.int64)
    kind[unsafe], kind[goal] = UNSAFE, GOAL

    def always(s: int, succ: list[int], p: list[float]) -> None:
        for a in range(3):
            nxt[s, a, : len(succ)], prob[s, a, : len(p)] = succ, p

    nxt[0, 0], prob[0, 0] = (goal, unsafe), (0.7, 0.3)
    nxt[0, 1], prob[0, 1] = (lane[0], lane[0]), (1.0, 0.0)
    nxt[0, 2], prob[0, 2] = (detour[0], detour[0]), (1.0, 0.0)
    for i, s in enumerate(lane):
        always(
            s,
            [lane[i + 1]] if i + 1 < len(lane) else [goal, unsafe],
            [1.0] if i + 1 < len(lane) else [0.95, 0.05],
        )
    for i, s in enumerate(detour):
        always(s, [detour[i + 1] if i + 1 < len(detour) else goal], [1.0])
    for s in (unsafe, goal):
        always(s, [s], [1.0])
    return {
        "next_state": nxt, "prob": prob, "kind": kind, "start": np.int64(0),
        "action_names": np.array(["dash", "lane", "detour"]),
    }  # fmt: skip


def hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The upper concave hull of (P_fail, J) points, by P_fail ascending."""
    pts = sorted(points)
    out: list[tuple[float, float]] = []
    for p in pts:
        while len(out) >= 2:
            (x1, y1), (x2, y2) = out[-2], out[-1]
            if (y2 - y1) * (p[0] - x1) <= (p[1] - y1) * (x2 - x1):
                out.pop()
            else:
                break
        out.append(p)
    return out


def optimum(delta: float) -> tuple[float, float]:
    """J*(Delta) and eta* (the hull's slope at Delta) of the hand model, from ROUTES."""
    pts = [(p, -STEP_COST * steps + GOAL_REWARD * (1 - p)) for steps, p in ROUTES.values()]
    h = hull(pts)
    if delta >= h[-1][0]:
        return h[-1][1], 0.0
    for (x1, y1), (x2, y2) in zip(h, h[1:], strict=False):
        if x1 <= delta <= x2:
            slope = (y2 - y1) / (x2 - x1)
            return y1 + slope * (delta - x1), slope
    raise AssertionError("infeasible")


def experiment(tmp_path: Path, arrays: dict | None = None, **extra) -> Path:
    np.savez(tmp_path / "model.npz", **(arrays or hand_model()))
    cfg = {
        "name": "hand",
        "env": {"type": "finite", "model": "model.npz"},
        "rewards": {"step_cost": STEP_COST, "goal_reward": GOAL_REWARD, "eta": [5.0, 40.0, 300.0]},
        "train": {
            "algorithm": "q_learning",
            "episodes": 10000,
            "seeds": 2,
            "log_every": 100,
            "schedule": {"type": "constant", "value": 0.1},
        },  # fmt: skip
        "risk": {
            "episodes": 20000,
            "mc_episodes": 20000,
            "log_every": 100,
            "max_steps": 100,
            "schedule": {"type": "constant", "value": 0.01},
        },  # fmt: skip
        **extra,
    }
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def riskrl(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The command run in ``cwd`` in this process (Typer's runner: the CLI's error handling and
    exit codes, without a process start-up of a few seconds each); ``RISKRL_SUBPROCESS=1`` runs
    it as ``python -m riskrl`` instead."""
    if os.environ.get("RISKRL_SUBPROCESS") == "1":
        cmd = [sys.executable, "-m", "riskrl", "-q", *args]
        return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600)
    from tests.faults.helpers import inproc

    here = os.getcwd()
    os.chdir(cwd)
    try:
        return inproc(*args)
    finally:
        os.chdir(here)


def test_hull_of_the_hand_model():
    # The numbers the docstring states, from the routes (guards this file's own arithmetic).
    assert optimum(0.1) == pytest.approx((4.5 + 6 * 0.05, 6.0))
    assert optimum(0.02) == pytest.approx((90 * 0.02, 90.0))


def test_solve_gives_the_hand_optimum(tmp_path):
    exp = experiment(tmp_path)
    deltas = [0.02, 0.05, 0.1, 0.2]
    out = tmp_path / "solved"
    res = riskrl("solve", str(exp), "--delta", *map(str, deltas), "--out", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    con = pd.read_csv(out / "constrained.csv")
    for d, row in zip(deltas, con.itertuples(), strict=True):
        j, eta = optimum(d)
        assert row.feasible
        assert row.travel_return == pytest.approx(j, abs=1e-9)
        assert row.p_fail == pytest.approx(d, abs=1e-9)
        if d not in (0.05,):  # at a vertex the dual is any slope between its two edges
            assert row.eta_dual == pytest.approx(eta, abs=1e-6)
    bp = pd.read_csv(out / "breakpoints.csv")
    assert bp["eta_low"].tolist() == pytest.approx([0.0, 6.0, 90.0], abs=1e-6)
    assert bp["p_fail"].tolist() == pytest.approx([0.3, 0.05, 0.0], abs=1e-12)
    assert bp["start_action"].tolist() == ["dash", "lane", "detour"]
    opt = pd.read_csv(out / "optimal.csv")
    assert opt["start_action"].tolist() == ["dash", "lane", "detour"]  # eta 5, 40, 300


def test_inline_arrays_equal_the_file(tmp_path):
    arrays = hand_model()
    inline = {k: (v.tolist() if k != "start" else int(v)) for k, v in arrays.items()}
    path = tmp_path / "inline.yaml"
    cfg = yaml.safe_load(experiment(tmp_path).read_text())
    cfg["env"] = {"type": "finite", "arrays": inline}
    path.write_text(yaml.safe_dump(cfg))
    a = world_of(load_experiment(path)).model
    b = world_of(load_experiment(tmp_path / "hand.yaml")).model
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_run_learns_and_estimates_against_exact(tmp_path):
    # Seeds 0, 1; 10,000 training episodes at epsilon = alpha = 0.1; MC 20,000 episodes: the
    # exact value inside MC's 95% Wilson interval widened by 1e-3; TD(0) 20,000 episodes at
    # step size 0.01: within 0.03 (its stationary noise, sd ~ sqrt(0.01 / 2 * p(1-p)) ~ 0.015).
    exp = experiment(tmp_path)
    res = riskrl("run", str(exp), "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    s = pd.read_csv(tmp_path / "run" / "risk_summary.csv")
    assert set(s["start_action"]) <= {"dash", "lane", "detour"}
    assert (s["p_fail_mc_low"] - 1e-3 <= s["p_fail_exact"]).all()
    assert (s["p_fail_exact"] <= s["p_fail_mc_high"] + 1e-3).all()
    assert np.abs(s["p_fail_td"] - s["p_fail_exact"]).max() < 0.03
    # At eta 300 the lane loses 10.5 to the detour: Q-learning finds the detour.
    assert (s.loc[s["eta"] == 300.0, "start_action"] == "detour").all()
    pol = pd.read_csv(tmp_path / "run" / "policy.csv")
    assert list(pol.columns) == ["eta", "seed", "state", "action"]


def test_changed_model_file_is_refused(tmp_path):
    exp = experiment(tmp_path)
    res = riskrl("train", str(exp), "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    arrays = hand_model()
    arrays["prob"][0, 0] = (0.6, 0.4)
    np.savez(tmp_path / "model.npz", **arrays)
    res = riskrl("estimate-risk", str(tmp_path / "run"), cwd=tmp_path)
    assert res.returncode == 2
    assert "model.npz has changed since this experiment was recorded" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run" / "risk_summary.csv").exists()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda a: a["prob"].__setitem__((0, 1, 1), 0.5), "prob[0, 1]: sums to 1.5, not 1"),
        (lambda a: a["next_state"].__setitem__((2, 0, 0), 99), "next_state[2, 0, 0]: 99 is not a state"),
        (lambda a: a["kind"].__setitem__(3, 7), "kind[3]: 7 is not 0 (safe), 1 (unsafe) or 2 (goal)"),
        (lambda a: a.__setitem__("start", np.int64(15)), "start: state 15 is terminal"),
        (lambda a: a.pop("kind"), "missing array(s) kind"),
        (
            lambda a: a.__setitem__("action_names", np.array(["x", "x", "y"])),
            "action_names: names must be distinct",
        ),
    ],
)
def test_bad_model_one_line_exit_2(tmp_path, change, message):
    arrays = hand_model()
    change(arrays)
    exp = experiment(tmp_path, arrays)
    res = riskrl("train", str(exp), "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    line = res.stderr.strip()
    assert len(line.splitlines()) == 1 and "model.npz" in line and message in line, line
    assert not (tmp_path / "run").exists()


def test_start_distribution_kernels_against_exact():
    # A two-start model: start 0 (the dash, P_fail 0.3) with 0.25, start 1 (safe to the goal)
    # with 0.75: exact P_fail 0.075. MC of 200,000 episodes (seed stream of riskrl.base.rng,
    # index 0) within 4 standard errors; TD(0) of V(I) = the start-weighted mean within 0.02.
    from riskrl.algorithms.common import RewardSpec, TDSpec
    from riskrl.algorithms.mc import mc_grid
    from riskrl.algorithms.td import td_grid
    from riskrl.base import rng as rngmod
    from riskrl.envs.finite import start_value
    from riskrl.exact.grid import evaluate_policy

    nxt = np.array([[[3, 2]], [[3, 3]], [[2, 2]], [[3, 3]]], dtype=np.int64)
    prob = np.array([[[0.7, 0.3]], [[1.0, 0.0]], [[1.0, 0.0]], [[1.0, 0.0]]])
    kind = np.array([SAFE, SAFE, UNSAFE, GOAL])
    model = finite_model(nxt, prob, kind, np.array([0.25, 0.75, 0.0, 0.0]))
    policy = np.zeros((1, 4), dtype=np.int64)
    assert start_value(model, evaluate_policy(model, policy[0]).p_fail) == pytest.approx(0.075)
    streams = rngmod.stream_states(0, [0], rngmod.PHASE_MC)
    n = 200_000
    mc = mc_grid(model, policy, RewardSpec(1.0, 10.0), n, 100, streams)
    p = mc.counts[0, 1] / n
    assert abs(p - 0.075) < 4 * np.sqrt(0.075 * 0.925 / n)
    alpha = np.full(20000, 0.01)
    spec = TDSpec(max_steps=100, timeout_fail=True, log_every=100)
    v, trace, _ = td_grid(model, policy, alpha, spec, rngmod.stream_states(0, [0], rngmod.PHASE_TD))
    assert abs(trace[0, -1] - (0.25 * v[0, 0] + 0.75 * v[0, 1])) < 1e-12
    assert abs(trace[0, -1] - 0.075) < 0.02


def test_grid_as_finite_model_trains_byte_identical(tmp_path):
    # The fast grid path and the general finite path share one kernel source: the paper grid's
    # arrays as an env.type finite model give the same Q tables and train.csv.
    grid = REPO / "experiments" / "quick-grid.yaml"
    m = world_of(load_experiment(grid)).model
    f = as_finite(m)
    np.savez(tmp_path / "g.npz", next_state=f.next_state, prob=f.prob, kind=f.kind, start=np.int64(f.start),
             action_names=np.array(["N", "W", "S", "E"]))  # fmt: skip
    cfg = yaml.safe_load(grid.read_text())
    cfg["env"] = {"type": "finite", "model": "g.npz"}
    (tmp_path / "g.yaml").write_text(yaml.safe_dump(cfg))
    small = ["--set", "train.episodes=3000", "--set", "train.seeds=2"]
    for exp, out in ((grid, "a"), (tmp_path / "g.yaml", "b")):
        res = riskrl("train", str(exp), *small, "--out", str(tmp_path / out), cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    for name in ("q.npz", "train.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


@pytest.mark.parametrize("max_block", [400, 2])
@pytest.mark.parametrize("seed", range(5))
def test_topological_solve_equals_superlu(seed, max_block, monkeypatch):
    # Random models (seeded) with cycles, self-loops, states that never terminate under the policy
    # and a start distribution: a FiniteModel's evaluation (Tarjan order, block solves) equals
    # the SuperLU path that grids take, to 1e-10, with the same infinite expected steps; with
    # max_block 2 the policies with a longer cycle fall back to SuperLU.
    from riskrl.envs.grid import GridModel
    from riskrl.exact import topological
    from riskrl.exact.grid import evaluate_policy

    monkeypatch.setattr(topological, "MAX_BLOCK", max_block)
    rng = np.random.default_rng(seed)
    n, a, k = 300, 3, 3
    kind = np.zeros(n, dtype=np.int64)
    kind[rng.choice(n, 20, replace=False)] = UNSAFE
    kind[rng.choice(np.flatnonzero(kind == SAFE), 10, replace=False)] = GOAL
    nxt = rng.integers(0, n, size=(n, a, k))
    local = np.clip(np.arange(n)[:, None, None] + rng.integers(-3, 4, size=(n, a, k)), 0, n - 1)
    nxt = np.where(rng.random((n, a, k)) < 0.8, local, nxt)  # mostly local moves: long cycles
    trap = rng.choice(np.flatnonzero(kind == SAFE), 5, replace=False)
    nxt[trap] = trap[:, None, None]  # self-loops that never terminate
    prob = rng.dirichlet(np.ones(k), size=(n, a))
    safe = np.flatnonzero(kind == SAFE)
    start = np.zeros(n)
    start[safe[:4]] = 0.25
    fm = finite_model(nxt, prob, kind, start)
    gm = GridModel(fm.next_state, fm.cdf, fm.prob, fm.kind, fm.start)
    policy = rng.integers(0, a, size=n)
    x, y = evaluate_policy(fm, policy), evaluate_policy(gm, policy)
    for u, v in zip(x, y, strict=True):
        np.testing.assert_array_equal(np.isinf(u), np.isinf(v))
        np.testing.assert_allclose(np.where(np.isinf(u), 0, u), np.where(np.isinf(v), 0, v), atol=1e-10)
    assert np.isinf(x.steps[trap]).all()


def test_racetrack_learned_policies_mc_and_td_against_exact(tmp_path):
    # experiments/racetrack-tiny.yaml, seeds 0-1, 20,000 training episodes: every learned greedy
    # policy's MC P_fail (20,000 episodes) holds the exact value in its 95% Wilson interval
    # widened by 1e-3, and TD(0) (20,000 episodes, step size 0.01) is within 0.03 of it.
    tiny = REPO / "experiments" / "racetrack-tiny.yaml"
    sets = [
        "train.seeds=2",
        "risk.mc_episodes=20000",
        "risk.schedule.type=constant",
        "risk.schedule.value=0.01",
    ]
    args = [x for item in sets for x in ("--set", item)]
    res = riskrl("run", str(tiny), *args, "--out", str(tmp_path / "rt"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    s = pd.read_csv(tmp_path / "rt" / "risk_summary.csv")
    assert len(s) == 6 and s["p_fail_exact"].notna().all()
    assert (s["p_fail_mc_low"] - 1e-3 <= s["p_fail_exact"]).all()
    assert (s["p_fail_exact"] <= s["p_fail_mc_high"] + 1e-3).all()
    assert np.abs(s["p_fail_td"] - s["p_fail_exact"]).max() < 0.03
    assert set(s["start_action"]) <= set(world_of(load_experiment(tiny)).action_names)


def _write_prism(tmp_path: Path, arrays: dict) -> Path:
    """The hand model as PRISM writes an explicit MDP: transitions of prob > 0 only, terminal
    states without choices, labels init / unsafe / goal (an independent writer of the format)."""
    nxt, prob, kind = arrays["next_state"], arrays["prob"], arrays["kind"]
    names = [str(a) for a in arrays["action_names"]]
    lines, choices = [], 0
    for s in range(len(kind)):
        if kind[s] != SAFE:
            continue
        for a in range(nxt.shape[1]):
            choices += 1
            for k in range(nxt.shape[2]):
                if prob[s, a, k] > 0:
                    lines.append(f"{s} {a} {nxt[s, a, k]} {float(prob[s, a, k])!r} {names[a]}")
    (tmp_path / "m.tra").write_text(f"{len(kind)} {choices} {len(lines)}\n" + "\n".join(lines) + "\n")
    lab = ['0="init" 1="deadlock" 2="unsafe" 3="goal"', "0: 0"]
    lab += [f"{s}: {2 if kind[s] == UNSAFE else 3}" for s in range(len(kind)) if kind[s] != SAFE]
    (tmp_path / "m.lab").write_text("\n".join(lab) + "\n")
    return tmp_path / "m.tra"


def test_prism_export_solves_like_the_npz(tmp_path):
    arrays = hand_model()
    exp = experiment(tmp_path, arrays)
    _write_prism(tmp_path, arrays)
    cfg = yaml.safe_load(exp.read_text())
    cfg["env"] = {"type": "finite", "model": "m.tra"}
    (tmp_path / "prism.yaml").write_text(yaml.safe_dump(cfg))
    for name, out in (("hand.yaml", "a"), ("prism.yaml", "b")):
        res = riskrl("solve", name, "--delta", "0.02", "0.1", "--out", out, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    for table in ("breakpoints.csv", "constrained.csv", "optimal.csv"):
        a, b = (pd.read_csv(tmp_path / d / table) for d in ("a", "b"))
        pd.testing.assert_frame_equal(a, b, check_exact=False, atol=1e-12)


def test_prism_bad_file_one_line(tmp_path):
    arrays = hand_model()
    experiment(tmp_path, arrays)
    tra = _write_prism(tmp_path, arrays)
    text = tra.read_text().splitlines()
    text[3] = "2 0 1"  # a transition line without its probability
    tra.write_text("\n".join(text) + "\n")
    cfg = yaml.safe_load((tmp_path / "hand.yaml").read_text())
    cfg["env"] = {"type": "finite", "model": "m.tra"}
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(cfg))
    res = riskrl("solve", "p.yaml", "--out", "o", cwd=tmp_path)
    assert res.returncode == 2
    line = res.stderr.strip()
    assert (
        len(line.splitlines()) == 1 and "m.tra: line 4: expected 's choice t probability [action]'" in line
    ), line
    assert not (tmp_path / "o").exists()


def test_evaluate_a_runs_policy_file_gives_its_exact_values(tmp_path):
    # riskrl evaluate on a finite model reads policy.csv by its state column: the exact P_fail
    # of run (eta 40, seed 1) equals what estimate-risk wrote for that run.
    exp = experiment(tmp_path)
    res = riskrl("run", str(exp), "--set", "risk.mc_episodes=0", "--set", "risk.episodes=0", "--out", "run",
                 cwd=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    res = riskrl("evaluate", str(exp), "run/policy.csv", "--eta", "40", "--seed", "1", "--method", "exact",
                 "--out", "ev", cwd=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    ev = pd.read_csv(tmp_path / "ev" / "evaluation.csv")
    s = pd.read_csv(tmp_path / "run" / "risk_summary.csv")
    want = s[(s["eta"] == 40.0) & (s["seed"] == 1)].iloc[0]
    assert ev["p_fail_exact"].iloc[0] == want["p_fail_exact"]
    assert ev["start_action"].iloc[0] == want["start_action"]
    bad = tmp_path / "bad.csv"
    safe = np.flatnonzero(hand_model()["kind"] == SAFE)
    bad.write_text("state,action\n" + "".join(f"{s},{'fly' if s == 3 else 'lane'}\n" for s in safe))
    res = riskrl("evaluate", str(exp), str(bad), "--out", "ev2", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert "line 5: action 'fly' is not one of dash, lane, detour" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_evaluate_robust_brackets_the_exact_p_fail(tmp_path):
    # The paper grid's layout (quick-grid), solve's optimal policy at eta 15: the interval model's
    # worst / best P_fail over success_prob in [0.85, 0.95] bracket the exact P_fail of the same
    # policy at success_prob 0.85, 0.9 and 0.95 (each its own evaluate run). Also the racetrack
    # (success = 1 - slip) and the refusals.
    grid = REPO / "experiments" / "quick-grid.yaml"
    assert riskrl("solve", str(grid), "--out", "s", cwd=tmp_path).returncode == 0
    res = riskrl("evaluate", str(grid), "s/optimal_policy.csv", "--eta", "15", "--method", "exact",
                 "--robust", "success_prob=0.85:0.95", "--out", "r", cwd=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    r = pd.read_csv(tmp_path / "r" / "evaluation.csv").iloc[0]
    assert r["robust_success_prob"] == "0.85:0.95"
    for p in (0.85, 0.9, 0.95):
        res = riskrl("evaluate", str(grid), "s/optimal_policy.csv", "--eta", "15", "--method", "exact",
                     "--set", f"env.success_prob={p}", "--out", f"e{p}", cwd=tmp_path)  # fmt: skip
        exact = pd.read_csv(tmp_path / f"e{p}" / "evaluation.csv")["p_fail_exact_uncapped"].iloc[0]
        assert r["p_fail_robust_best_uncapped"] - 1e-12 <= exact <= r["p_fail_robust_worst_uncapped"] + 1e-12
    assert r["p_fail_robust_worst_uncapped"] > r["p_fail_exact_uncapped"] > r["p_fail_robust_best_uncapped"]
    tiny = REPO / "experiments" / "racetrack-tiny.yaml"
    assert riskrl("solve", str(tiny), "--out", "ts", cwd=tmp_path).returncode == 0
    res = riskrl("evaluate", str(tiny), "ts/optimal_policy.csv", "--eta", "10", "--method", "exact",
                 "--robust", "success_prob=0.85:0.95", "--out", "tr", cwd=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    t = pd.read_csv(tmp_path / "tr" / "evaluation.csv").iloc[0]
    assert (
        t["p_fail_robust_best_uncapped"] <= t["p_fail_exact_uncapped"] <= t["p_fail_robust_worst_uncapped"]
    )  # slip 0.1
    for bad, says in (
        ("slip=0.1:0.2", "expected success_prob=LO:HI"),
        ("success_prob=0.9:0.8", "0 <= LO <= HI <= 1"),
    ):
        args = ["s/optimal_policy.csv", "--eta", "15", "--robust", bad, "--out", "x"]
        res = riskrl("evaluate", str(grid), *args, cwd=tmp_path)
        assert res.returncode == 2 and says in res.stderr and len(res.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "x").exists()


def test_solve_robust_tables_read_back(tmp_path):
    # solve --robust on racetrack-tiny, success_prob in [0.8, 0.95]: robust_policy.csv read back
    # has, by exact.robust.robust_evaluate, the worst-case P_fail robust_optimal.csv reports (to
    # 1e-12), and each nominal optimal policy's P_fail is at most its own worst case.
    from riskrl.exact.robust import robust_evaluate, slip_intervals

    tiny = REPO / "experiments" / "racetrack-tiny.yaml"
    res = riskrl("solve", str(tiny), "--robust", "success_prob=0.8:0.95", "--out", "s", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    rob = pd.read_csv(tmp_path / "s" / "robust_optimal.csv")
    pol = pd.read_csv(tmp_path / "s" / "robust_policy.csv")
    world = world_of(load_experiment(tiny))
    imodel = slip_intervals(world.model, 0.8, 0.95)
    for eta, row in zip(world.exp.rewards.eta, rob.itertuples(), strict=True):
        mine = pol[pol["eta"] == eta]
        policy = np.zeros(world.n_states, dtype=np.int64)
        policy[mine["state"].to_numpy()] = [world.action_names.index(a) for a in mine["action"]]
        assert robust_evaluate(imodel, policy).start_worst == pytest.approx(row.p_fail_worst, abs=1e-12)
        assert row.nominal_p_fail <= row.nominal_p_fail_worst + 1e-12
    assert list(rob["eta"]) == list(world.exp.rewards.eta)


def test_every_command_runs_on_a_finite_model(tmp_path):
    # The hand model through frontier, tune-eta, a sweep (in-process), the benchmark and report,
    # with small budgets: each exits 0 and writes its main table, judged against the exact optimum
    # where the command has one (benchmark: J* of the hand hull at Delta 0.1).
    experiment(tmp_path)
    small = ["--set", "train.episodes=2000", "--set", "risk.mc_episodes=2000", "--set", "risk.episodes=2000"]
    cmds = {
        "frontier": ["frontier", "hand.yaml", "--eta", "5,40", *small, "--out", "fr"],
        "tune-eta": ["tune-eta", "hand.yaml", "--delta", "0.1", *small, "--out", "tu"],
        "report": ["report", "run"],
    }
    assert riskrl("run", "hand.yaml", *small, "--out", "run", cwd=tmp_path).returncode == 0
    for name, args in cmds.items():
        res = riskrl(*args, cwd=tmp_path)
        assert res.returncode in (0, 3), (name, res.stderr)  # tune-eta: 3 if nothing certified
    assert (tmp_path / "fr" / "frontier.csv").exists() and (tmp_path / "tu" / "tune.csv").exists()
    assert (tmp_path / "run" / "summary.md").exists()
    sweep = {
        "name": "sw", "experiment": "hand.yaml", "command": "run", "grid": {"rewards.step_cost": [1.0, 2.0]},
        "set": ["train.episodes=1000", "risk.mc_episodes=1000", "risk.episodes=1000"],
    }  # fmt: skip
    (tmp_path / "sw.yaml").write_text(yaml.safe_dump(sweep))
    res = riskrl("sweep", "sw.yaml", "--out", "sw", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert len(pd.read_csv(tmp_path / "sw" / "sweep.csv")) > 0
    suite = {
        "name": "b", "seeds": 1, "budget": 2000, "mc_episodes": 1000, "methods": ["fixed-eta", "dual"],
        "fixed_eta": {"etas": [5, 40]},
        "dual": {"update_every": 500, "lr": 5, "eta_max": 500, "snapshots": 2},
        "worlds": [{"name": "hand", "experiment": "hand.yaml", "deltas": [0.1]}],
    }  # fmt: skip
    (tmp_path / "b.yaml").write_text(yaml.safe_dump(suite))
    res = riskrl("benchmark", "b.yaml", "--out", "bm", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    bench = pd.read_csv(tmp_path / "bm" / "benchmark.csv")
    assert np.allclose(bench["j_star"], optimum(0.1)[0])
