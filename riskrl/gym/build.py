"""An experiment for an env: from an experiment file, a config mapping or keyword arguments.

All three end in the same validated ``riskrl.base.config.Experiment`` (one-line ``ConfigError``
naming the key on bad input), from which ``riskrl.worlds.world_of`` makes the world whose model
arrays the env steps. Keyword arguments override the file or mapping:

* env keys: the fields of ``env`` in an experiment file (grid: ``layout``, ``success_prob``,
  ``start``; continuous: ``box``, ``obstacles``, ``goals``, ``start``, ``step``, ``noise_std``,
  ``collision``);
* ``step_cost`` (lambda) and ``goal_reward`` (R^G).

A config mapping is a whole experiment file's mapping or only its ``env`` part; the keys an env
does not use (``train``, ``rewards.eta``) get defaults.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from riskrl.base.config import Experiment, load_raw, resolve_files, validate
from riskrl.base.config_envs import ContinuousEnv, FiniteEnv, GridEnv, RacetrackEnv
from riskrl.worlds import WORLDS

ENV_MODELS = {"grid": GridEnv, "continuous": ContinuousEnv, "finite": FiniteEnv, "racetrack": RacetrackEnv}
ENV_FIELDS = {kind: sorted(set(model.model_fields) - {"type"}) for kind, model in ENV_MODELS.items()}
REWARD_FIELDS = ("step_cost", "goal_reward")
# The keywords of every env's constructor beside the env and reward keys (the vector envs take
# num_envs and no render_mode): an unknown keyword's TypeError lists them all.
ENV_KEYWORDS = ("experiment", "config", "eta", "max_steps", "render_mode")
VECTOR_KEYWORDS = ("num_envs", "experiment", "config", "eta", "max_steps", "max_episode_steps")


def experiment_from(
    kind: str,
    experiment: str | Path | Experiment | None = None,
    config: dict[str, Any] | None = None,
    *,
    keywords: tuple[str, ...] = ENV_KEYWORDS,
    **kwargs: Any,
) -> Experiment:
    """The validated experiment of a ``kind`` ("grid" / "continuous") env.

    experiment: an experiment YAML file (or an ``Experiment``); config: a mapping (see the module
    docstring); kwargs: env and reward keys that override them; keywords: the constructor's own
    keywords, named with the others in the TypeError for an unknown keyword (as for any
    constructor). ``ConfigError`` for an invalid value.
    """
    if experiment is not None and config is not None:
        raise TypeError("give experiment= (a file) or config= (a mapping), not both")
    unknown = sorted(set(kwargs) - set(ENV_FIELDS[kind]) - set(REWARD_FIELDS))
    if unknown:
        raise TypeError(
            f"unexpected keyword argument(s) {', '.join(unknown)} for a {kind} env; valid keywords: "
            f"{', '.join(keywords)}; env keys: {', '.join(ENV_FIELDS[kind])}; rewards: "
            f"{', '.join(REWARD_FIELDS)}"
        )
    source = "keyword arguments"
    if isinstance(experiment, Experiment):
        raw = experiment.to_dict()
        source = f"experiment {experiment.name}"
    elif experiment is not None:
        raw = resolve_files(load_raw(Path(experiment)), Path(experiment).parent)
        source = str(experiment)
    elif config is not None:
        raw = copy.deepcopy(dict(config))
        if "env" not in raw:  # only the env part
            raw = {"env": raw}
        source = "config"
    else:
        raw = {}
    env = dict(raw.get("env") or {})
    env.setdefault("type", kind)
    env.update({k: v for k, v in kwargs.items() if k in ENV_FIELDS[kind]})
    raw["env"] = env
    raw.pop("constraint", None)  # eta learned online is a training matter: the env takes its eta=
    rewards = dict(raw.get("rewards") or {})
    rewards.setdefault("eta", [0.0])  # required by the schema; the env takes its own eta
    rewards.update({k: v for k, v in kwargs.items() if k in REWARD_FIELDS})
    raw["rewards"] = rewards
    raw.setdefault("name", "gym")
    world = WORLDS.get(env["type"], WORLDS[kind])
    raw.setdefault("train", {"algorithm": world.learner})
    exp = validate(raw, source)
    if not isinstance(exp.env, ENV_MODELS[kind]):
        raise TypeError(f"{source}: not a {kind} experiment; use the env of its world")
    return exp
