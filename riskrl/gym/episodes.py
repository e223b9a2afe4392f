"""Episodes of a policy in any installed Gymnasium env, for ``riskrl certify gym:ID``.

``GymEpisodes(env_id, env_kwargs, policy, ...)`` rolls out episodes given their reset seeds and
returns one row per episode (``Episodes``: return, cost, length, outcome). Episode e is reset
with its own seed (``episode_seeds``) and stepped until it terminates or is truncated, so it is a
function of (master seed, e) alone -- whatever the batch size or the number of copies stepped
together -- provided the env draws its randomness from ``self.np_random`` (Gymnasium's rule) and
the policy is a function of the observation (no memory between calls).

Up to ``copies`` envs are stepped in lockstep, the single env in a loop (as
``gymnasium.vector.SyncVectorEnv`` does), and the policy is called once per step with the
observations of the live episodes batched by ``gymnasium.vector.utils.concatenate`` (an (n, ...)
array for a Box; dicts of arrays for a Dict space); it returns n actions. A finished copy
starts the next episode of the batch at once.

The failure signal: a step *fails* when its ``info[failure_key]`` is True or a number > 0
(``failure_key`` "cost": ``info["cost"] > 0``, riskrl's and Safety-Gymnasium's convention). A
step returning Safety-Gymnasium's 6-tuple ``(obs, reward, cost, terminated, truncated, info)``
supplies ``cost`` itself. Every step must carry the signal: a missing key is an error, not "no
failure" (a typo in ``--failure-key`` would otherwise certify anything). Outcomes: ``OK``
(terminated, no failing step), ``FAIL`` (a failing step, whenever the episode ended),
``TIMEOUT`` (truncated, by the env or by ``max_steps``, with no failing step).

The user's code -- importing the env's module, ``make``, ``reset``, ``step``, the policy -- is
contained by ``worlds.foreign.call_foreign``: whatever it raises is one ``BadInput`` naming it.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium
import numpy as np
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array, iterate

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_TIMEOUT
from riskrl.base.errors import BadInput
from riskrl.worlds.foreign import call_foreign

OUTCOME_OK = 0  # the code of algorithms.common.OUTCOME_GOAL: ended without failing
OUTCOME_NAMES = ("ok", "fail", "timeout")
# Reset seeds come in blocks of this many per SeedSequence (``episode_seeds``).
SEED_BLOCK = 1024
COPIES = 64  # envs stepped in lockstep at most


class Episodes(NamedTuple):
    """One row per episode, (n,) each: ``ret`` float64 sum of rewards, ``cost`` float64 sum of
    the costs (0 where the env reports none), ``length`` int64 steps, ``outcome`` int8
    (OUTCOME_OK / OUTCOME_FAIL / OUTCOME_TIMEOUT)."""

    ret: np.ndarray
    cost: np.ndarray
    length: np.ndarray
    outcome: np.ndarray


def episode_seeds(master: int, first: int, count: int) -> np.ndarray:
    """(count,) uint32 reset seeds of episodes first .. first + count - 1: episode e's is entry
    e % SEED_BLOCK of ``SeedSequence(master, spawn_key=(e // SEED_BLOCK,))`` -- independent of
    how the episodes are batched. 32 bits: some envs hand the seed to C libraries."""
    out = np.empty(count, dtype=np.uint32)
    e = first
    while e < first + count:
        block, at = divmod(e, SEED_BLOCK)
        take = min(SEED_BLOCK - at, first + count - e)
        seeds = np.random.SeedSequence(master, spawn_key=(block,)).generate_state(SEED_BLOCK, np.uint32)
        out[e - first : e - first + take] = seeds[at : at + take]
        e += take
    return out


def failing(value: Any) -> bool:
    """A step's failure signal: True, or a number > 0 (a cost)."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    try:
        return float(value) > 0.0
    except (TypeError, ValueError):
        return False


def _qualified(obj: Any) -> str:
    """``module:qualname`` of a function or class (an entry point given as an object)."""
    return f"{getattr(obj, '__module__', '?')}:{getattr(obj, '__qualname__', repr(obj))}"


class GymEpisodes:
    """Episodes of ``policy`` in ``gymnasium.make(env_id, **env_kwargs)`` (module docstring).

    env_id: a registered id, or ``module:id`` (Gymnasium imports the module first, which
    registers it; the current directory is importable). policy: batched observations -> actions.
    max_steps: truncate an episode at this many steps (beside the env's own time limit).
    """

    def __init__(
        self,
        env_id: str,
        env_kwargs: dict[str, Any],
        policy: Callable[[Any], Any],
        policy_name: str,
        failure_key: str = "cost",
        max_steps: int = 10_000,
        copies: int = COPIES,
    ):
        self.what = f"target gym:{env_id}"
        self.env_id, self.env_kwargs = env_id, dict(env_kwargs)
        self.policy, self.policy_name = policy, policy_name
        self.failure_key, self.max_steps, self.copies = failure_key, int(max_steps), int(copies)
        self.envs: list[Any] = []
        self._make(1)
        env = self.envs[0]
        self.observation_space, self.action_space = env.observation_space, env.action_space
        self.spec = getattr(env, "spec", None)

    def _make(self, n: int) -> None:
        if str(Path.cwd()) not in sys.path and "" not in sys.path:
            sys.path.insert(0, str(Path.cwd()))  # ``module:id`` from the current directory

        def make() -> list[Any]:
            # The passive checker refuses a 6-tuple step; riskrl checks what steps return itself.
            return [
                gymnasium.make(self.env_id, disable_env_checker=True, **self.env_kwargs)
                for _ in range(n - len(self.envs))
            ]

        self.envs += call_foreign(self.what, make, lambda e: f"gymnasium.make failed: {e}")

    def describe(self) -> dict[str, Any]:
        """What the certificate records about the env."""
        spec = self.spec
        entry = getattr(spec, "entry_point", None)
        return {
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
            "entry_point": entry if isinstance(entry, str) or entry is None else _qualified(entry),
            "max_episode_steps": getattr(spec, "max_episode_steps", None),
            "max_steps": self.max_steps,
            "failure_key": self.failure_key,
            "observation_space": str(self.observation_space),
            "action_space": str(self.action_space),
        }

    def close(self) -> None:
        for env in self.envs:
            call_foreign(self.what, env.close, lambda e: f"close raised {e}")
        self.envs = []

    def run(self, seeds: np.ndarray) -> Episodes:
        """The episodes reset with ``seeds`` (one each), in that order."""
        n = len(seeds)
        ret, cost = np.zeros(n), np.zeros(n)
        length = np.zeros(n, dtype=np.int64)
        outcome = np.full(n, OUTCOME_OK, dtype=np.int8)
        copies = max(1, min(self.copies, n))
        if len(self.envs) < copies:
            self._make(copies)
        slot = np.full(copies, -1)  # the episode each copy runs, -1 none
        obs: list[Any] = [None] * copies
        started = 0

        def start(c: int) -> None:
            nonlocal started
            slot[c] = started
            obs[c] = self.envs[c].reset(seed=int(seeds[started]))[0]
            started += 1

        def start_all(idle: list[int]) -> None:
            for c in idle:
                if started < n:
                    start(c)

        call_foreign(self.what, lambda: start_all(list(range(copies))), lambda e: f"reset raised {e}")
        while (slot >= 0).any():
            live = np.flatnonzero(slot >= 0)
            actions = self._act([obs[c] for c in live])
            ended = call_foreign(
                self.what,
                lambda live=live, actions=actions: self._step(
                    live, actions, slot, obs, ret, cost, length, outcome
                ),
                lambda e: f"step raised {e}",
            )
            call_foreign(self.what, lambda ended=ended: start_all(ended), lambda e: f"reset raised {e}")
        return Episodes(ret, cost, length, outcome)

    def _step(self, live, actions, slot, obs, ret, cost, length, outcome) -> list[int]:
        """Step the live copies once; returns the copies whose episode ended."""
        ended = []
        for c, action in zip(live, actions, strict=True):
            e = slot[c]
            out = self.envs[c].step(action)
            if not isinstance(out, tuple) or len(out) not in (5, 6):
                size = len(out) if isinstance(out, tuple) else type(out).__name__
                raise BadInput(
                    f"{self.what}: step returned {size}; expected (obs, reward, terminated, truncated, "
                    "info) or Safety-Gymnasium's (obs, reward, cost, terminated, truncated, info)"
                )
            if len(out) == 6:
                o, reward, step_cost, terminated, truncated, info = out
                signal = step_cost if self.failure_key == "cost" else self._signal(info)
            else:
                o, reward, terminated, truncated, info = out
                step_cost = info.get("cost", 0.0) if isinstance(info, dict) else 0.0
                signal = self._signal(info)
            obs[c] = o
            ret[e] += float(reward)
            cost[e] += float(step_cost)
            length[e] += 1
            if failing(signal):
                outcome[e] = OUTCOME_FAIL
            if terminated or truncated or length[e] >= self.max_steps:
                if outcome[e] != OUTCOME_FAIL and not terminated:
                    outcome[e] = OUTCOME_TIMEOUT
                slot[c] = -1
                ended.append(int(c))
        return ended

    def _signal(self, info: Any) -> Any:
        if not isinstance(info, dict) or self.failure_key not in info:
            keys = ", ".join(sorted(map(str, info))) if isinstance(info, dict) else type(info).__name__
            raise BadInput(
                f"{self.what}: a step's info has no {self.failure_key!r} (its keys: {keys or 'none'}); "
                "name the failure signal with --failure-key KEY"
            )
        return info[self.failure_key]

    def _act(self, observations: list[Any]) -> list[Any]:
        """The policy's n actions for n observations, each checked against the action space."""
        n, what = len(observations), f"policy {self.policy_name}"
        batch = concatenate(
            self.observation_space, observations, create_empty_array(self.observation_space, n)
        )
        out = call_foreign(
            what, lambda: self.policy(batch), lambda e: f"raised {e} (called with {n} observations)"
        )

        def split() -> list[Any]:
            if isinstance(out, tuple) and len(out) == 2 and np.shape(out[0])[:1] == (n,):
                raise BadInput(
                    f"{what}: returned a tuple (actions, {type(out[1]).__name__}), as Stable-Baselines3's "
                    "model.predict does; return only the actions, e.g. model.predict(obs)[0]"
                )
            arr = out if isinstance(out, dict) else np.asarray(out)
            if not isinstance(arr, dict) and arr.shape[:1] != (n,):
                raise BadInput(
                    f"{what}: returned shape {arr.shape} for {n} observations; expected {n} actions"
                )
            actions = list(iterate(batch_space(self.action_space, n), arr))
            for i, a in enumerate(actions):
                if not self.action_space.contains(a):
                    raise BadInput(
                        f"{what}: returned action {a!r} for observation {i}, not in {self.action_space}"
                    )
            return actions

        return call_foreign(what, split, lambda e: f"returned something that is not {n} actions ({e})")


__all__ = ["COPIES", "Episodes", "GymEpisodes", "OUTCOME_NAMES", "episode_seeds", "failing"]
