"""riskrl's native vector envs as Stable-Baselines3 ``VecEnv``s (the optional extra ``riskrl[sb3]``).

SB3 cannot take a Gymnasium ``VectorEnv``; ``make_vec_env(id, n_envs, seed=...)`` gives the
native vector env of ``id`` (``gymnasium.make_vec(id, n_envs, vectorization_mode=
"vector_entry_point")``: every copy stepped in one Numba kernel, ``riskrl.gym.vector``) behind
SB3's ``VecEnv`` interface, for ``PPO("MlpPolicy", make_vec_env("riskrl/PaperGrid-v0", 8))``.

Autoreset: the native env resets a finished copy on the *next* step (Gymnasium 1.x next-step
autoreset: that step ignores its action and returns reward 0); SB3 expects the reset in the same
step. So after each step every finished copy is reset here at once -- put back at its start, as
the native ``reset`` does (riskrl's envs always start at the world's start) -- and its entry of
the step's observations is the start observation, the final one in ``infos[i]
["terminal_observation"]``; ``infos[i]["TimeLimit.truncated"]`` is ``truncated and not
terminated`` and ``reset_infos[i]`` the start's info, all as ``DummyVecEnv`` of the single env
gives. Rewards are float32 as there. ``infos[i]`` holds the copy's entries of the native info
(``cost``, ``outcome``, ``row`` / ``col``) as Python scalars.

Randomness: the native env draws every copy's noise from one generator, seeded by the first
``reset`` after ``seed(s)`` (SB3 ``VecEnv.seed`` sets seeds s, s + 1, ...; the first one seeds
it). Runs are reproducible from the seed, but a copy's draws are not those of
``DummyVecEnv``'s copy seeded with s + i: the two agree step for step only where the world has
no noise (``success_prob=1`` grids), and in distribution otherwise.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

# The native env's per-copy arrays that a reset puts back (``riskrl.gym.vector._WorldVectorEnv``).
_COPY_STATE = ("state", "steps", "prev_done")


def make_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None, **kwargs: Any) -> NativeVecEnv:
    """``n_envs`` copies of ``env_id`` (a riskrl id with a native vector env: ``PaperGrid-v0``,
    ``Grid-v0``, ``PaperContinuous-v0``, ``Continuous-v0``) as an SB3 ``VecEnv``; ``kwargs`` go
    to the env (``experiment=``, ``config=``, ``eta=``, ``max_steps=``, ...)."""
    spec = gymnasium.spec(env_id)
    if spec.vector_entry_point is None:
        raise ValueError(
            f"{env_id} has no native vector env; use stable_baselines3.common.env_util.make_vec_env"
            f"({env_id!r}, n_envs) (a DummyVecEnv of the single env)"
        )
    venv = NativeVecEnv(gymnasium.make_vec(env_id, n_envs, vectorization_mode="vector_entry_point", **kwargs))
    if seed is not None:
        venv.seed(seed)
    return venv


class NativeVecEnv(VecEnv):
    """A riskrl native vector env (``riskrl.gym.vector``) as an SB3 ``VecEnv`` (module docstring)."""

    def __init__(self, env: gymnasium.vector.VectorEnv):
        native = env.unwrapped
        missing = [name for name in _COPY_STATE if not hasattr(native, name)]
        if missing:
            raise TypeError(f"{type(native).__name__} is not a riskrl native vector env (no {missing[0]})")
        self.env, self.native = env, native
        self._actions: np.ndarray | None = None
        self._start: dict[str, np.ndarray] = {}
        self._start_obs: np.ndarray | None = None
        self._start_info: dict[str, np.ndarray] = {}
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self) -> np.ndarray:
        obs, info = self.env.reset(seed=self._seeds[0])
        self._start = {name: getattr(self.native, name).copy() for name in _COPY_STATE}
        self._start_obs, self._start_info = np.copy(obs), dict(info)
        self.reset_infos = [self._copy_info(info, i) for i in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        self._actions = actions.reshape(self.num_envs) if actions.size == self.num_envs else actions

    def step_wait(self):
        if self._start_obs is None:
            raise RuntimeError("step before reset: call reset() first")
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        done = terminated | truncated
        infos = [self._copy_info(info, i) for i in range(self.num_envs)]
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        ended = np.flatnonzero(done)
        if ended.size:
            for i in ended:
                last = obs[i]  # a scalar (Discrete) as the single env returns it: an int
                infos[i]["terminal_observation"] = last.item() if np.ndim(last) == 0 else np.copy(last)
                self.reset_infos[i] = self._copy_info(self._start_info, i)
            for name, start in self._start.items():  # the same-step reset
                getattr(self.native, name)[ended] = start[ended]
            obs = np.copy(obs)
            obs[ended] = self._start_obs[ended]
        return obs, reward.astype(np.float32), done, infos

    @staticmethod
    def _copy_info(info: dict[str, Any], i: int) -> dict[str, Any]:
        """Copy i's entries of a vector info dict, as Python scalars (the single env's types)."""
        out = {}
        for key, value in info.items():
            if key.startswith("_"):  # Gymnasium's masks of which copies hold the key
                continue
            item = value[i]
            out[key] = item.item() if isinstance(item, np.generic) else item
        return out

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The one native env's attribute, once per index (the copies share the env)."""
        return [getattr(self.native, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.native, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Calls the native env's method once; its result repeated for each index."""
        result = getattr(self.native, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> list[None]:
        return [None for _ in range(self.num_envs)]


__all__ = ["NativeVecEnv", "make_vec_env"]
