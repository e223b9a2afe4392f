"""The ``env:`` sections of experiment files, one model per world (``env.type``)."""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, SerializerFunctionWrapHandler, field_validator, model_serializer, model_validator

from riskrl.base.config_types import Float, Int, Probability, _Model

GRID_CHARS = {"#", ".", "S", "G"}
RACETRACK_CHARS = {"#", ".", "S", "F"}


class GridEnv(_Model):
    """ASCII grid: ``#`` unsafe, ``.`` free, ``S`` start, ``G`` goal (eq. 3 slip model)."""

    type: Literal["grid"]
    layout: str
    success_prob: Probability = 0.9
    start: tuple[Int, Int] | None = Field(
        default=None, description="(row, col) of the start; alternative to an S in the layout"
    )

    @field_validator("layout")
    @classmethod
    def _check_layout(cls, layout: str) -> str:
        rows = [r.strip() for r in layout.strip("\n").splitlines() if r.strip()]
        if not rows:
            raise ValueError("layout is empty")
        width = len(rows[0])
        for i, row in enumerate(rows):
            if len(row) != width:
                raise ValueError(f"ragged layout: row {i} has {len(row)} columns, row 0 has {width}")
            bad = set(row) - GRID_CHARS
            if bad:
                raise ValueError(f"row {i} has unknown character(s) {sorted(bad)}; use # . S G")
        text = "".join(rows)
        if text.count("S") > 1:
            raise ValueError(f"layout has {text.count('S')} starts S; exactly one is allowed")
        if "G" not in text:
            raise ValueError("layout has no goal G")
        return "\n".join(rows)

    @model_validator(mode="after")
    def _check_start(self) -> GridEnv:
        rows = self.rows
        n_s = "".join(rows).count("S")
        if self.start is None and n_s == 0:
            raise ValueError("layout: has no start S (or give env.start: [row, col])")
        if self.start is not None:
            if n_s:
                raise ValueError("start: give the start either as S in the layout or as env.start, not both")
            r, c = self.start
            if not (0 <= r < len(rows) and 0 <= c < len(rows[0])):
                raise ValueError(f"start: {list(self.start)} is outside the {len(rows)}x{len(rows[0])} map")
            if rows[r][c] == "#":
                raise ValueError(f"start: {list(self.start)} is an unsafe cell")
            if rows[r][c] == "G":
                raise ValueError(f"start: {list(self.start)} is a goal cell")
        return self

    @property
    def rows(self) -> list[str]:
        return self.layout.split("\n")


Rect = tuple[Float, Float, Float, Float]


def _check_rect(rect: Rect, what: str) -> None:
    x0, y0, x1, y1 = rect
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"{what}: {list(rect)} must have x_min < x_max and y_min < y_max")


class CompassActions(_Model):
    """The paper's four actions N, W, S, E: a step of exactly +-beta along one axis."""

    type: Literal["compass"] = "compass"


class HeadingActions(_Model):
    """``count`` evenly spaced headings theta_k = 2 pi k / count (heading 0 = east, counter-
    clockwise); heading k moves (beta1 cos theta_k, beta2 sin theta_k) plus the noise.

    ``speeds`` S > 1: each heading at the S speed factors v_s = s / S (s = 1, ..., S), K * S
    actions, action k * S + (s - 1) moving v_s (beta1 cos theta_k, beta2 sin theta_k): the DP
    reference of a free angle with a speed factor (``ContinuousActions.speed``). S = 1, the
    default, is the plain K headings and is not recorded (config.yaml as before)."""

    type: Literal["headings"]
    count: Annotated[Int, Field(ge=1)]
    speeds: Annotated[Int, Field(ge=1)] = 1

    @model_serializer(mode="wrap")
    def _leave_out_one_speed(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out = handler(self)
        if self.speeds == 1:
            out.pop("speeds", None)  # the default: config.yaml of a heading world unchanged
        return out


class ContinuousActions(_Model):
    """The heading angle theta in [-pi, pi) chosen freely (0 = east, counter-clockwise): the move
    is (beta1 cos theta, beta2 sin theta) plus the noise (``envs.continuous.move_angle``). Learned
    by ``train.algorithm: actor_critic`` only (the tabular-action learners need a finite set).
    ``reference_headings``: K of the DP reference (``riskrl solve``, the benchmark's optimum),
    solved over K evenly spaced headings (docs/continuous-results.md: the DP converges in K,
    P_fail moves by < 0.01 from 32 to 64).

    ``speed: true``: the action is (theta, v), a heading and a speed factor v in [0, 1] scaling
    the step: the move is v (beta1 cos theta, beta2 sin theta) plus the same noise
    (``envs.continuous.move_heading``; a v outside [0, 1] is clipped to it in the dynamics). Its
    DP reference is solved over ``reference_headings`` K x ``reference_speeds`` S actions, the
    speeds 1/S, 2/S, ..., 1 (``HeadingActions.speeds``). ``speed: false`` (the default) records
    neither key, so a config.yaml without a speed factor is as before."""

    type: Literal["continuous"]
    reference_headings: Annotated[Int, Field(ge=4)] = 64
    speed: bool = False
    reference_speeds: Annotated[Int, Field(ge=1)] = 4

    @model_validator(mode="after")
    def _check_speeds(self) -> ContinuousActions:
        if not self.speed and "reference_speeds" in self.model_fields_set:
            raise ValueError("reference_speeds: applies with speed: true only")
        return self

    @model_serializer(mode="wrap")
    def _leave_out_no_speed(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out = handler(self)
        if not self.speed:  # the default: config.yaml of a free angle without speed unchanged
            out.pop("speed", None)
            out.pop("reference_speeds", None)
        return out


ActionSet = Annotated[CompassActions | HeadingActions | ContinuousActions, Field(discriminator="type")]


class ContinuousEnv(_Model):
    """Open safe box, closed rectangular obstacles and goals, Gaussian step noise (eqs. 17, 18).

    ``actions``: the action set (``{type: compass}``, the default, ``{type: headings, count:
    K}`` or ``{type: continuous}``, a free heading angle, with ``speed: true`` also a speed
    factor). A compass config records no
    ``actions`` key, so its config.yaml is as before.
    """

    type: Literal["continuous"]
    box: Rect
    obstacles: list[Rect] = []
    goals: list[Rect]
    start: tuple[Float, Float]
    step: tuple[Annotated[Float, Field(gt=0)], Annotated[Float, Field(gt=0)]] = (0.1, 0.1)
    noise_std: Annotated[Float, Field(ge=0.0)] = 0.0223606797749979
    collision: Literal["endpoint", "segment"] = "endpoint"
    actions: ActionSet = CompassActions()

    @model_serializer(mode="wrap")
    def _leave_out_compass(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out = handler(self)
        if isinstance(self.actions, CompassActions):
            out.pop("actions", None)  # the default: config.yaml of a compass world unchanged
        return out

    @model_validator(mode="after")
    def _check_geometry(self) -> ContinuousEnv:
        _check_rect(self.box, "box")
        bx0, by0, bx1, by1 = self.box
        for i, ob in enumerate(self.obstacles):
            _check_rect(ob, f"obstacles[{i}]")
            if ob[2] < bx0 or ob[0] > bx1 or ob[3] < by0 or ob[1] > by1:
                raise ValueError(f"obstacles[{i}]: {list(ob)} lies outside the box {list(self.box)}")
        if not self.goals:
            raise ValueError("goals: at least one goal rectangle is required")
        for i, g in enumerate(self.goals):
            _check_rect(g, f"goals[{i}]")
            # The box is open: a goal is reachable only if it meets the box interior.
            if not (g[0] < bx1 and g[2] > bx0 and g[1] < by1 and g[3] > by0):
                raise ValueError(f"goals[{i}]: {list(g)} lies outside the box {list(self.box)}: unreachable")
        x, y = self.start
        if not (bx0 < x < bx1 and by0 < y < by1):
            raise ValueError(f"start: {list(self.start)} is not inside the open box {list(self.box)}")
        for i, ob in enumerate(self.obstacles):
            if ob[0] <= x <= ob[2] and ob[1] <= y <= ob[3]:
                raise ValueError(f"start: {list(self.start)} is inside obstacles[{i}] {list(ob)}")
        for i, g in enumerate(self.goals):
            if g[0] <= x <= g[2] and g[1] <= y <= g[3]:
                raise ValueError(f"start: {list(self.start)} is inside goals[{i}]")
        return self


@functools.lru_cache(maxsize=32)
def _digest_of(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_digest(path: Path) -> str:
    """SHA-256 of a file (hex), computed once per file version (path, size, mtime)."""
    st = path.stat()
    return _digest_of(str(path), st.st_size, st.st_mtime_ns)


def _ascii_map(text: str, chars: set[str], hint: str) -> list[str]:
    """The rows of an ASCII map (blank lines and surrounding spaces dropped); ValueError for an
    empty or ragged one or unknown characters."""
    rows = [r.strip() for r in text.strip("\n").splitlines() if r.strip()]
    if not rows:
        raise ValueError("is empty")
    width = len(rows[0])
    for i, row in enumerate(rows):
        if len(row) != width:
            raise ValueError(f"ragged: row {i} has {len(row)} columns, row 0 has {width}")
        bad = set(row) - chars
        if bad:
            raise ValueError(f"row {i} has unknown character(s) {sorted(bad)}; use {hint}")
    return rows


class FiniteEnv(_Model):
    """Any finite MDP given as arrays (``envs.finite``): an ``.npz`` file (``model``, a path
    relative to the experiment file), a PRISM explicit export (``model: x.tra`` with ``x.lab``
    beside it; ``envs.prism``) or, for small models, the arrays inline (``arrays``).

    Arrays: ``next_state`` (S, A, K) int, ``prob`` (S, A, K) (rows sum to 1), ``kind`` (S,)
    (0 safe, 1 unsafe, 2 goal), ``start`` (a state index or an (S,) distribution), optional
    ``state_names`` (S,) and ``action_names`` (A,). ``sha256`` is the model file's digest, filled
    in when the experiment is loaded and checked whenever it is loaded again (a run directory's
    config.yaml keeps the absolute path and the digest: a changed file is refused).
    """

    type: Literal["finite"]
    model: str | None = None
    sha256: str | None = None
    arrays: dict[str, Any] | None = None
    # A PRISM explicit export (model: x.tra, labels in x.lab): the labels of failure and goal.
    unsafe_label: str = "unsafe"
    goal_label: str = "goal"

    @model_validator(mode="before")
    @classmethod
    def _digest(cls, data: Any) -> Any:
        if not (isinstance(data, dict) and isinstance(data.get("model"), str)):
            return data
        path = Path(data["model"])
        if not path.is_file():
            raise ValueError(f"model: {path}: no such file")
        digest = file_digest(path)
        if path.suffix == ".tra":  # its labels are part of the model
            lab = path.with_suffix(".lab")
            if not lab.is_file():
                raise ValueError(f"model: {lab}: no such file (the labels of {path.name})")
            digest = hashlib.sha256((digest + file_digest(lab)).encode()).hexdigest()
        given = data.get("sha256")
        if given is not None and given != digest:
            raise ValueError(
                f"model: {path} has changed since this experiment was recorded (sha256 {digest[:12]}..., "
                f"recorded {str(given)[:12]}...); train anew, or restore the file"
            )
        return {**data, "sha256": digest}

    @model_validator(mode="after")
    def _check_source(self) -> FiniteEnv:
        if (self.model is None) == (self.arrays is None):
            raise ValueError("model: give either model (an .npz file) or arrays (inline lists), not both")
        if self.arrays is not None:
            need = {"next_state", "prob", "kind", "start"}
            missing = sorted(need - set(self.arrays))
            if missing:
                raise ValueError(f"arrays: missing {', '.join(missing)}")
            extra = sorted(set(self.arrays) - need - {"state_names", "action_names"})
            if extra:
                raise ValueError(f"arrays: unknown key(s) {', '.join(extra)}")
            if self.sha256 is not None:
                raise ValueError("sha256: applies to a model file only")
        return self


class RacetrackEnv(_Model):
    """A racetrack (Barto, Bradtke & Singh 1995; Sutton & Barto, exercise 5.12): ``#`` wall,
    ``.`` track, ``S`` start cells, ``F`` finish cells; accelerations in {-1, 0, 1}^2, ignored
    with probability ``slip``; |velocity| <= ``max_speed`` per component (``envs.racetrack``)."""

    type: Literal["racetrack"]
    track: str
    max_speed: Annotated[Int, Field(ge=1, le=20)] = 4
    slip: Probability = 0.1

    @field_validator("track")
    @classmethod
    def _check_track(cls, track: str) -> str:
        rows = _ascii_map(track, RACETRACK_CHARS, "# . S F")
        text = "".join(rows)
        if "S" not in text:
            raise ValueError("has no start cell S")
        if "F" not in text:
            raise ValueError("has no finish cell F")
        return "\n".join(rows)
