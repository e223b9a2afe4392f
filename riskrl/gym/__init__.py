"""riskrl's worlds as Gymnasium environments (the optional extra ``riskrl[gym]``).

``import riskrl.gym`` registers

* ``riskrl/PaperGrid-v0``, ``riskrl/PaperContinuous-v0``: the paper's two worlds;
* ``riskrl/Grid-v0``, ``riskrl/Continuous-v0``: any world, from ``experiment=`` (a YAML file),
  ``config=`` (a mapping) or keyword arguments (``layout=...``);
* ``riskrl/Finite-v0``: any finite model (``env.type: finite``) or racetrack (``racetrack``);

the first four with a native vector env (``gymnasium.make_vec(id, num_envs, vectorization_mode=
"vector_entry_point")``). The envs step the world's model arrays with the step functions of
riskrl's kernels; the cost signal is ``info["cost"]`` (``Gymnasium2SafetyGymnasium`` gives
Safety-Gymnasium's 6-tuple). Judge a policy learned on them with ``riskrl evaluate``.

Nothing outside this package imports gymnasium: the core install does without it.
"""

from __future__ import annotations

import gymnasium

from riskrl.gym.build import experiment_from
from riskrl.gym.continuous import ContinuousEnv
from riskrl.gym.finite import FiniteEnv
from riskrl.gym.grid import OUTCOMES, GridEnv
from riskrl.gym.paper import PAPER_CONTINUOUS, PAPER_GRID
from riskrl.gym.safety import Gymnasium2SafetyGymnasium, SafetyGymnasium2Gymnasium
from riskrl.gym.vector import ContinuousVectorEnv, GridVectorEnv

IDS = {
    "riskrl/PaperGrid-v0": ("grid", {"config": PAPER_GRID}),
    "riskrl/Grid-v0": ("grid", {}),
    "riskrl/PaperContinuous-v0": ("continuous", {"config": PAPER_CONTINUOUS}),
    "riskrl/Continuous-v0": ("continuous", {}),
    "riskrl/Finite-v0": ("finite", {}),
}
_ENTRY = {
    "grid": ("riskrl.gym.grid:GridEnv", "riskrl.gym.vector:GridVectorEnv"),
    "continuous": ("riskrl.gym.continuous:ContinuousEnv", "riskrl.gym.vector:ContinuousVectorEnv"),
    "finite": ("riskrl.gym.finite:FiniteEnv", None),  # no native vector env: use SyncVectorEnv
}

for _id, (_kind, _kwargs) in IDS.items():
    if _id not in gymnasium.registry:
        # No max_episode_steps: the env caps episodes itself (max_steps, default risk.max_steps,
        # which only the env's world knows), so that info["outcome"] can say "truncated", and
        # its spec says that cap (grid.CapInSpec). A registered TimeLimit would cut a larger
        # max_steps= short, unlabelled: Gymnasium 1.x does not tell an env its TimeLimit.
        gymnasium.register(
            id=_id, entry_point=_ENTRY[_kind][0], vector_entry_point=_ENTRY[_kind][1], kwargs=_kwargs
        )

__all__ = [
    "IDS",
    "OUTCOMES",
    "PAPER_CONTINUOUS",
    "PAPER_GRID",
    "ContinuousEnv",
    "ContinuousVectorEnv",
    "FiniteEnv",
    "GridEnv",
    "GridVectorEnv",
    "Gymnasium2SafetyGymnasium",
    "SafetyGymnasium2Gymnasium",
    "experiment_from",
]
