"""Any finite MDP given as arrays (``env.type: finite``): a ``TabularWorld`` on a model file.

The model is an ``.npz`` (``env.model``), a PRISM explicit export (``env.model: x.tra``, read by
``envs.prism``) or inline lists (``env.arrays``) with the arrays of
``envs.finite``: ``next_state``, ``prob``, ``kind``, ``start`` and optional ``state_names`` /
``action_names``. Everything tabular applies (Q-learning, TD(0), Monte Carlo, the exact
solvers, online multipliers, evaluate); figures that need a map are skipped. States are named
by index (``state``), with their names (``state_name``) where the model gives them.
"""

from __future__ import annotations

import functools
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from riskrl.base.errors import BadInput
from riskrl.envs.finite import FiniteModel, finite_model
from riskrl.envs.prism import read_prism
from riskrl.worlds.tabular import TabularWorld

REQUIRED = ("next_state", "prob", "kind", "start")
OPTIONAL = ("state_names", "action_names")


def read_model_file(path: Path) -> dict[str, np.ndarray]:
    """The arrays of a model ``.npz``; BadInput naming the file and what is wrong."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            if not hasattr(npz, "files"):
                raise BadInput(f"{path}: a .npy array, not an .npz archive of the model's arrays")
            arrays = {k: npz[k] for k in npz.files}
    except BadInput:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise BadInput(f"{path}: not a readable .npz archive ({type(e).__name__}: {e})") from None
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise BadInput(
            f"{path}: missing array(s) {', '.join(missing)} (has {', '.join(sorted(arrays)) or 'none'})"
        )
    per_state = [k for k in ("step_cost", "goal_reward") if k in arrays]
    if per_state:
        raise BadInput(
            f"{path}: array(s) {', '.join(per_state)}: per-state rewards are not supported yet; the "
            "experiment's rewards section (step_cost, goal_reward) applies to every state"
        )
    extra = sorted(set(arrays) - set(REQUIRED) - set(OPTIONAL))
    if extra:
        raise BadInput(
            f"{path}: unknown array(s) {', '.join(extra)}; expected {', '.join(REQUIRED + OPTIONAL)}"
        )
    return arrays


def _inline(arrays: dict[str, Any]) -> dict[str, np.ndarray]:
    out = {}
    for k, v in arrays.items():
        try:
            arr = np.asarray(v)
        except ValueError as e:  # ragged nested lists
            raise BadInput(f"env.arrays.{k}: not a rectangular array ({e})") from None
        if arr.dtype == object:
            raise BadInput(f"env.arrays.{k}: not a rectangular array of numbers")
        out[k] = arr
    return out


def _names(arrays: dict[str, np.ndarray], key: str, n: int, where: str) -> tuple[str, ...] | None:
    if key not in arrays:
        return None
    names = tuple(str(x) for x in np.asarray(arrays[key]).ravel())
    if len(names) != n:
        raise BadInput(f"{where}{key}: {len(names)} names for {n} {key.split('_')[0]}s")
    if len(set(names)) != n:
        raise BadInput(f"{where}{key}: names must be distinct")
    if key == "action_names" and any("," in a or not a.strip() for a in names):
        raise BadInput(f"{where}{key}: names must be non-empty and hold no commas")
    return names


class FiniteWorld(TabularWorld):
    name = "finite"

    @functools.cached_property
    def _arrays(self) -> tuple[dict[str, np.ndarray], str]:
        env = self.exp.env
        if env.model is not None and Path(env.model).suffix == ".tra":
            tra = Path(env.model)
            try:
                return read_prism(tra, tra.with_suffix(".lab"), env.unsafe_label, env.goal_label), f"{tra}: "
            except ValueError as e:
                raise BadInput(str(e)) from None
        if env.model is not None:
            return read_model_file(Path(env.model)), f"{env.model}: "
        return _inline(env.arrays), "env.arrays."

    def build_model(self) -> FiniteModel:
        arrays, where = self._arrays
        try:
            return finite_model(arrays["next_state"], arrays["prob"], arrays["kind"], arrays["start"])
        except ValueError as e:
            raise BadInput(f"{where}{e}") from None

    @functools.cached_property
    def action_names(self) -> tuple[str, ...]:  # type: ignore[override]
        arrays, where = self._arrays
        n = int(self.model.next_state.shape[1])
        return _names(arrays, "action_names", n, where) or tuple(str(a) for a in range(n))

    @functools.cached_property
    def state_names(self) -> tuple[str, ...] | None:
        arrays, where = self._arrays
        return _names(arrays, "state_names", self.n_states, where)

    def state_columns(self, states: np.ndarray) -> dict[str, np.ndarray]:
        cols = {"state": np.asarray(states)}
        if self.state_names is not None:
            cols["state_name"] = np.asarray(self.state_names, dtype=object)[
                np.asarray(states, dtype=np.int64)
            ]
        return cols

    def model_bytes(self) -> int:
        """The model file's size: about the arrays' (next_state, prob, cdf: 3 x 8 bytes an entry)."""
        env = self.exp.env
        if env.model is None:
            return 0
        try:
            return int(Path(env.model).stat().st_size) * 3 // 2
        except OSError:
            return 0
