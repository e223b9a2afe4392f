"""Experiment files: YAML -> validated, fully resolved config objects.

Validation is one pass with pydantic (extra keys forbidden); every problem is reported with its
dotted path, e.g. ``experiments/x.yaml: train.episodes: must be > 0``. The CLI prints the
message on one line and exits with code 2.

Types are strict where YAML makes mistakes easy: a number is a number (``true`` is not 1, the
quoted ``"2"`` is not 2; an integer is a fine float, ``eta: 15``), a key appears once in a
mapping, and a file is UTF-8 text nested at most ``MAX_DEPTH`` levels. PyYAML reads YAML 1.1,
where an exponent without a point (``1e6``) is text: such text is taken as the number it spells.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    Field,
    SerializerFunctionWrapHandler,
    ValidationError,
    create_model,
    field_validator,
    model_serializer,
    model_validator,
)

from riskrl.base import multiplier_methods
from riskrl.base.config_envs import (
    ContinuousActions,
    ContinuousEnv,
    FiniteEnv,
    GridEnv,
    RacetrackEnv,
)
from riskrl.base.config_types import Float, Int, PositiveInt, Probability, _Model
from riskrl.base.errors import RiskrlError
from riskrl.base.multiplier_methods import Gain


class ConfigError(RiskrlError, ValueError):
    """Invalid experiment file or override; ``str(err)`` is a one-line message."""


class Features(_Model):
    """Linear features for the continuous world: tile coding or polynomial [1, x1, x2, x1*x2]."""

    type: Literal["tile", "poly"] = "tile"
    low: tuple[Float, Float] = (0.0, 0.0)
    high: tuple[Float, Float] = (0.7, 0.7)
    width: tuple[Annotated[Float, Field(gt=0)], Annotated[Float, Field(gt=0)]] = (0.1, 0.1)
    tilings: PositiveInt = 1

    @model_validator(mode="after")
    def _check_range(self) -> Features:
        if not (self.low[0] < self.high[0] and self.low[1] < self.high[1]):
            raise ValueError(f"low: {list(self.low)} must be below high {list(self.high)}")
        return self


def _as_list(v: Any) -> Any:
    """A number given where a list of run groups is expected: a list of one (text and booleans
    too, so the message says what is wrong with the value, not that it is not a list)."""
    return [v] if isinstance(v, (int, float, str)) else v


def _run_groups(v: list[float], one: str, key: str) -> list[float]:
    """The values of a run-group list (``rewards.eta``, ``constraint.delta``): some, distinct."""
    if not v:
        raise ValueError(f"give at least one {one}")
    if len(set(v)) != len(v):
        raise ValueError(f"{key} values must be distinct")
    return v


class Rewards(_Model):
    """-lambda every step, +R^G on reaching a goal, -eta on entering an unsafe state (eq. 10).

    ``eta`` is the fixed price of each run group; an experiment with a ``constraint`` section
    learns eta instead and gives no ``eta`` here.
    """

    step_cost: Annotated[Float, Field(ge=0.0)] = 1.0
    goal_reward: Float = 5.0
    eta: list[Annotated[Float, Field(ge=0.0)]] | None = None

    @field_validator("eta", mode="before")
    @classmethod
    def _scalar_to_list(cls, v: Any) -> Any:
        return _as_list(v)

    @field_validator("eta")
    @classmethod
    def _non_empty(cls, v: list[float] | None) -> list[float] | None:
        return v if v is None else _run_groups(v, "eta", "eta")


def _gain_field(g: Gain) -> tuple[Any, Any]:
    bounds = {k: v for k, v in (("ge", g.ge), ("gt", g.gt), ("lt", g.lt)) if v is not None}
    return Annotated[Int if g.integer else Float, Field(**bounds)], g.default


class _MultiplierBase(_Model):
    @model_validator(mode="after")
    def _check_init(self) -> _MultiplierBase:
        if self.eta_init > self.eta_max:
            raise ValueError(f"eta_init: {self.eta_init:g} is above eta_max {self.eta_max:g}")
        return self


# The gains of every method of ``base.multiplier_methods.METHODS``, declared there once.
Multiplier = create_model(
    "Multiplier",
    __base__=_MultiplierBase,
    __doc__="""Gains of an online Lagrange multiplier (``algorithms.multipliers``: the update rules,
    the defaults and where they come from; ``base.multiplier_methods``: the registry).""",
    __module__=__name__,
    **{g.name: _gain_field(g) for g in multiplier_methods.all_gains()},
)


class Constraint(Multiplier):
    """The chance constraint P_fail <= Delta, met by learning eta online beside the policy.

    Each Delta of ``delta`` is a run group (as each eta of ``rewards.eta`` is without this
    section); every ``update_every`` training episodes each run's eta is updated from the
    block's failure fraction (a capped episode counts as a failure with ``risk.timeout: fail``)
    by ``method``. ``eval_episodes``: Monte Carlo rollouts of each greedy snapshot where the
    model is not known exactly (continuous worlds); grids evaluate them exactly. ``cost``: what
    the update compares with Delta, ``training`` (the block's training episodes from the start,
    the default) or ``greedy`` (the P_fail of the block's greedy policy, as tracked: exact on
    grids, ``eval_episodes`` Monte Carlo rollouts elsewhere; for a learner whose behaviour
    policy stays far riskier than its greedy one, as the actor-critic's fixed-std Gaussian).
    """

    delta: list[Annotated[Float, Field(gt=0.0, lt=1.0)]]
    method: Literal[multiplier_methods.NAMES] = multiplier_methods.DEFAULT  # type: ignore[valid-type]
    eval_episodes: PositiveInt = 1000
    cost: Literal["training", "greedy"] = "training"

    @model_serializer(mode="wrap")
    def _leave_out_default_cost(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out = handler(self)
        if self.cost == "training":
            out.pop("cost", None)  # the default: config.yaml as before
        return out

    @field_validator("delta", mode="before")
    @classmethod
    def _scalar_to_list(cls, v: Any) -> Any:
        return _as_list(v)

    @field_validator("delta")
    @classmethod
    def _distinct(cls, v: list[float]) -> list[float]:
        return _run_groups(v, "Delta", "delta")


class Schedule(_Model):
    """Step size / exploration schedule over episodes.

    ``harmonic``: value 1 / (k + offset) in the k-th block (k = 1, 2, ...) of ``every`` episodes
    (the paper: offset 0 for the grid, 1 for the continuous world). ``constant``: ``value``.
    """

    type: Literal["harmonic", "constant"] = "harmonic"
    every: PositiveInt = 1000
    offset: Annotated[Float, Field(ge=0.0)] = 0.0
    value: Annotated[Float, Field(gt=0.0, le=1.0)] = 0.1


class ActorCriticOptions(_Model):
    """``train.actor_critic``: the Gaussian policy of ``train.algorithm: actor_critic``
    (``algorithms.actor_critic``): its ``std`` (radians), the actor's step size as a
    multiple of the critic's (``actor_ratio``; the critic's is the schedule's alpha), the share
    of episodes started at a uniform safe point of the box (``explore``: exploring starts) and
    whether the actor follows the natural gradient of the mean (``natural``: the plain gradient
    times std^2); ``std_final``: if set, the std anneals geometrically from ``std`` in the first
    episode to ``std_final`` in the last (``algorithms.actor_critic.std_values``; unset: fixed);
    ``risk_policy``: the policy TD(0) and Monte Carlo judge, the greedy mean heading theta = mu(s)
    (``mean``, reported by default) or the Gaussian policy the actor-critic samples from at the
    end of training (``stochastic``). An online multiplier's cost is the failure rate of the
    training episodes from I, i.e. of the policy sampled then, unless ``constraint.cost:
    greedy``. Defaults chosen by measurement (docs/continuous-results.md); the first version
    (std 0.5, actor_ratio 0.05, explore 0, natural false) learned to fail at once."""

    std: Annotated[Float, Field(gt=0.0)] = 0.35
    actor_ratio: Annotated[Float, Field(gt=0.0)] = 0.1
    explore: Probability = 0.5
    natural: bool = True
    risk_policy: Literal["mean", "stochastic"] = "mean"
    std_final: Annotated[Float, Field(gt=0.0)] | None = None

    @model_serializer(mode="wrap")
    def _leave_out_unset(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out = handler(self)
        if self.std_final is None:
            out.pop("std_final", None)  # a fixed std: config.yaml as before
        return out


@dataclass(frozen=True)
class LearnerRule:
    """What config validation knows of one learner (``train.algorithm``): the worlds it fits
    (``env.type``), the action set it needs (``actions``: ``finite`` or ``free``, the continuous
    world's ``env.actions``; None: any), whether online multipliers (``constraint:``) are wired
    to it, and its own settings section ``train.<name>`` (``options``: the pydantic model that
    declares their defaults; None: it has none)."""

    worlds: tuple[str, ...]
    actions: str | None = None
    online: bool = True
    options: type[_Model] | None = None


# The learners (``train.algorithm``): the one table config checks experiments against. Their
# kernels, progress text and policy form are ``worlds.learners.LEARNERS``, keyed the same way
# (``tests/test_layout.py`` checks both tables name the same learners).
LEARNERS: dict[str, LearnerRule] = {
    "q_learning": LearnerRule(("grid", "finite", "racetrack")),
    "sarsa": LearnerRule(("continuous",), actions="finite"),
    "actor_critic": LearnerRule(("continuous",), actions="free", options=ActorCriticOptions),
}
ENV_TYPES = ("grid", "continuous", "finite", "racetrack")  # the tags of Experiment.env's union
FEATURE_WORLDS = ("continuous",)  # the worlds that take ``features``


def learners_of(env_type: str) -> tuple[str, ...]:
    """The learners that fit a world, in table order."""
    return tuple(name for name, rule in LEARNERS.items() if env_type in rule.worlds)


class Train(_Model):
    algorithm: Literal[tuple(LEARNERS)]  # type: ignore[valid-type]
    episodes: PositiveInt = 100_000
    seeds: PositiveInt = 10
    seed: Annotated[Int, Field(ge=0)] = 0
    gamma: Probability = 1.0
    schedule: Schedule = Schedule()
    max_steps: PositiveInt = 1000
    log_every: PositiveInt = 100
    max_weight: Annotated[Float, Field(gt=0)] = 1e6
    actor_critic: ActorCriticOptions | None = None  # filled in for actor_critic (resolved())

    @model_serializer(mode="wrap")
    def _leave_out_actor_critic(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out = handler(self)
        if self.actor_critic is None:
            out.pop("actor_critic", None)  # other learners: config.yaml as before
        return out


class Risk(_Model):
    """Risk estimation of each learned greedy policy (Algorithms 2 and 4, plus Monte Carlo).

    ``timeout: fail`` counts an episode capped at ``max_steps`` as a failure (the paper's code);
    ``timeout: exclude`` treats it as a truncation (bootstrap, no failure).
    """

    episodes: Annotated[Int, Field(ge=0)] = 100_000
    max_steps: PositiveInt = 100
    timeout: Literal["fail", "exclude"] = "fail"
    mc_episodes: Annotated[Int, Field(ge=0)] = 100_000
    log_every: PositiveInt = 100
    schedule: Schedule | None = None  # default: the training schedule


class Experiment(_Model):
    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")]
    env: Annotated[GridEnv | ContinuousEnv | FiniteEnv | RacetrackEnv, Field(discriminator="type")]
    features: Features | None = None
    rewards: Rewards
    train: Train
    risk: Risk = Risk()
    constraint: Constraint | None = None

    @property
    def run_key(self) -> str:
        """What tells the run groups apart: ``eta`` (fixed prices) or ``delta`` (constraint)."""
        return "eta" if self.constraint is None else "delta"

    @property
    def run_groups(self) -> list[float]:
        """The eta of each run group, or its Delta for a constrained experiment."""
        return list(self.rewards.eta) if self.constraint is None else list(self.constraint.delta)

    @model_validator(mode="after")
    def _check_combination(self) -> Experiment:
        if self.constraint is None and self.rewards.eta is None:
            raise ValueError("rewards.eta: required key is missing (or give a constraint section)")
        if self.constraint is not None:
            if self.rewards.eta is not None:
                raise ValueError(
                    "rewards.eta: give either fixed etas or a constraint section (eta learned "
                    "online), not both (drop one, e.g. --set rewards.eta=null)"
                )
            every = self.constraint.update_every
            if every % self.train.log_every:
                raise ValueError(
                    f"constraint.update_every: {every} must be a multiple of train.log_every "
                    f"({self.train.log_every})"
                )
            if every > self.train.episodes:
                raise ValueError(f"constraint.update_every: {every} must be <= train.episodes")
        name = self.train.algorithm
        rule = LEARNERS[name]
        if self.env.type not in rule.worlds:
            learners = learners_of(self.env.type)
            raise ValueError(
                f"train.algorithm: the {self.env.type} world learns with {' or '.join(learners)}"
            )
        free_angle = isinstance(getattr(self.env, "actions", None), ContinuousActions)
        if free_angle and rule.actions == "finite":
            raise ValueError(
                f"train.algorithm: {name} needs a finite action set (env.actions: compass or headings)"
            )
        if rule.actions == "free" and not free_angle:
            raise ValueError(f"train.algorithm: {name} needs env.actions: {{type: continuous}}")
        if not rule.online and self.constraint is not None:
            raise ValueError(f"constraint: online multipliers are not wired to {name} yet")
        ac = self.train.actor_critic
        if self.constraint is not None and ac is not None and ac.explore >= 1:
            raise ValueError(
                "train.actor_critic.explore: must be < 1 with a constraint: section (the "
                "multiplier's cost is the failure rate of the training episodes from the start)"
            )
        for other, r in LEARNERS.items():
            if r.options is not None and other != name and getattr(self.train, other) is not None:
                raise ValueError(f"train.{other}: only for train.algorithm: {other}")
        if self.features is not None and self.env.type not in FEATURE_WORLDS:
            raise ValueError("features: only continuous worlds take features")
        if self.train.log_every > self.train.episodes:
            raise ValueError("train.log_every: must be <= train.episodes")
        if self.risk.episodes and self.risk.log_every > self.risk.episodes:
            raise ValueError("risk.log_every: must be <= risk.episodes")
        return self

    def resolved(self) -> Experiment:
        """Defaults made explicit: the config that ``config.yaml`` records."""
        update: dict[str, Any] = {}
        if self.risk.schedule is None:
            update["risk"] = self.risk.model_copy(update={"schedule": self.train.schedule})
        if self.env.type == "continuous" and self.features is None:
            update["features"] = Features()
        options = LEARNERS[self.train.algorithm].options
        if options is not None and getattr(self.train, self.train.algorithm) is None:
            update["train"] = self.train.model_copy(update={self.train.algorithm: options()})
        return self.model_copy(update=update) if update else self

    def to_dict(self) -> dict[str, Any]:
        """The mapping config.yaml records; the sections an experiment leaves out (``constraint``,
        ``rewards.eta`` of a constrained one) are left out, so it loads back equal."""
        out = self.model_dump(mode="json")
        if self.constraint is None:
            del out["constraint"]
        else:
            del out["rewards"]["eta"]
        return out


# --------------------------------------------------------------------------------------------
# Loading


def _format_loc(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for i, p in enumerate(loc):
        # Drop the discriminator tag pydantic inserts ("env.grid.layout" -> "env.layout").
        if i == 1 and loc[0] == "env" and p in ENV_TYPES:
            continue
        if isinstance(p, int):
            parts[-1:] = [f"{parts[-1]}[{p}]"] if parts else [f"[{p}]"]
        else:
            parts.append(str(p))
    return ".".join(parts)


def _format_errors(source: str, err: ValidationError, overrides: list[str] | None = None) -> str:
    set_keys = [item.partition("=")[0].strip() for item in overrides or []]
    msgs = []
    for e in err.errors():
        loc = _format_loc(tuple(e["loc"]))
        msg = e["msg"].removeprefix("Value error, ")
        # Cross-field checks name their key as "key: message"; fold it into the path.
        key, sep, rest = msg.partition(": ")
        if sep and re.fullmatch(r"[A-Za-z_][\w.\[\]]*", key):
            loc = f"{loc}.{key}" if loc and not key.startswith(loc + ".") else key
            msg = rest
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"] == "missing":
            msg = "required key is missing"
        # A key that came from --set is named as such, not blamed on the file.
        if any(loc == k or loc.startswith(k + ".") or loc.startswith(k + "[") for k in set_keys):
            loc = f"--set {loc}"
        msgs.append(f"{loc}: {msg}" if loc else msg)
    return f"{source}: " + "; ".join(msgs)


MAX_DEPTH = 100  # nesting levels of a YAML file; an experiment has 4


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last)
    and nesting deeper than ``MAX_DEPTH`` (PyYAML recurses per level: 10,000 levels end in a
    RecursionError), each a ``yaml.MarkedYAMLError`` with the line."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise yaml.composer.ComposerError(
                    None, None, f"nested more than {MAX_DEPTH} levels deep", mark
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        first: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # "<<: *base" may be overridden
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                seen = first.setdefault(key, key_node)
            except TypeError:  # an unhashable key: PyYAML's own error follows
                continue
            if seen is not key_node:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"duplicate key {key!r} (first given at line {seen.start_mark.line + 1})",
                    key_node.start_mark,
                )
        return super().construct_mapping(node, deep=deep)


def _load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)  # a SafeLoader: no arbitrary objects


def _yaml_problem(e: yaml.YAMLError) -> str:
    """``malformed YAML at line 3, column 1: duplicate key 'name' ...``: one line."""
    if isinstance(e, yaml.reader.ReaderError):  # a character YAML does not allow: binary data
        code = ord(e.character) if isinstance(e.character, str) else e.character
        return f"not a YAML text file: character #x{code:04x} at position {e.position} is not allowed"
    where = getattr(e, "problem_mark", None)
    pos = f" at line {where.line + 1}, column {where.column + 1}" if where else ""
    problem = getattr(e, "problem", None) or e.__class__.__name__
    return f"malformed YAML{pos}: {problem}"


def parse_override(item: str) -> tuple[list[str], Any]:
    """``"risk.episodes=2000"`` -> (["risk", "episodes"], 2000); the value is YAML."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {item}: expected KEY=VALUE, e.g. risk.episodes=2000")
    try:
        parsed = _load_yaml(value) if value.strip() else None
    except (yaml.composer.ComposerError, yaml.constructor.ConstructorError) as e:  # depth, duplicates
        raise ConfigError(f"--set {key.strip()}: {_yaml_problem(e)}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {item}: value is not valid YAML ({e.__class__.__name__})") from None
    return key.strip().split("."), parsed


def set_path(raw: dict[str, Any], path: list[str], value: Any, item: Callable[[], str]) -> None:
    """``raw[path[0]]...[path[-1]] = value``, missing or null sections made mappings;
    ConfigError naming the --set ``item()`` where a section is not a mapping."""
    node = raw
    for key in path[:-1]:
        child = node.get(key)
        if child is None:
            child = node[key] = {}
        elif not isinstance(child, dict):
            raise ConfigError(f"--set {item()}: {key} is not a mapping")
        node = child
    node[path[-1]] = value


def apply_overrides(raw: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    out = copy.deepcopy(raw)
    for item in overrides:
        path, value = parse_override(item)
        set_path(out, path, value, lambda item=item: item)
    return out


def load_raw(path: Path, what: str = "experiment") -> dict[str, Any]:
    """The YAML mapping of an experiment (or sweep / suite: ``what``) file; ConfigError if not."""
    if not path.exists():
        raise ConfigError(f"{path}: no such {what} file")
    if path.is_dir():
        raise ConfigError(
            f"{path}: is a directory, expected a{'n' if what[0] in 'aeiou' else ''} {what} YAML file"
        )
    try:
        raw = _load_yaml(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: {_yaml_problem(e)}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"{path}: not a YAML text file: byte 0x{e.object[e.start]:02x} at position {e.start} is not UTF-8"
        ) from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e})") from None
    if raw is None:
        raise ConfigError(
            f"{path}: is empty; expected a{'n' if what[0] in 'aeiou' else ''} {what} file (a YAML mapping)"
        )
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of keys (name, env, rewards, train, risk)")
    return raw


def validate(raw: dict[str, Any], source: str, overrides: list[str] | None = None) -> Experiment:
    """Validate a raw mapping; ``overrides`` (the --set items applied to it) only name errors."""
    try:
        return Experiment.model_validate(raw).resolved()
    except ValidationError as err:
        raise ConfigError(_format_errors(source, err, overrides)) from None


def load_model(path: Path | str, model: type[BaseModel], what: str) -> BaseModel:
    """Read and validate another YAML file of riskrl's (a sweep or a benchmark suite) against
    ``model``, with the experiment files' one-line messages (file, dotted key, problem)."""
    path = Path(path)
    raw = load_raw(path, what)
    try:
        return model.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(_format_errors(str(path), err)) from None


def load_experiment(path: Path | str, overrides: list[str] | None = None) -> Experiment:
    """Read, override (``--set``) and validate an experiment file."""
    path = Path(path)
    raw = apply_overrides(resolve_files(load_raw(path), path.parent), overrides or [])
    return validate(raw, str(path), overrides)


def resolve_files(raw: dict[str, Any], base: Path) -> dict[str, Any]:
    """The files an experiment names (a finite world's ``env.model``) made absolute, relative to
    ``base`` (the experiment file's folder), so that config.yaml records where they are."""
    env = raw.get("env")
    if isinstance(env, dict) and env.get("type") == "finite" and isinstance(env.get("model"), str):
        model = Path(env["model"]).expanduser()
        if not model.is_absolute():
            raw = {**raw, "env": {**env, "model": str((base / model).resolve())}}
    return raw


class _Dumper(yaml.SafeDumper):
    """Block style, with multi-line strings (grid layouts) as literal ``|`` blocks."""


def _str_representer(dumper: yaml.SafeDumper, value: str) -> yaml.Node:
    style = "|" if "\n" in value else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


_Dumper.add_representer(str, _str_representer)


def dump_yaml(exp: Experiment) -> str:
    """The resolved config as YAML that reads like the experiment files (and loads back equal)."""
    return yaml.dump(exp.to_dict(), Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100)
