"""riskrl.gym: steps/s of the native vector envs (one Numba kernel steps every copy) against
``gymnasium.vector.SyncVectorEnv`` of the single env, random actions. Skipped without gymnasium
(the optional extra riskrl[gym])."""

from __future__ import annotations

import numpy as np

from benchmarks.common import Report, best_of

NUM_ENVS = 256
VECTOR_STEPS = 400  # steps of the whole batch, native vector env
SYNC_STEPS = 40  # SyncVectorEnv is ~100x slower: fewer steps for the same wall time


def run(report: Report) -> None:
    try:
        import gymnasium
    except ModuleNotFoundError:
        report.note("gym: gymnasium is not installed (pip install 'riskrl[gym]'); section skipped")
        return
    from riskrl.gym import (
        PAPER_CONTINUOUS,
        PAPER_GRID,
        ContinuousEnv,
        ContinuousVectorEnv,
        GridEnv,
        GridVectorEnv,
    )

    actions = np.random.default_rng(0).integers(0, 4, size=(VECTOR_STEPS, NUM_ENVS))
    for name, single, vector, config in (
        ("grid", GridEnv, GridVectorEnv, PAPER_GRID),
        ("continuous", ContinuousEnv, ContinuousVectorEnv, PAPER_CONTINUOUS),
    ):
        native = vector(NUM_ENVS, config=config)
        sync = gymnasium.vector.SyncVectorEnv(
            [lambda s=single, c=config: s(config=c) for _ in range(NUM_ENVS)]
        )

        def steps(env, n: int) -> int:
            env.reset(seed=0)
            for a in actions[:n]:
                env.step(a)
            return n * NUM_ENVS

        size = f"paper {name}, {NUM_ENVS} envs"
        t_native, n_native = best_of(lambda e=native: steps(e, VECTOR_STEPS))
        rate_native = report.add(f"gym {name} vector (Numba)", size, 1, n_native, t_native)
        t_sync, n_sync = best_of(lambda e=sync: steps(e, SYNC_STEPS))
        rate_sync = report.add(f"gym {name} SyncVectorEnv", size, 1, n_sync, t_sync)
        report.note(f"gym {name}: native vector env {rate_native / rate_sync:.0f}x SyncVectorEnv")
