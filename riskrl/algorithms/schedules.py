"""Per-episode step-size and exploration schedules, precomputed as arrays for the kernels."""

from __future__ import annotations

import numpy as np

from riskrl.base.config import Schedule


def schedule_values(schedule: Schedule, episodes: int) -> np.ndarray:
    """Value for each episode, shape ``(episodes,)``.

    harmonic: ``1 / (k + offset)`` during the k-th block (k = 1, 2, ...) of ``every`` episodes;
    with offset 0 that is the paper's epsilon = alpha = 1/k.
    """
    if schedule.type == "constant":
        return np.full(episodes, schedule.value)
    k = np.arange(episodes) // schedule.every + 1
    return 1.0 / (k + schedule.offset)
