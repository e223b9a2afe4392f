"""A Gymnasium env with a known failure probability, for tests/test_certify.py (not shipped by
riskrl). Importing this module registers it; ``riskrl certify gym:tests.certify_env:ID`` does
that import itself (Gymnasium's ``module:id`` form).

``certifytest/OneStep-v0``: one step. Action a fails with probability ``p_fail[a]`` (cost 1 in
``info["cost"]``, ``info["crashed"]`` True); otherwise, with probability ``p_truncate`` the
episode is truncated, else it terminates. Observation: a constant (1,) array.
``certifytest/OneStepSafety-v0``: the same through ``riskrl.gym.safety.Gymnasium2SafetyGymnasium``
(Safety-Gymnasium's 6-tuple step, the cost out of ``info``).
``certifytest/NoCost-v0``: the same without ``cost`` / ``crashed`` in ``info``.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from riskrl.gym.safety import Gymnasium2SafetyGymnasium

ID = "certifytest/OneStep-v0"
SAFETY_ID = "certifytest/OneStepSafety-v0"
NO_COST_ID = "certifytest/NoCost-v0"


class OneStepEnv(gymnasium.Env):
    metadata = {"render_modes": []}

    def __init__(self, p_fail=(0.05, 0.15), p_truncate: float = 0.0, report_cost: bool = True):
        self.p_fail = np.asarray(p_fail, dtype=float)
        self.p_truncate = float(p_truncate)
        self.report_cost = report_cost
        self.action_space = spaces.Discrete(len(self.p_fail))
        self.observation_space = spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1), {}

    def step(self, action):
        u = self.np_random.random()
        failed = bool(u < self.p_fail[int(action)])
        truncated = (not failed) and self.np_random.random() < self.p_truncate
        info = {"cost": float(failed), "crashed": failed} if self.report_cost else {}
        return np.ones(1), float(not failed), not truncated, truncated, info


def make_safety(**kwargs):
    return Gymnasium2SafetyGymnasium(OneStepEnv(**kwargs))


def make_no_cost(**kwargs):
    return OneStepEnv(report_cost=False, **kwargs)


for _id, _entry in ((ID, OneStepEnv), (SAFETY_ID, make_safety), (NO_COST_ID, make_no_cost)):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry, disable_env_checker=True)


def action_0(obs):
    """Policies: the same action for every observation of the batch."""
    return np.zeros(len(obs), dtype=np.int64)


def action_1(obs):
    return np.ones(len(obs), dtype=np.int64)


def raises(obs):
    raise RuntimeError("no idea")


def wrong_count(obs):
    return np.zeros(len(obs) + 1, dtype=np.int64)


def continuous_west(states):
    """A riskrl continuous world's callable: action W (1) at every state (n, 2)."""
    return np.ones(len(states), dtype=np.int64)
