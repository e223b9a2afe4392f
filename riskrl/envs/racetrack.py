"""The racetrack as a finite model (Barto, Bradtke & Singh 1995; Sutton & Barto 2018, exercise 5.12).

Track: ASCII text, one row per line: ``#`` wall, ``.`` track, ``S`` start, ``F`` finish. Rows grow
downward; a cell outside the text's rectangle is off the map.

Rule. A state is a track cell (``.`` or ``S``) with a velocity (v_row, v_col), each component in
[-max_speed, max_speed]. Action a = (ar + 1) * 3 + (ac + 1) adds the acceleration (ar, ac) in
{-1, 0, 1}^2 to the velocity, clipped per component to [-max_speed, max_speed]; with probability
``slip`` the acceleration is ignored this step (velocity unchanged). From (r, c) with the new
velocity (vr, vc) the car moves in m = max(|vr|, |vc|) unit sub-steps: sub-step k = 1..m visits
(r + floor(k vr / m + 1/2), c + floor(k vc / m + 1/2)). The first visited cell that is a wall or
off the map ends the episode in CRASH (unsafe), the first finish cell in FINISH (goal); otherwise
the car stands on (r + vr, c + vc) with velocity (vr, vc). Velocity 0 stays in place. Episodes
start at velocity 0 on an ``S`` cell drawn uniformly. Unlike Sutton & Barto's version, a crash is
the failure of the chance constraint, not a return to the start line.

State order: safe state = cell * V + vel, ``cell`` over the track cells in row-major order,
V = (2 max_speed + 1)^2, vel = (v_row + max_speed) * (2 max_speed + 1) + (v_col + max_speed);
then CRASH (index n_safe) and FINISH (n_safe + 1). K = 2 successors per (s, a): 0 the accelerated
move (probability 1 - slip), 1 the slipped move (probability ``slip``, kept when it is 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from riskrl.envs.finite import CELL_GOAL, CELL_UNSAFE, FiniteModel, finite_model

N_ACTIONS = 9
N_SUCCESSORS = 2
# Action a's acceleration as "<ar><ac>", each signed: row first (+1 = down), then column (+1 = right).
ACTION_NAMES = tuple(f"{ar:+d}{ac:+d}" for ar in (-1, 0, 1) for ac in (-1, 0, 1))
_CHARS = "#.SF"
# Codes of a cell met on a sub-step: drive on, crash, finish.
_ON, _WALL, _FINISH = 0, 1, 2


def accelerations() -> np.ndarray:
    """(9, 2) int64: the acceleration (ar, ac) of each action, a = (ar + 1) * 3 + (ac + 1)."""
    steps = np.arange(-1, 2, dtype=np.int64)
    return np.stack(np.meshgrid(steps, steps, indexing="ij"), axis=-1).reshape(N_ACTIONS, 2)


class Track(NamedTuple):
    """A parsed track: ``chars`` (n_rows, n_cols) array of one-character strings."""

    chars: np.ndarray
    n_rows: int
    n_cols: int


def parse_track(text: str) -> Track:
    """The track of ASCII ``text`` (one row per line; empty lines at the end are dropped).

    ValueError (one line) for no rows, rows of different lengths, a character other than
    ``# . S F``, no ``S`` or no ``F``.
    """
    lines = text.splitlines()
    while lines and not lines[-1]:
        lines.pop()
    if not lines or not lines[0]:
        raise ValueError("track: empty (no rows, or an empty first row)")
    n_cols = len(lines[0])
    for i, line in enumerate(lines):
        if len(line) != n_cols:
            raise ValueError(f"track row {i}: {len(line)} characters, row 0 has {n_cols}")
        for j, ch in enumerate(line):
            if ch not in _CHARS:
                raise ValueError(f"track row {i}, col {j}: unknown character {ch!r} (use # . S F)")
    chars = np.array([list(line) for line in lines])
    for ch, what in (("S", "start"), ("F", "finish")):
        if not (chars == ch).any():
            raise ValueError(f"track: no {what} cell {ch!r}")
    return Track(chars, len(lines), n_cols)


def read_track(path: str | Path) -> Track:
    """``parse_track`` of a track file; its errors name the file."""
    try:
        return parse_track(Path(path).read_text(encoding="ascii"))
    except (ValueError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: {err}") from None


@dataclass(frozen=True)
class RacetrackStates:
    """What each state index means (order in the module docstring).

    row, col, v_row, v_col: (n_safe,) int64 per safe state; ``cell_index`` (n_rows, n_cols)
    int64, a track cell's index in row-major order, -1 elsewhere; ``crash`` = n_safe and
    ``finish`` = n_safe + 1 the two terminal states.
    """

    track: Track
    max_speed: int
    row: np.ndarray
    col: np.ndarray
    v_row: np.ndarray
    v_col: np.ndarray
    cell_index: np.ndarray
    crash: int
    finish: int

    @property
    def n_states(self) -> int:
        return self.finish + 1

    def encode(self, r: int, c: int, vr: int, vc: int) -> int:
        """The state index of (r, c, vr, vc); -1 if that is not a state."""
        ms = self.max_speed
        if not (0 <= r < self.track.n_rows and 0 <= c < self.track.n_cols) or max(abs(vr), abs(vc)) > ms:
            return -1
        cell = int(self.cell_index[r, c])
        w = 2 * ms + 1
        return -1 if cell < 0 else cell * w * w + (vr + ms) * w + (vc + ms)

    def state_names(self) -> list[str]:
        """A name per state, e.g. "r3c5v+1-2" (row 3, column 5, velocity (+1, -2)); then
        "crash", "finish". No commas (CSV-safe)."""
        rows = zip(*(a.tolist() for a in (self.row, self.col, self.v_row, self.v_col)), strict=True)
        return [f"r{r}c{c}v{vr:+d}{vc:+d}" for r, c, vr, vc in rows] + ["crash", "finish"]


def _as_track(track: str | Track) -> Track:
    return track if isinstance(track, Track) else parse_track(track)


def _n_states(track: Track, max_speed: int) -> int:
    n_cells = int(np.isin(track.chars, (".", "S")).sum())
    return n_cells * (2 * max_speed + 1) ** 2 + 2


def racetrack_model_bytes(track: str | Track, max_speed: int) -> int:
    """Bytes of the model's arrays, without building it: next_state, cdf and prob (8 bytes per
    (S, A, K) entry each) and kind (8 per state)."""
    n_states = _n_states(_as_track(track), max_speed)
    return n_states * N_ACTIONS * N_SUCCESSORS * 8 * 3 + n_states * 8


def build_racetrack(track: str | Track, max_speed: int, slip: float) -> tuple[FiniteModel, RacetrackStates]:
    """The racetrack's ``FiniteModel`` (rule and state order in the module docstring) and its states.

    ``track``: track text or a parsed ``Track``; ``max_speed`` >= 1 (integer), ``slip`` in [0, 1].
    Vectorised over states: ~0.3 s for 56k states (experiments/tracks/large.txt, max_speed 4).
    """
    track = _as_track(track)
    if isinstance(max_speed, bool) or not isinstance(max_speed, int | np.integer) or max_speed < 1:
        raise ValueError(f"max_speed: must be an integer >= 1, got {max_speed!r}")
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip: must be a probability in [0, 1], got {slip!r}")
    ms, w = int(max_speed), 2 * int(max_speed) + 1
    cell_r, cell_c = np.nonzero(np.isin(track.chars, (".", "S")))  # row-major order
    n_cells, n_vel = cell_r.size, w * w
    cell_index = np.full((track.n_rows, track.n_cols), -1, dtype=np.int64)
    cell_index[cell_r, cell_c] = np.arange(n_cells)
    speeds = np.arange(-ms, ms + 1, dtype=np.int64)
    n_safe = n_cells * n_vel
    states = RacetrackStates(
        track, ms,
        np.repeat(cell_r.astype(np.int64), n_vel), np.repeat(cell_c.astype(np.int64), n_vel),
        np.tile(np.repeat(speeds, w), n_cells), np.tile(speeds, w * n_cells),
        cell_index, n_safe, n_safe + 1,
    )  # fmt: skip

    acc = accelerations()
    next_state = np.empty((n_safe + 2, N_ACTIONS, N_SUCCESSORS), dtype=np.int64)
    r, c, vr, vc = states.row[:, None], states.col[:, None], states.v_row[:, None], states.v_col[:, None]
    new_vr, new_vc = np.clip(vr + acc[:, 0], -ms, ms), np.clip(vc + acc[:, 1], -ms, ms)  # (n_safe, 9)
    next_state[:n_safe, :, 0] = _move(states, r, c, new_vr, new_vc)
    next_state[:n_safe, :, 1] = _move(states, r, c, vr, vc)  # the slip: velocity unchanged, any action
    next_state[n_safe:] = np.array([n_safe, n_safe + 1])[:, None, None]  # terminal self-loops
    prob = np.empty(next_state.shape)
    prob[:n_safe] = (1.0 - slip, slip)
    prob[n_safe:] = (1.0, 0.0)
    kind = np.zeros(n_safe + 2, dtype=np.int64)
    kind[states.crash], kind[states.finish] = CELL_UNSAFE, CELL_GOAL
    start = np.zeros(n_safe + 2)
    start_cells = cell_index[track.chars == "S"]
    start[start_cells * n_vel + ms * w + ms] = 1.0 / start_cells.size  # velocity (0, 0)
    return finite_model(next_state, prob, kind, start), states


def _move(states: RacetrackStates, r, c, vr, vc) -> np.ndarray:
    """Successor state of moving from (r, c) with velocity (vr, vc), arrays broadcast to one shape.

    floor(k v / m + 1/2) is computed in integers as (2 k v + m) // (2 m) (exact; equal to the float
    formula, whose value is never within rounding error of an integer unless it is one).
    """
    track, ms = states.track, states.max_speed
    code = np.full(track.chars.shape, _ON, dtype=np.int8)
    code[track.chars == "#"], code[track.chars == "F"] = _WALL, _FINISH
    r, c, vr, vc = np.broadcast_arrays(r, c, vr, vc)
    m = np.maximum(np.abs(vr), np.abs(vc))
    twice_m = 2 * np.maximum(m, 1)
    out = np.full(m.shape, -1, dtype=np.int64)
    for k in range(1, ms + 1):
        rk = r + (2 * k * vr + m) // twice_m
        ck = c + (2 * k * vc + m) // twice_m
        inside = (rk >= 0) & (rk < track.n_rows) & (ck >= 0) & (ck < track.n_cols)
        met = np.where(inside, code[rk.clip(0, track.n_rows - 1), ck.clip(0, track.n_cols - 1)], _WALL)
        live = (out < 0) & (k <= m)  # still driving, and sub-step k exists
        out[live & (met == _WALL)] = states.crash
        out[live & (met == _FINISH)] = states.finish
    on = out < 0  # every sub-step on track: the end cell (r + vr, c + vc) is a track cell
    w = 2 * ms + 1
    cell = states.cell_index[(r + vr)[on], (c + vc)[on]]
    out[on] = cell * w * w + (vr[on] + ms) * w + (vc[on] + ms)
    return out


__all__ = [
    "ACTION_NAMES",
    "N_ACTIONS",
    "N_SUCCESSORS",
    "RacetrackStates",
    "Track",
    "accelerations",
    "build_racetrack",
    "parse_track",
    "racetrack_model_bytes",
    "read_track",
]
