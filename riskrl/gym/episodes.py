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

import contextlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium
import numpy as np
from gymnasium.spaces import Box, Discrete
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array, iterate

from riskrl.algorithms.common import OUTCOME_FAIL, OUTCOME_TIMEOUT
from riskrl.base.errors import BadInput
from riskrl.worlds.foreign import call_foreign, foreign_calls, plain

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
        ret, cost = [0.0] * n, [0.0] * n
        length = [0] * n
        outcome = [OUTCOME_OK] * n
        copies = max(1, min(self.copies, n))
        if len(self.envs) < copies:
            self._make(copies)
        slot = [-1] * copies  # the episode each copy runs, -1 none
        obs: list[Any] = [None] * copies
        started = 0

        def start_all(idle: list[int]) -> None:
            nonlocal started
            for c in idle:
                if started < n:
                    slot[c] = started
                    obs[c] = self.envs[c].reset(seed=int(seeds[started]))[0]
                    started += 1

        # One watch of the signal handlers for the whole batch (``foreign_calls``).
        with foreign_calls() as call:
            call(self.what, lambda: start_all(list(range(copies))), lambda e: f"reset raised {e}")
            live = [c for c in range(copies) if slot[c] >= 0]
            while live:
                actions = self._act([obs[c] for c in live], call)
                ended = call(
                    self.what,
                    lambda live=live, actions=actions: self._step(
                        live, actions, slot, obs, ret, cost, length, outcome
                    ),
                    lambda e: f"step raised {e}",
                )
                if ended:
                    call(self.what, lambda ended=ended: start_all(ended), lambda e: f"reset raised {e}")
                    # Only a copy that just ended can start again: the live ones stay a sorted
                    # subset of the last (a filter of the few, not a scan of every copy).
                    live = [c for c in live if slot[c] >= 0]
        return Episodes(
            np.asarray(ret, dtype=float),
            np.asarray(cost, dtype=float),
            np.asarray(length, dtype=np.int64),
            np.asarray(outcome, dtype=np.int8),
        )

    def _step(self, live, actions, slot, obs, ret, cost, length, outcome) -> list[int]:
        """Step the live copies once; returns the copies whose episode ended. (The hot loop of
        a foreign env, ~1 us a step of its own: names bound to locals, the common case -- a
        5-tuple whose info dict holds the signal as a float or int -- tested first, the rest in
        ``_unpack``.)"""
        ended = []
        envs, key, max_steps = self.envs, self.failure_key, self.max_steps
        by_cost = key == "cost"
        for c, action in zip(live, actions, strict=True):
            out = envs[c].step(action)
            if type(out) is tuple and len(out) == 5 and type(out[4]) is dict and key in out[4]:
                o, reward, terminated, truncated, info = out
                signal = info[key]
                step_cost = signal if by_cost else info.get("cost", 0.0)
            else:
                o, reward, step_cost, terminated, truncated, signal = self._unpack(out, by_cost)
            e = slot[c]
            obs[c] = o
            ret[e] += float(reward)
            cost[e] += float(step_cost)
            n = length[e] = length[e] + 1
            kind = type(signal)
            if signal > 0.0 if kind is float or kind is int else failing(signal):
                outcome[e] = OUTCOME_FAIL
            if terminated or truncated or n >= max_steps:
                if outcome[e] != OUTCOME_FAIL and not terminated:
                    outcome[e] = OUTCOME_TIMEOUT
                slot[c] = -1
                ended.append(c)
        return ended

    def _unpack(self, out: Any, by_cost: bool) -> tuple:
        """(obs, reward, cost, terminated, truncated, signal) of a step that is not the common
        case of ``_step``: a 5-tuple whose info lacks the key (an error, unless the key is
        found), a 6-tuple, or neither (an error)."""
        size = len(out) if type(out) is tuple else -1
        if size == 5:
            o, reward, terminated, truncated, info = out
            step_cost = info.get("cost", 0.0) if isinstance(info, dict) else 0.0
            signal = self._signal(info)
        elif size == 6:
            o, reward, step_cost, terminated, truncated, info = out
            signal = step_cost if by_cost else self._signal(info)
        else:
            got = len(out) if isinstance(out, tuple) else type(out).__name__
            raise BadInput(
                f"{self.what}: step returned {got}; expected (obs, reward, terminated, truncated, "
                "info) or Safety-Gymnasium's (obs, reward, cost, terminated, truncated, info)"
            )
        return o, reward, step_cost, terminated, truncated, signal

    def _signal(self, info: Any) -> Any:
        if not isinstance(info, dict) or self.failure_key not in info:
            keys = ", ".join(sorted(map(str, info))) if isinstance(info, dict) else type(info).__name__
            raise BadInput(
                f"{self.what}: a step's info has no {self.failure_key!r} (its keys: {keys or 'none'}); "
                "name the failure signal with --failure-key KEY"
            )
        return info[self.failure_key]

    def _act(self, observations: list[Any], call: Callable[..., Any] = call_foreign) -> Any:
        """The policy's n actions for n observations, each checked against the action space: an
        array the policy returns whose every action a Discrete or Box space contains (decided on
        the whole array) is returned as it is; anything else goes to ``_split`` (action by
        action, each error named)."""
        n, what = len(observations), f"policy {self.policy_name}"
        space, batch = self.observation_space, None
        if type(space) is Box:  # what ``concatenate`` gives for a Box, ~4x faster
            with contextlib.suppress(ValueError, TypeError):
                batch = np.array(observations, dtype=space.dtype)
        if batch is None or batch.shape != (n, *space.shape):
            batch = concatenate(space, observations, create_empty_array(space, n))
        out = call(what, lambda: self.policy(batch), lambda e: f"raised {e} (called with {n} observations)")
        # The common case, in which nothing the user wrote runs: an ndarray of n actions.
        if type(out) is np.ndarray and out.shape[:1] == (n,) and _all_contained(self.action_space, out):
            return out  # iterated as list(out) would be: numpy scalars or rows
        return call(
            what,
            lambda: self._split(out, n, what),
            lambda e: f"returned something that is not {n} actions ({e})",
        )

    def _split(self, out: Any, n: int, what: str) -> list[Any]:
        """``out`` as n actions of the action space, or BadInput saying why not."""
        if isinstance(out, tuple) and len(out) == 2 and np.shape(out[0])[:1] == (n,):
            raise BadInput(
                f"{what}: returned a tuple (actions, {type(out[1]).__name__}), as Stable-Baselines3's "
                "model.predict does; return only the actions, e.g. model.predict(obs)[0]"
            )
        arr = out if isinstance(out, dict) else np.asarray(out)
        if not isinstance(arr, dict) and arr.shape[:1] != (n,):
            raise BadInput(f"{what}: returned shape {arr.shape} for {n} observations; expected {n} actions")
        if not isinstance(arr, dict) and _all_contained(self.action_space, arr):
            return list(arr)
        actions = list(iterate(self._batch_space(n), arr))
        for i, a in enumerate(actions):
            if not self.action_space.contains(a):
                raise BadInput(
                    f"{what}: returned action {plain(a)} for observation {i}, not in {self.action_space}"
                )
        return actions

    def _batch_space(self, n: int) -> Any:
        spaces = self.__dict__.setdefault("_batch_spaces", {})
        if n not in spaces:
            spaces[n] = batch_space(self.action_space, n)
        return spaces[n]


def _all_contained(space: Any, arr: np.ndarray) -> bool:
    """Every row of ``arr`` (n actions) in ``space``, decided on the whole array, as
    ``space.contains`` decides for one: a Discrete's integer actions in range, a Box's rows of
    its shape, of a dtype that casts to its own, within its bounds. False where the space is of
    another kind or an action is not contained (the caller then checks action by action)."""
    if type(space) is Discrete:  # min and max: two reductions, not two comparisons, an & and an all
        return (
            arr.ndim == 1
            and arr.dtype.kind in "iu"  # np.issubdtype(arr.dtype, np.integer), 10x faster
            and (arr.size == 0 or bool(arr.min() >= space.start and arr.max() < space.start + space.n))
        )
    if type(space) is Box:
        return (
            arr.shape[1:] == space.shape
            and np.can_cast(arr.dtype, space.dtype)
            and bool((arr >= space.low).all())
            and bool((arr <= space.high).all())
        )
    return False


__all__ = ["COPIES", "Episodes", "GymEpisodes", "OUTCOME_NAMES", "episode_seeds", "failing"]
