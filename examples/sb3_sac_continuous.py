"""Stable-Baselines3 SAC steering a free heading angle on riskrl/Continuous-v0, judged by
``riskrl evaluate``.

The world is an experiment with ``env.actions: {type: continuous}`` (default: the paper's
continuous world with a free heading, ``experiments/quick-continuous-ac.yaml``): observations
are the point (x1, x2), actions ``Box(-pi, pi, (1,))`` the heading angle in radians, the reward
the Lagrangian one (-1 a step, +5 at the goal, -eta on a failure; ``eta`` below). The agent
knows nothing of riskrl beyond the Gymnasium API; it saves its model as a zip, and riskrl judges
its deterministic policy (the actor's mean, ``model.predict(obs, deterministic=True)``) by
Monte Carlo in the true dynamics and in the DP model, beside the DP reference:

    pip install -e '.[gym,sb3]'
    python examples/sb3_sac_continuous.py --timesteps 50000 --eta 70 --out sac.zip
    riskrl evaluate experiments/quick-continuous-ac.yaml sb3:SAC:sac.zip --eta 70 \
        --set risk.mc_episodes=20000

``--evaluate`` runs that last command itself (``--mc-episodes``) and prints the agent's values
beside the reference's: the free angle's DP optimum at the same eta over the world's
``reference_headings`` K headings (64; ``p_fail_dp_optimal``, ``travel_return_dp_optimal``,
``lagrangian_dp_optimal`` in evaluation.csv, docs/evaluate.md), the best a cell policy of the DP
model achieves, against the agent's own values in that model (``p_fail_dp``, ...: its angle at
every cell centre) and by Monte Carlo. The gap between the agent's DP and Monte Carlo values is
the discretisation's (docs/evaluate.md measures it).

Needs the sb3 extra (Stable-Baselines3, torch; not a riskrl test dependency).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import gymnasium as gym

import riskrl.gym  # noqa: F401  (registers the riskrl/ environment ids)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_EXPERIMENT = ROOT / "experiments" / "quick-continuous-ac.yaml"


class Outcomes(gym.Wrapper):
    """Counts how training episodes end (the env's ``info["outcome"]``: goal, fail, truncated)."""

    def __init__(self, env):
        super().__init__(env)
        self.ends: dict[str, int] = {}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            self.ends[info["outcome"]] = self.ends.get(info["outcome"], 0) + 1
        return obs, reward, terminated, truncated, info


def train(experiment: Path, eta: float, timesteps: int, seed: int, out: Path) -> dict[str, int]:
    """SAC with its defaults (CPU, one thread) for ``timesteps`` env steps; saves ``out``.
    Returns how many training episodes ended each way."""
    import torch
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    env = Outcomes(gym.make("riskrl/Continuous-v0", experiment=str(experiment), eta=eta))
    model = SAC("MlpPolicy", env, seed=seed, device="cpu", learning_starts=min(1000, timesteps // 2))
    model.learn(total_timesteps=timesteps)
    model.save(out)
    return env.ends


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--experiment", type=Path, default=DEFAULT_EXPERIMENT)
    p.add_argument("--eta", type=float, default=70.0)
    p.add_argument("--timesteps", type=int, default=50_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("sac.zip"))
    p.add_argument("--evaluate", action="store_true", help="run riskrl evaluate on the saved model")
    p.add_argument("--mc-episodes", type=int, default=20_000)
    a = p.parse_args(argv)
    ends = train(a.experiment, a.eta, a.timesteps, a.seed, a.out)
    print(f"trained SAC for {a.timesteps:,} steps at eta = {a.eta:g} (seed {a.seed}); saved {a.out}")
    n = sum(ends.values())
    if n:
        shares = ", ".join(f"{ends.get(k, 0) / n:.3f} {k}" for k in ("goal", "fail", "truncated"))
        print(f"{n:,} training episodes: {shares}")
    if not a.evaluate:
        return 0
    ev_dir = a.out.with_suffix("")
    ev_dir = ev_dir.parent / f"{ev_dir.name}-evaluate"
    cmd = [
        sys.executable, "-m", "riskrl", "evaluate", str(a.experiment), f"sb3:SAC:{a.out}",
        "--eta", f"{a.eta:g}", "--set", f"risk.mc_episodes={a.mc_episodes}", "--out", str(ev_dir), "--force",
    ]  # fmt: skip
    print("$ riskrl " + " ".join(cmd[3:]))
    res = subprocess.run(cmd, check=False)
    if res.returncode != 0:
        return res.returncode
    import pandas as pd

    row = pd.read_csv(ev_dir / "evaluation.csv").iloc[0]
    cap = "within the cap"
    print(f"riskrl evaluate at eta = {a.eta:g} ({cap}: P_fail, travel return, J = travel - eta P_fail):")
    print(
        f"  SAC, Monte Carlo ({int(row.mc_episodes):,} episodes): P_fail {row.p_fail_mc:.4f} "
        f"[{row.p_fail_mc_low:.4f}, {row.p_fail_mc_high:.4f}], travel return {row.travel_return_mc:.3f}, "
        f"J {row.travel_return_mc - a.eta * row.p_fail_mc:.3f}"
    )
    print(
        f"  SAC, DP model ({int(row.resolution)} cells per axis): P_fail {row.p_fail_dp:.4f}, "
        f"travel return {row.travel_return_dp:.3f}, J {row.lagrangian_dp:.3f}"
    )
    print(
        f"  DP optimum over {int(row.optimal_headings)} headings: P_fail {row.p_fail_dp_optimal:.4f}, "
        f"travel return {row.travel_return_dp_optimal:.3f}, J {row.lagrangian_dp_optimal:.3f} "
        f"(the agent's J is {row.lagrangian_dp - row.lagrangian_dp_optimal:+.3f} from it in the DP model)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
