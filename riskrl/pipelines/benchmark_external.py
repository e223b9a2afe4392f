"""Methods riskrl did not write, in ``riskrl benchmark``: a suite's ``external:`` entries.

A suite lists them beside its built-in ``methods``::

    external:
      - name: my-pid                               # its rows of benchmark.csv
        entry: examples/pid_lagrangian_gym.py:train  # or a dotted module:function
        options: {batch: 100}                      # keyword arguments of every call (default none)

``entry`` is resolved as ``riskrl evaluate`` resolves a callable policy (``worlds.foreign``): a
dotted ``module:function`` importable from the current directory or ``sys.path``, or a
``path/file.py:function``, a relative path taken from the suite file's folder (as its
``experiment:`` files are). Every entry is imported before anything is trained.

**The call**, once per (world, Delta, seed): ``function(env_factory, budget, delta, seed,
**options)``:

* ``env_factory()`` returns a fresh Gymnasium env of the world (``gymnasium.make`` of the
  world's ``riskrl/`` id, ``experiment=`` the suite world's experiment after its ``set:``
  overrides, its ``constraint:`` dropped; rewards without eta: the cost is ``info["cost"]``;
  episodes capped at ``risk.max_steps``, the cap being ``truncated``) inside riskrl's step
  counter (``gym.counting.StepCounter``). The env is not seeded: seed it with ``reset(seed=)``.
* ``budget``: the suite's ``budget``, training episodes (the function is trusted to keep to it;
  a row whose function used more says so in its note).
* ``delta``: the chance constraint's Delta (P_fail <= Delta); ``seed``: the master seed of this
  replica (benchmark.csv's ``seed``).

It returns a **policy**: a callable from a batch of the env's observations to actions (grid,
finite and racetrack worlds: an (n,) int64 array of state indices, the env's ``Discrete``
observation, called once with every safe state to make the policy table; continuous worlds: an
(n, 2) float64 array of points, called once per step of the judging rollouts, as ``riskrl
evaluate``'s ``module:function``), a NumPy array (a policy table, as a ``.npy`` of ``riskrl
evaluate`` holds), or a string / path that ``riskrl evaluate`` takes as its POLICY (a ``.csv`` /
``.npy`` file, ``module:function``, ``sb3:[ALGO:]PATH.zip``); each read and checked as
``riskrl evaluate`` reads it.

**The row**: judged as a built-in method's policy is (``benchmark_methods._judge``: the world's
judge from master seed ``seed``'s judging streams, seed index 0, which the method never saw):
exactly and uncapped on tabular worlds, by ``mc_episodes`` Monte Carlo rollouts in the true
dynamics with a 95% Wilson interval in continuous worlds (``World.foreign.rollouts``: NumPy's
SFC64 of the same SeedSequence the kernels' judging stream comes from). ``train_episodes`` and
``env_steps`` are what the step counter saw in every env the factory made; ``wall_seconds``
the call and reading its policy (not the judging); ``eta`` is blank.

**Foreign code is contained** (``worlds.foreign.call_foreign``): whatever importing the entry,
the call or reading its policy raises (any exception, ``SystemExit``, a ``KeyboardInterrupt`` of
its own), and a policy that is not one, ends the benchmark with one line naming the method, its
entry and the (world, Delta, seed), exit 2; the output directory is staged, so nothing is
written. An error rather than a row note: a method that fails in one cell is broken, and rows
without it would make its statistics look better than they are.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator

from riskrl.base.config import ConfigError
from riskrl.base.errors import BadInput
from riskrl.base.rng import PHASE_JUDGE
from riskrl.envs.grid import CELL_SAFE
from riskrl.pipelines.benchmark_methods import METHODS, BenchmarkMethod, Outcome, _judge, _outcome
from riskrl.worlds import World, sb3
from riskrl.worlds.continuous_eval import policy_actions
from riskrl.worlds.foreign import CALLABLE, ForeignPolicy, Selection, call_foreign, load_callable
from riskrl.worlds.runs import mc_table

BUILT_IN_ROWS = frozenset(row for m in METHODS.values() for row in m.rows)
GYM_EXTRA = "external benchmark methods need the gym extra: pip install 'riskrl[gym]'"


def _not_built_in(name: str) -> str:
    if name in BUILT_IN_ROWS:
        raise ValueError(f"{name} is a built-in method's row; choose another name")
    return name


class ExternalMethod(BaseModel):
    """One ``external:`` entry of a suite (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$"), AfterValidator(_not_built_in)]
    entry: str
    options: dict[str, Any] = {}

    @field_validator("entry")
    @classmethod
    def _entry(cls, v: str) -> str:
        if not CALLABLE.match(v):
            raise ValueError(f"{v!r}: expected module:function or path/file.py:function")
        return v


def _distinct(methods: list[ExternalMethod]) -> list[ExternalMethod]:
    names = [m.name for m in methods]
    if len(set(names)) != len(names):
        raise ValueError("names must be distinct")
    return methods


External = Annotated[list[ExternalMethod], AfterValidator(_distinct)]  # the suite's ``external:``


def suite_methods(suite: Any, suite_path: Path) -> dict[str, BenchmarkMethod]:
    """The suite's methods in the order they run: the built-ins it lists (``methods``), then its
    external ones, each entry imported now (a ConfigError naming the suite file and the key)."""
    methods = {name: METHODS[name] for name in suite.methods}
    for i, ext in enumerate(suite.external):
        fn = _load(ext, Path(suite_path), f"{suite_path}: external[{i}].entry")
        methods[ext.name] = BenchmarkMethod(ext.name, _outcomes(ext, fn), prepare=_world_name)
    return methods


def method_rows(suite: Any) -> dict[str, tuple[str, ...]]:
    """Each of the suite's methods (in run order) -> its rows of benchmark.csv, without importing
    any entry (an external method has one row, its name)."""
    return {name: METHODS[name].rows for name in suite.methods} | {
        ext.name: (ext.name,) for ext in suite.external
    }


def _load(ext: ExternalMethod, suite_path: Path, where: str) -> Callable:
    module, _, name = ext.entry.rpartition(":")
    if module.endswith(".py") or "/" in module:
        path = Path(module).expanduser()
        module = str(path if path.is_absolute() else suite_path.parent / path)
    try:
        return load_callable(module, name)
    except BadInput as e:  # "policy M:F: ..." -> the suite's key
        raise ConfigError(f"{where}: {str(e).removeprefix(f'policy {module}:{name}: ')}") from None


def _world_name(world: World, suite: Any, suite_world: Any, seeds: list[int], progress: Any) -> str:
    return suite_world.name  # for the messages of ``outcomes``


def _outcomes(ext: ExternalMethod, fn: Callable) -> Callable[..., tuple[Outcome, ...]]:
    def outcomes(world: World, world_name: str, suite: Any, delta: float, seed: int) -> tuple[Outcome, ...]:
        try:
            from riskrl.gym.counting import Counts, env_factory
        except ImportError:
            raise BadInput(f"benchmark: external method {ext.name}: {GYM_EXTRA}") from None
        method = f"external method {ext.name} ({ext.entry})"
        what = f"benchmark: {method}: world {world_name}, Delta {delta:g}, seed {seed}"
        counts = Counts()
        try:
            make = env_factory(world.exp, counts)
        except KeyError:
            raise BadInput(f"{what}: the {world.name} world has no Gymnasium env") from None
        t0 = time.perf_counter()
        returned = call_foreign(
            what,
            lambda: fn(make, int(suite.budget), float(delta), int(seed), **ext.options),
            lambda e: f"raised {e}",
        )
        pol = call_foreign(
            what, lambda: policy_of(world, returned, what, seed, f"of {method}"), lambda e: f"its policy: {e}"
        )
        seconds = time.perf_counter() - t0
        note = (
            "" if counts.episodes <= suite.budget else f"used {counts.episodes:,} episodes, over the budget"
        )
        judged = judge(world, pol, seed, suite.mc_episodes)
        used = {"train_episodes": counts.episodes, "env_steps": counts.steps, "seconds": seconds}
        return (_outcome(judged, note=note, **used),)

    return outcomes


# --------------------------------------------------------------------------------------------
# What a method returned, as riskrl evaluate reads it


def policy_of(world: World, returned: Any, what: str, seed: int, name: str) -> ForeignPolicy:
    """The policy a function returned (module docstring), read and checked; BadInput naming
    ``what``. ``name``: how the judging's messages name the policy (``policy <name>: ...``)."""
    if isinstance(returned, str | Path):
        try:
            return sb3.read_policy(world, str(returned), Selection(), seed)
        except BadInput as e:
            raise BadInput(f"{what}: returned {e}") from None
    if isinstance(returned, np.ndarray):
        with tempfile.TemporaryDirectory() as tmp:
            path = (Path(tmp) / "returned").with_suffix(".npy")  # a temporary, not an output
            np.save(path, returned, allow_pickle=False)
            try:
                pol = world.foreign.read_policy(str(path), Selection())
            except BadInput as e:
                raise BadInput(f"{what}: returned an array that is not a policy: {e}") from None
        return ForeignPolicy(pol.kind, pol.data, name, seed=seed)
    if not callable(returned):
        raise BadInput(f"{what}: returned a {type(returned).__name__}, not a policy")
    n_states = getattr(world, "n_states", None)
    if n_states is None:  # points in, actions out: what evaluate's module:function is
        pol = ForeignPolicy("callable", returned, name, seed=seed)
        world.foreign.check_callable(pol, f"{what}: its policy")
        return pol
    safe = np.flatnonzero(world.model.kind == CELL_SAFE).astype(np.int64)
    table = np.zeros(int(n_states), dtype=np.int64)
    table[safe] = policy_actions(returned(safe.copy()), safe.size, f"{what}: its policy", world.action_names)
    return ForeignPolicy("deterministic", table, name, seed=seed)


def _judge_table(world: World, pol: ForeignPolicy, master_seed: int, episodes: int) -> dict:
    return _judge(world, pol.data, master_seed, episodes)


def _judge_rollouts(world: World, pol: ForeignPolicy, master_seed: int, episodes: int) -> dict:
    t = mc_table(world.foreign.rollouts(pol, master_seed, 0, PHASE_JUDGE, episodes))
    return {
        "travel_return": float(t["travel_return_mc"][0]),
        "p_fail": float(t["p_fail_mc"][0]),
        "p_fail_low": float(t["p_fail_mc_low"][0]),
        "p_fail_high": float(t["p_fail_mc_high"][0]),
    }


# A foreign policy's kind (``ForeignPolicy.kind``) -> how the benchmark judges it: tables by the
# world's judge as built-in policies, lattices and callables by Monte Carlo in the true dynamics.
JUDGES = {
    "deterministic": _judge_table,
    "stochastic": _judge_table,
    "lattice": _judge_rollouts,
    "angle_lattice": _judge_rollouts,
    "callable": _judge_rollouts,
}


def judge(world: World, pol: ForeignPolicy, master_seed: int, episodes: int) -> dict:
    """travel_return, p_fail, p_fail_low, p_fail_high of a foreign policy (module docstring)."""
    return JUDGES[pol.kind](world, pol, master_seed, episodes)
