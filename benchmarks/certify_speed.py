"""riskrl certify's throughput (issue 20's targets).

* riskrl worlds: env steps/s of ``certify`` on the paper grid (the eta-15 optimal policy, delta =
  its exact P_fail so that the run stays undecided and uses its whole budget), by batch size.
* Foreign Gymnasium envs: certify's own time per batch (its time less the policy's calls, timed
  from inside, and less the env's own stepping time: the same env objects replaying the same
  calls -- resets with their seeds, steps with their actions, logged in an earlier identical
  run -- in the same order in a plain loop, so no timer sits inside the hot loop) as a fraction
  of the env's own stepping time, on Acrobot-v1 and CartPole-v1 with a cost signal (~50 and ~10
  us a step), riskrl's PaperGrid-v0 (~2 steps an episode) and the tests' one-step env (the
  cheapest env there is: the worst case for the fraction, certify's cost per episode against
  one step). Beside it, a second baseline: ``user_loop``, what a careful user's own evaluation
  loop over the same envs costs (the same copies in lockstep, the same batched policy, the cost
  read from ``info``, episode ends tracked, finished copies reset with the next seed; no
  validation); certify's time less that loop's is what certify adds to an evaluation the user
  would run anyway. The replay baseline is the env alone: it keeps no observation, batches
  nothing and calls no policy, so even the user's loop costs more than it (a few per cent
  of the env's time on these envs, ~1 us a step).

  Times are CPU times of this process (``time.process_time``): the machine is shared, and wall
  times count other processes' turns on the cores; best of ``ROUNDS`` each, interleaved.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import Report
from riskrl.base.config import load_experiment
from riskrl.exact.breakpoints import optimal_policy
from riskrl.pipelines.certify import sequential
from riskrl.pipelines.certify_targets import CertifySettings, make_target
from riskrl.worlds import world_of

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "experiments" / "paper-grid.yaml"
GRID_RUNS = ((1_000_000, 100), (1_000_000, 1_000), (10_000_000, 10_000))  # (episodes, batch)
TIMED = {"policy": 0.0}
ROUNDS = 5  # timed certify runs, replays and user loops of the foreign envs, interleaved
CLOCK = time.process_time  # the foreign envs' times (module docstring)


def grid_rates(report: Report) -> None:
    exp = load_experiment(PAPER)
    world = world_of(exp)
    policy, _ = optimal_policy(world.model, exp.rewards.step_cost, exp.rewards.goal_reward, 15.0)
    ex = world.exact_values(policy[None].astype(np.int64))
    delta = float(ex["p_fail_exact"][0] + ex["p_timeout_exact"][0])
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "policy.npy"
        np.save(path, policy.astype(np.int64))
        for episodes, batch in GRID_RUNS:
            s = CertifySettings(delta=delta, max_episodes=episodes, batch=batch)
            tgt = make_target(str(PAPER), str(path), s)
            sequential(tgt, CertifySettings(delta=delta, max_episodes=batch * 4, batch=batch))  # warm-up
            best, steps = float("inf"), 0
            for _ in range(3):
                t0 = time.perf_counter()
                res = sequential(tgt, s)
                best = min(best, time.perf_counter() - t0)
                steps = int(round((res.rows["mean_length"] * res.rows["episodes"]).sum()))
            assert res.verdict == "undecided" and res.episodes_run == episodes
            report.add("certify paper grid", f"{episodes:,} episodes, batch {batch:,}", "all", steps, best)


# --------------------------------------------------------------------------------------------
# Foreign envs, timed from inside


def _timed(fn, key):
    def call(*args, **kwargs):
        t0 = CLOCK()
        try:
            return fn(*args, **kwargs)
        finally:
            TIMED[key] += CLOCK() - t0

    return call


def _register() -> None:
    import gymnasium

    class FallCost(gymnasium.Wrapper):
        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, reward, terminated, truncated, {**info, "cost": float(terminated)}

    import riskrl.gym  # noqa: F401 (registers riskrl/PaperGrid-v0)
    import tests.certify_env  # noqa: F401 (registers the one-step env)

    class NoCost(gymnasium.Wrapper):  # Acrobot's terminal state is its goal: never a failure
        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, reward, terminated, truncated, {**info, "cost": 0.0}

    for env_id, base, wrapper in (
        ("bench/CartPoleCost-v1", "CartPole-v1", FallCost), ("bench/AcrobotCost-v1", "Acrobot-v1", NoCost),
    ):  # fmt: skip
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id,
                entry_point=lambda base=base, wrapper=wrapper, **kw: wrapper(gymnasium.make(base, **kw)),
                disable_env_checker=True,
            )


def _record(envs: list) -> list[tuple]:
    """Make the env objects certify holds log every call, in order: (copy, seed, None) for a
    reset, (copy, None, action) for a step."""
    calls: list[tuple] = []
    for c, env in enumerate(envs):

        def reset(*args, _reset=env.reset, _c=c, **kwargs):
            calls.append((_c, kwargs.get("seed"), None))
            return _reset(*args, **kwargs)

        def step(action, _step=env.step, _c=c):
            calls.append((_c, None, action))
            return _step(action)

        env.reset, env.step = reset, step
    return calls


def _unrecord(envs: list) -> None:
    for env in envs:
        del env.reset, env.step  # the instance attributes _record set: the class's methods again


def _replay(envs: list, calls: list[tuple]) -> float:
    """Wall time of the envs alone making the logged calls, in the same order (the same copies
    in the same lockstep), in a plain loop."""
    t0 = CLOCK()
    for c, seed, action in calls:
        if action is None:
            envs[c].reset(seed=seed)
        else:
            envs[c].step(action)
    return CLOCK() - t0


def user_loop(envs: list, policy, seeds: np.ndarray, key: str = "cost", max_steps: int = 10_000) -> int:
    """A careful user's own evaluation of the episodes reset with ``seeds``: as many copies in
    lockstep as certify steps (``GymEpisodes.run``: the same envs, each episode on the same
    copy; a finished copy is reset at once, not after the step of the others), the policy
    called once a step on the live copies' observations, each episode's return, cost, length
    and failure kept, a finished copy reset with the next seed. Returns the env steps. What it
    leaves out: every check certify makes (actions in the action space, the step's tuple, the
    signal present) and containing the user's code."""
    n = len(seeds)
    copies = min(len(envs), n)
    ret, cost, length, failed = [0.0] * n, [0.0] * n, [0] * n, [False] * n  # lists: faster than arrays
    slot, obs, started = [-1] * copies, [None] * copies, 0
    for c in range(copies):
        slot[c], obs[c], started = started, envs[c].reset(seed=int(seeds[started]))[0], started + 1
    live = list(range(copies))
    while live:
        actions = policy(np.array([obs[c] for c in live]))
        still = []
        for c, action in zip(live, actions, strict=True):
            obs[c], reward, terminated, truncated, info = envs[c].step(action)
            e = slot[c]
            ret[e] += reward
            cost[e] += info[key]
            length[e] += 1
            failed[e] = failed[e] or info[key] > 0
            if terminated or truncated or length[e] >= max_steps:
                if started < n:
                    slot[c], obs[c], started = (
                        started,
                        envs[c].reset(seed=int(seeds[started]))[0],
                        started + 1,
                    )
                    still.append(c)
            else:
                still.append(c)
        live = still
    return sum(length)


def lean(obs):
    """CartPole: push towards the side the pole leans to."""
    return (obs[:, 2] + 0.5 * obs[:, 3] > 0).astype(np.int64)


def pump(obs):
    """Acrobot: torque with the second link's angular velocity (energy pumping)."""
    return np.where(obs[:, 5] > 0, 2, 0).astype(np.int64)


def east(obs):
    """PaperGrid: always East."""
    return np.ones(len(obs), dtype=np.int64)


def first(obs):
    """The one-step env: action 0."""
    return np.zeros(len(obs), dtype=np.int64)


FOREIGN = (  # (env id, policy, episodes, batch, timeout rule, delta: undecided over the budget)
    ("bench/AcrobotCost-v1", "pump", 500, 100, "ok", 0.001),
    ("bench/CartPoleCost-v1", "lean", 500, 100, "ok", 0.001),
    ("riskrl/PaperGrid-v0", "east", 5_000, 100, "fail", 0.999999),
    ("certifytest/OneStep-v0", "first", 20_000, 100, "fail", 0.05),
)


def foreign_overhead(report: Report) -> None:
    try:
        import gymnasium  # noqa: F401
    except ModuleNotFoundError:
        report.note("certify foreign envs: gymnasium is not installed; skipped")
        return
    _register()
    import benchmarks.certify_speed as me
    from riskrl.gym.episodes import episode_seeds

    for name in ("pump", "lean", "east", "first"):
        setattr(me, f"timed_{name}", _timed(getattr(me, name), "policy"))
    for env_id, policy, episodes, batch, timeout, delta in FOREIGN:
        s = CertifySettings(delta=delta, max_episodes=episodes, batch=batch, timeout=timeout)
        tgt = make_target(f"gym:{env_id}", f"benchmarks.certify_speed:timed_{policy}", s)
        seeds = [episode_seeds(s.seed, start, batch) for start in range(0, episodes, batch)]
        try:
            sequential(tgt, CertifySettings(delta=delta, max_episodes=batch, batch=batch, timeout=timeout))
            log = _record(tgt.gym.envs)
            sequential(tgt, s)  # the same episodes as the timed run below, logged
            _unrecord(tgt.gym.envs)
            total = env_time = policy_time = user_time = float("inf")
            for _ in range(ROUNDS):  # interleaved, best of each: load hits all alike
                TIMED.update(policy=0.0)
                t0 = CLOCK()
                res = sequential(tgt, s)
                if CLOCK() - t0 < total:
                    total, policy_time = CLOCK() - t0, TIMED["policy"]
                env_time = min(env_time, _replay(tgt.gym.envs, log))
                t0 = CLOCK()
                user_steps = sum(user_loop(tgt.gym.envs, getattr(me, policy), b) for b in seeds)
                user_time = min(user_time, CLOCK() - t0)
        finally:
            tgt.close()
        steps = int(res.rows["length"].sum())
        assert steps == sum(a is not None for _, _, a in log) == user_steps
        own = total - env_time - policy_time
        size = f"{episodes:,} episodes, batch {batch}"
        report.add(f"certify {env_id.split('/')[1]}", size, 1, steps, total)
        report.note(
            f"certify gym:{env_id}: {steps:,} env steps in {total:.2f} s CPU; the envs alone replaying "
            f"them {env_time:.2f} s, the policy {policy_time:.2f} s, certify's own time "
            f"{own:.2f} s = {own / env_time:.1%} of the env's stepping time; a user's own loop "
            f"{user_time:.2f} s: certify adds {total - user_time:.2f} s = "
            f"{(total - user_time) / env_time:.1%} of the env's stepping time to it"
        )


def run(report: Report) -> None:
    grid_rates(report)
    foreign_overhead(report)


if __name__ == "__main__":
    import subprocess

    print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    foreign_overhead(Report())
    print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
