"""Stable-Baselines3 models as policies of ``riskrl certify`` and ``riskrl evaluate`` (the
optional extra ``riskrl[sb3]``): ``sb3:[ALGO:][stochastic:]PATH.zip``.

A zip saved by ``model.save`` does not record the algorithm's class: its ``data`` JSON holds the
constructor's arguments and the *policy* class (its module: ``stable_baselines3.dqn.policies``,
``...common.policies``, ...). ``ALGORITHMS`` infers the class from those: the policy's module, and
for the actor-critic family the keys only PPO records (``n_epochs``, ``clip_range``; A2C has
neither). TD3 and DDPG save the same policy class and keys, and a custom policy class names
no family: then ``sb3:ALGO:PATH.zip`` names it (it is checked against what the zip holds where
the zip tells). The data JSON is read without unpickling; ``ALGO.load`` then unpickles the
model, which runs code from the file as a ``module:function`` policy does (contained the same
way: any error is one ``BadInput`` naming the file). Models load on the CPU.

Actions are ``model.predict(obs, deterministic=True)`` by default. ``stochastic:`` samples
them: from the action probabilities where the algorithm gives them on a ``Discrete`` action
space (PPO and A2C: the policy's categorical distribution; DQN: epsilon-greedy at the
model's ``exploration_rate``, as its ``predict`` does), drawn with NumPy from a stream of the
certify / evaluate seed (``rng.seed_sequence(seed, seed index, PHASE_MC, (SAMPLING_PART,))``);
other action spaces sample through ``predict(deterministic=False)`` with torch's generator
reseeded from that stream for each call (``torch.random.fork_rng``: the global state is left
as it was). Sampled actions depend on the order of the calls: a rerun with the same inputs
reproduces them; a different batch size does not.

In a riskrl world (``read_policy``), a model observing ``Discrete(n_states)`` (the observation
of ``riskrl.gym``'s grid and finite envs: the state index) becomes a policy table, computed once
for every safe state: one action per state, or (``stochastic:``) the (S, A) action
probabilities, which riskrl's own kernels sample with their Monte Carlo streams. A model
observing points ``Box((2,))`` (the continuous env) is a callable of the continuous world; in a
free-heading world (``env.actions: {type: continuous}``) it must act in ``Box((1,))``, the angle.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from riskrl.base import rng as rngmod
from riskrl.base.errors import BadInput
from riskrl.envs.continuous import free_angle, has_speed
from riskrl.envs.grid import CELL_SAFE
from riskrl.worlds.foreign import ForeignPolicy, Selection, call_foreign

SB3_PREFIX = "sb3:"
STOCHASTIC = "stochastic"
EXTRA = "needs the sb3 extra: pip install 'riskrl[sb3]'"
SAMPLING_PART = 0x5B3  # the sub-stream of the Monte Carlo phase that samples an sb3 policy's actions


# --------------------------------------------------------------------------------------------
# Which algorithm a zip holds


def _actor_critic_probs(model: Any, obs: np.ndarray) -> np.ndarray | None:
    """(n, A) the categorical action probabilities of PPO / A2C (None: not a Discrete space)."""
    import torch  # the sb3 extra's (imported with stable_baselines3 already)

    with torch.no_grad():
        tensor, _ = model.policy.obs_to_tensor(obs)
        dist = model.policy.get_distribution(tensor).distribution
    probs = getattr(dist, "probs", None)
    return None if probs is None or probs.dim() != 2 else probs.cpu().numpy().astype(np.float64)


def _epsilon_greedy_probs(model: Any, obs: np.ndarray) -> np.ndarray:
    """(n, A) DQN's ``predict(deterministic=False)``: a uniform action with probability
    ``exploration_rate``, else the greedy one."""
    greedy = np.asarray(model.predict(obs, deterministic=True)[0]).reshape(-1)
    n_actions, eps = int(model.action_space.n), float(model.exploration_rate)
    probs = np.full((greedy.size, n_actions), eps / n_actions)
    probs[np.arange(greedy.size), greedy] += 1.0 - eps
    return probs


@dataclass(frozen=True)
class Algorithm:
    """An SB3 algorithm class: how its zip is recognised and how its actions are sampled.

    policy_module: the module of the policy class its zip records; requires / excludes: keys of
    the data JSON it always / never has (telling apart algorithms that share a policy module);
    probabilities: (model, obs (n, ...)) -> (n, A) its action probabilities on a Discrete action
    space (None: sample through ``predict``)."""

    name: str
    policy_module: str
    requires: tuple[str, ...] = ()
    excludes: tuple[str, ...] = ()
    probabilities: Callable[[Any, np.ndarray], np.ndarray | None] | None = None

    def fits(self, data: dict[str, Any], policy_module: str | None) -> bool:
        return (
            policy_module == self.policy_module
            and all(k in data for k in self.requires)
            and not any(k in data for k in self.excludes)
        )


_SB3 = "stable_baselines3"
ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm("PPO", f"{_SB3}.common.policies", requires=("n_epochs", "clip_range"),
                  probabilities=_actor_critic_probs),
        Algorithm("A2C", f"{_SB3}.common.policies", excludes=("n_epochs", "clip_range"),
                  probabilities=_actor_critic_probs),
        Algorithm("DQN", f"{_SB3}.dqn.policies", probabilities=_epsilon_greedy_probs),
        Algorithm("SAC", f"{_SB3}.sac.policies"),
        Algorithm("TD3", f"{_SB3}.td3.policies"),
        Algorithm("DDPG", f"{_SB3}.td3.policies"),
    )
}  # fmt: skip


@dataclass(frozen=True)
class SB3Spec:
    """``sb3:[ALGO:][stochastic:]PATH``, parsed."""

    path: Path
    algorithm: str | None = None
    stochastic: bool = False

    def text(self) -> str:
        """The spec with the path made absolute (what a certificate records)."""
        parts = [self.algorithm] if self.algorithm else []
        parts += [STOCHASTIC] if self.stochastic else []
        return SB3_PREFIX + "".join(f"{p}:" for p in parts) + str(self.path.resolve())


def is_sb3(text: str | Path) -> bool:
    return str(text).startswith(SB3_PREFIX)


def parse_spec(text: str) -> SB3Spec:
    """The fields of an ``sb3:`` policy; a path that exists is taken whole (it may hold ':')."""
    rest, algorithm, stochastic = text[len(SB3_PREFIX) :], None, False
    while not Path(rest).is_file():
        head, sep, tail = rest.partition(":")
        if not sep:
            break
        if head.lower() == STOCHASTIC and not stochastic:
            stochastic = True
        elif head.upper() in ALGORITHMS and algorithm is None:
            algorithm = head.upper()
        else:
            break
        rest = tail
    if not rest:
        raise BadInput(f"policy {text}: give the model's zip, sb3:PATH.zip or sb3:ALGO:PATH.zip")
    return SB3Spec(Path(rest), algorithm, stochastic)


def import_sb3(text: str) -> Any:
    """The stable_baselines3 package; BadInput naming the policy if the extra is missing."""
    try:
        return importlib.import_module(_SB3)
    except ModuleNotFoundError as e:
        if (e.name or "").split(".")[0] not in (_SB3, "torch"):
            raise
        raise BadInput(f"{text}: {EXTRA}") from None


def recorded_data(path: Path, text: str) -> dict[str, Any]:
    """The zip's ``data`` JSON, read as JSON (nothing unpickled); BadInput if it is not an SB3 zip."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data").decode())
    except KeyError:
        raise BadInput(f"policy {text}: {path}: no SB3 'data' entry (not a model.save zip)") from None
    except (OSError, zipfile.BadZipFile, ValueError, UnicodeDecodeError, EOFError) as e:
        raise BadInput(f"policy {text}: {path}: not a readable SB3 model zip ({type(e).__name__})") from None
    if not isinstance(data, dict):
        raise BadInput(f"policy {text}: {path}: its 'data' is not a JSON object (not a model.save zip)")
    return data


def algorithms_of(data: dict[str, Any]) -> list[str]:
    """The algorithms whose zip ``data`` can be (the policy class's module and the keys)."""
    policy = data.get("policy_class")
    module = policy.get("__module__") if isinstance(policy, dict) else None
    return [a.name for a in ALGORITHMS.values() if a.fits(data, module)]


def algorithm_for(spec: SB3Spec, data: dict[str, Any], text: str) -> str:
    """The algorithm named or inferred; BadInput when it cannot be told or contradicts the zip."""
    fits = algorithms_of(data)
    listed = ", ".join(ALGORITHMS)
    if spec.algorithm is None:
        if len(fits) == 1:
            return fits[0]
        could = f"it fits {' and '.join(fits)}" if fits else "its policy class is not one of SB3's"
        raise BadInput(
            f"policy {text}: the zip does not record its algorithm ({could}); name it: "
            f"sb3:ALGO:{spec.path} (ALGO one of {listed})"
        )
    if fits and spec.algorithm not in fits:
        raise BadInput(
            f"policy {text}: {spec.path} holds a {' or '.join(fits)} model (its policy class and "
            f"settings), not {spec.algorithm}"
        )
    return spec.algorithm


# --------------------------------------------------------------------------------------------
# The policy


@dataclass
class SB3Actions:
    """A loaded model as a policy: ``actions(obs)`` (n, ...) observations -> (n,) or (n, ...)
    actions, deterministic or sampled (module docstring); ``spec``, ``algorithm`` as read."""

    model: Any
    spec: SB3Spec
    algorithm: str
    text: str
    sampling: np.random.SeedSequence | None = None
    rng: np.random.Generator | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if self.sampling is not None:
            self.rng = np.random.Generator(np.random.SFC64(self.sampling))

    def __call__(self, obs: Any) -> np.ndarray:
        if not self.spec.stochastic:
            return self.model.predict(obs, deterministic=True)[0]
        probs = self.probabilities(obs)
        if probs is not None:
            return sample(probs, self.rng)
        import torch  # loaded with stable_baselines3

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(self.rng.integers(2**62)))
            return self.model.predict(obs, deterministic=False)[0]

    def probabilities(self, obs: Any) -> np.ndarray | None:
        """(n, A) action probabilities (a Discrete action space, an algorithm that gives them)."""
        rule = ALGORITHMS[self.algorithm].probabilities
        if rule is None or not hasattr(self.model.action_space, "n"):
            return None
        return rule(self.model, obs)


def sample(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(n,) one action per row of (n, A) probabilities: the first a with u < cumsum[a]."""
    cdf = np.cumsum(probs, axis=1)
    u = rng.random(len(probs)) * cdf[:, -1]
    return np.minimum((cdf <= u[:, None]).sum(axis=1), probs.shape[1] - 1).astype(np.int64)


def load(text: str, master: int = 0, seed: int = 0) -> SB3Actions:
    """The model of an ``sb3:`` policy; sampled actions (``stochastic:``) are seeded from
    (master, seed) (module docstring). BadInput for every problem, naming the file."""
    sb3 = import_sb3(text)
    spec = parse_spec(text)
    if not spec.path.is_file():
        hint = (
            f" (sb3:[ALGO:][{STOCHASTIC}:]PATH, ALGO one of {', '.join(ALGORITHMS)})"
            if ":" in str(spec.path)
            else ""
        )
        raise BadInput(f"policy {text}: no such file {spec.path}{hint}")
    algorithm = algorithm_for(spec, recorded_data(spec.path, text), text)
    cls = getattr(sb3, algorithm)
    model = call_foreign(
        f"policy {text}",
        lambda: cls.load(spec.path, device="cpu"),
        lambda e: f"{algorithm}.load({spec.path}) failed: {e}",
    )
    sampling = None
    if spec.stochastic:
        sampling = rngmod.seed_sequence(master, seed, rngmod.PHASE_MC, (SAMPLING_PART,))
    return SB3Actions(model, spec, algorithm, text, sampling)


# --------------------------------------------------------------------------------------------
# In a riskrl world


def read_policy(world: Any, text: str, sel: Selection, master: int) -> ForeignPolicy:
    """The policy ``text`` in ``world``: an ``sb3:`` model (module docstring), else what the
    world reads itself (``World.foreign.read_policy``). ``master``: the seed sampled actions of a
    callable derive from (with ``sel.seed``)."""
    if not is_sb3(text):
        return world.foreign.read_policy(text, sel)
    points = getattr(world, "n_states", None) is None  # a continuous world's callable takes --eta
    for name, value in (("--eta", None if points else sel.eta), ("--delta", sel.delta)):
        if value is not None:
            raise BadInput(f"policy {text}: {name} picks rows of a CSV; an sb3 zip holds one policy")
    seed = int(sel.seed or 0)
    actions = load(text, master, seed)
    model, what = actions.model, f"policy {text}"
    obs_space, act_space = model.observation_space, model.action_space
    n_states, n_actions = getattr(world, "n_states", None), len(world.action_names)
    if n_states is None and free_angle(world.model):  # a heading angle: a Box((1,)) agent
        shape, box = (
            ((2,), "Box((-pi, 0), (pi, 1), (2,))") if has_speed(world.model) else ((1,), "Box(-pi, pi, (1,))")
        )
        if getattr(act_space, "shape", None) != shape or hasattr(act_space, "n"):
            raise BadInput(f"{what}: acts in {act_space}; the {world.name} world's actions are {box}")
    elif getattr(act_space, "n", None) != n_actions:
        raise BadInput(f"{what}: acts in {act_space}; the {world.name} world has Discrete({n_actions})")
    if n_states is not None and getattr(obs_space, "n", None) == n_states:
        return _table_policy(world, actions, text, seed)
    if n_states is None and getattr(obs_space, "shape", None) == (2,) and not hasattr(obs_space, "n"):
        eta = float("nan") if sel.eta is None else float(sel.eta)  # as a module:function's
        return ForeignPolicy("callable", _points(actions), text, eta, seed)
    seen = f"Discrete({n_states}) state indices" if n_states is not None else "points Box((2,))"
    raise BadInput(f"{what}: observes {obs_space}; the {world.name} world's observations are {seen}")


def _table_policy(world: Any, actions: SB3Actions, text: str, seed: int) -> ForeignPolicy:
    """One action (or the action probabilities) per state, computed for every safe state."""
    safe = np.flatnonzero(world.model.kind == CELL_SAFE)
    n_states, n_actions = int(world.n_states), len(world.action_names)
    what = f"policy {text}"
    if not actions.spec.stochastic:
        got = call_foreign(what, lambda: actions.model.predict(safe, deterministic=True)[0], str)
        table = np.zeros(n_states, dtype=np.int64)
        table[safe] = np.asarray(got, dtype=np.int64).reshape(-1)
        return ForeignPolicy("deterministic", table, text, float("nan"), seed)
    probs = call_foreign(what, lambda: actions.probabilities(safe), str)
    if probs is None:
        raise BadInput(f"{what}: {actions.algorithm} gives no action probabilities to sample a table from")
    table = np.tile(np.eye(n_actions)[0], (n_states, 1))
    table[safe] = probs / probs.sum(axis=1, keepdims=True)
    if np.all(table.max(axis=1) == 1.0):  # a policy that samples nothing is deterministic
        greedy = np.argmax(table, axis=1).astype(np.int64)
        return ForeignPolicy("deterministic", greedy, text, float("nan"), seed)
    return ForeignPolicy("stochastic", table, text, float("nan"), seed)


def _points(actions: SB3Actions) -> Callable[[np.ndarray], np.ndarray]:
    """The continuous world's callable: (n, 2) float64 states -> (n,) actions ((n, 2) (angle,
    speed) of a Box((2,)) agent of a world with a speed factor)."""

    def policy(states: np.ndarray) -> np.ndarray:
        out = np.asarray(actions(states.astype(actions.model.observation_space.dtype)))
        if out.ndim > 1 and out.size == 2 * len(states):  # (angle, speed) rows
            return out.reshape(len(states), 2)
        return out.reshape(-1)

    policy.sb3 = actions  # type: ignore[attr-defined]
    return policy


def record(text: str) -> dict[str, Any]:
    """What a certificate records of an ``sb3:`` policy already read (``load``): its zip (``path``,
    the spec with the path absolute as ``spec``), algorithm, actions and versions."""
    spec = parse_spec(text)
    algorithm = algorithm_for(spec, recorded_data(spec.path, text), text)
    versions = {p: importlib.metadata.version(p) for p in ("stable_baselines3", "torch")}
    actions = "sampled (stochastic)" if spec.stochastic else "deterministic (predict(deterministic=True))"
    return {"path": spec.path, "spec": spec.text(), "algorithm": algorithm, "actions": actions, **versions}
