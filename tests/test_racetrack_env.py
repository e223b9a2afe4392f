"""The racetrack model: the sub-step rule against a literal enumeration, clipping, walls passed
through, finish before wall, off-map crashes, the start distribution, bad track text."""

import math
import time
from pathlib import Path

import numpy as np
import pytest

from riskrl.envs.finite import CELL_GOAL, CELL_SAFE, CELL_UNSAFE, finite_model
from riskrl.envs.racetrack import (
    ACTION_NAMES,
    accelerations,
    build_racetrack,
    parse_track,
    racetrack_model_bytes,
    read_track,
)

TRACKS = Path(__file__).resolve().parent.parent / "experiments" / "tracks"


def _text(name):
    return (TRACKS / f"{name}.txt").read_text()


# --- The rule, written out literally (one state and action at a time) -------------------------


def naive_states(rows, max_speed):
    """The documented order: track cells row-major, then v_row, then v_col; crash, finish."""
    order = []
    for r, line in enumerate(rows):
        for c, ch in enumerate(line):
            if ch in ".S":
                for vr in range(-max_speed, max_speed + 1):
                    for vc in range(-max_speed, max_speed + 1):
                        order.append((r, c, vr, vc))
    index = {state: i for i, state in enumerate(order)}
    return order, index, len(order), len(order) + 1


def naive_move(rows, r, c, vr, vc):
    """Where moving from (r, c) with velocity (vr, vc) ends: "crash", "finish" or (r, c, vr, vc)."""
    m = max(abs(vr), abs(vc))
    for k in range(1, m + 1):
        rk = r + math.floor(k * vr / m + 0.5)
        ck = c + math.floor(k * vc / m + 0.5)
        if not (0 <= rk < len(rows) and 0 <= ck < len(rows[0])) or rows[rk][ck] == "#":
            return "crash"
        if rows[rk][ck] == "F":
            return "finish"
    return (r + vr, c + vc, vr, vc)


def naive_successors(rows, max_speed, slip, state, ar, ac):
    """[(successor, prob)] of the accelerated move and the slipped (velocity unchanged) one."""
    r, c, vr, vc = state
    new_vr = min(max(vr + ar, -max_speed), max_speed)
    new_vc = min(max(vc + ac, -max_speed), max_speed)
    return [(naive_move(rows, r, c, new_vr, new_vc), 1.0 - slip), (naive_move(rows, r, c, vr, vc), slip)]


def _check_against_naive(text, max_speed, slip, sample=None, seed=0):
    rows = text.splitlines()
    model, states = build_racetrack(text, max_speed, slip)
    order, index, crash, finish = naive_states(rows, max_speed)
    assert (states.crash, states.finish, states.n_states) == (crash, finish, finish + 1)
    np.testing.assert_array_equal(np.stack([states.row, states.col, states.v_row, states.v_col], 1), order)
    where = {"crash": crash, "finish": finish}
    picks = range(len(order))
    if sample is not None:
        picks = np.random.default_rng(seed).choice(len(order), size=sample, replace=False)
    for s in picks:
        for a, (ar, ac) in enumerate((ar, ac) for ar in (-1, 0, 1) for ac in (-1, 0, 1)):
            for k, (succ, p) in enumerate(naive_successors(rows, max_speed, slip, order[s], ar, ac)):
                want = where[succ] if isinstance(succ, str) else index[succ]
                assert model.next_state[s, a, k] == want, (order[s], ACTION_NAMES[a], k, succ)
                assert model.prob[s, a, k] == p
    return model, states


def test_tiny_track_matches_the_literal_rule_everywhere():
    model, states = _check_against_naive(_text("tiny"), max_speed=2, slip=0.1)
    assert states.n_states == 22 * 25 + 2
    # The tiny track does reach both terminals (the comparison is not vacuous).
    assert (model.next_state[: states.crash] == states.crash).any()
    assert (model.next_state[: states.crash] == states.finish).any()


@pytest.mark.parametrize("name", ["sutton-barto-1", "sutton-barto-2"])
def test_classic_tracks_match_the_literal_rule_on_a_sample(name):
    _check_against_naive(_text(name), max_speed=4, slip=0.1, sample=3000, seed=1)


def test_tiny_track_full_enumeration_at_speed_4_without_slip():
    model, _ = _check_against_naive(_text("tiny"), max_speed=4, slip=0.0)
    np.testing.assert_array_equal(model.prob[:-2, :, 1], 0.0)


# --- Single rules, on hand-drawn tracks -----------------------------------------------------

OPEN = "\n".join(["S......F"] * 7)  # 7 x 8, no walls inside; finish column on the right


def _succ(text, max_speed, state, accel, branch=0, slip=0.1):
    model, states = build_racetrack(text, max_speed, slip)
    a = ACTION_NAMES.index(f"{accel[0]:+d}{accel[1]:+d}")
    return int(model.next_state[states.encode(*state), a, branch]), states


def test_actions_and_names():
    acc = accelerations()
    assert acc.shape == (9, 2)
    for a, (ar, ac) in enumerate(acc.tolist()):
        assert a == (ar + 1) * 3 + (ac + 1)
        assert ACTION_NAMES[a] == f"{ar:+d}{ac:+d}"
    assert len(set(ACTION_NAMES)) == 9 and not any("," in n for n in ACTION_NAMES)


def test_velocity_is_clipped_per_component():
    # v = (-2, 0) at max_speed 2, accelerate up-right: row velocity stays -2, column becomes +1.
    succ, states = _succ(OPEN, 2, (5, 1, -2, 0), (-1, 1))
    assert succ == states.encode(3, 2, -2, 1)
    succ, states = _succ(OPEN, 2, (3, 3, 2, -2), (1, -1))
    assert succ == states.encode(5, 1, 2, -2)


def test_velocity_zero_stays_in_place():
    succ, states = _succ(OPEN, 2, (3, 3, 0, 0), (0, 0))
    assert succ == states.encode(3, 3, 0, 0)
    # The slip keeps velocity 0 whatever the action.
    for accel in ((1, 1), (-1, 0)):
        assert _succ(OPEN, 2, (3, 3, 0, 0), accel, branch=1)[0] == states.encode(3, 3, 0, 0)


def test_the_slip_ignores_the_acceleration():
    succ, states = _succ(OPEN, 2, (3, 2, 1, 1), (1, -1), branch=1)
    assert succ == states.encode(4, 3, 1, 1)
    assert _succ(OPEN, 2, (3, 2, 1, 1), (1, -1), branch=0)[0] == states.encode(5, 2, 2, 0)


def test_passing_through_a_wall_is_a_crash_even_if_the_move_ends_on_track():
    text = "S.#..F"
    succ, states = _succ(text, 3, (0, 1, 0, 0), (0, 1))  # speed 1: (0, 2) is the wall
    assert succ == states.crash
    succ, states = _succ(text, 3, (0, 0, 0, 2), (0, 1))  # speed 3 ends on (0, 3), a track cell
    assert states.encode(0, 3, 0, 3) >= 0 and succ == states.crash
    # Diagonal: (+1, +2) visits (r + floor(1/2 + 1/2), c + 1) = (r + 1, c + 1) first; a wall
    # there crashes the car even though the end cell (r + 1, c + 2) is track.
    succ, states = _succ("S...F\n.#..F", 2, (0, 0, 0, 1), (1, 1))
    assert succ == states.crash
    clear = "S...F\n....F"
    succ, states = _succ(clear, 2, (0, 0, 0, 1), (1, 1))
    assert succ == states.encode(1, 2, 1, 2)


def test_halves_round_up():
    # (-1, +2): sub-step 1 visits (r + floor(-1/2 + 1/2), c + 1) = (r, c + 1), not (r - 1, c + 1).
    text = "....F\n.#..F\nS...F"
    succ, states = _succ(text, 2, (2, 0, 0, 1), (-1, 1))
    assert succ == states.encode(1, 2, -1, 2)
    succ, states = _succ("....F\n....F\nS#..F", 2, (2, 0, 0, 1), (-1, 1))
    assert succ == states.crash


def test_first_finish_cell_wins_over_a_later_wall():
    text = "S.F#"
    succ, states = _succ(text, 3, (0, 0, 0, 2), (0, 1))  # visits (0,1) track, (0,2) F, (0,3) wall
    assert succ == states.finish
    text = "S#F."
    succ, states = _succ(text, 3, (0, 0, 0, 2), (0, 1))  # the wall comes first
    assert succ == states.crash


def test_off_the_map_is_a_crash():
    succ, states = _succ(OPEN, 2, (3, 0, 0, 0), (0, -1))
    assert succ == states.crash
    succ, states = _succ(OPEN, 2, (0, 3, 0, 0), (-1, 0))
    assert succ == states.crash
    succ, states = _succ(OPEN, 2, (6, 3, 1, 0), (0, 0))  # bottom row, moving down
    assert succ == states.crash
    # Finish on the right edge: moving through it is a goal, not off the map.
    succ, states = _succ("S.F", 2, (0, 1, 0, 2), (0, 0))
    assert succ == states.finish


# --- Whole model --------------------------------------------------------------------------


def test_start_distribution_is_uniform_over_s_at_velocity_zero():
    text = _text("sutton-barto-2")
    model, states = build_racetrack(text, 3, 0.1)
    starts = np.argwhere(parse_track(text).chars == "S")
    want = sorted(states.encode(int(r), int(c), 0, 0) for r, c in starts)
    assert len(want) == 24
    np.testing.assert_array_equal(np.sort(model.start_states), want)
    np.testing.assert_allclose(model.start_prob, 1.0 / len(want))
    assert model.start_cdf[-1] == 1.0


@pytest.mark.parametrize("name", ["tiny", "sutton-barto-1", "sutton-barto-2"])
@pytest.mark.parametrize("max_speed", [1, 2, 4])
def test_state_count_kinds_terminal_rows_and_bytes(name, max_speed):
    text = _text(name)
    n_cells = sum(text.count(ch) for ch in ".S")
    model, states = build_racetrack(text, max_speed, 0.25)
    n_states = n_cells * (2 * max_speed + 1) ** 2 + 2
    assert states.n_states == model.kind.size == n_states
    assert model.next_state.shape == (n_states, 9, 2)
    assert (model.kind[:-2] == CELL_SAFE).all()
    assert (model.kind[states.crash], model.kind[states.finish]) == (CELL_UNSAFE, CELL_GOAL)
    for t in (states.crash, states.finish):
        np.testing.assert_array_equal(model.next_state[t], t)
        np.testing.assert_array_equal(model.prob[t], np.broadcast_to([1.0, 0.0], (9, 2)))
    np.testing.assert_array_equal(model.prob[:-2], np.broadcast_to([0.75, 0.25], (n_states - 2, 9, 2)))
    used = sum(a.nbytes for a in (model.next_state, model.cdf, model.prob, model.kind))
    assert racetrack_model_bytes(text, max_speed) == used
    # finite_model accepts the arrays again (its checks of indices, sums, kinds and starts).
    again = finite_model(model.next_state, model.prob, model.kind, np.bincount(
        model.start_states, weights=model.start_prob, minlength=n_states))  # fmt: skip
    np.testing.assert_array_equal(again.cdf, model.cdf)


def test_state_names_and_encode():
    model, states = build_racetrack(_text("tiny"), 2, 0.1)
    names = states.state_names()
    assert len(names) == states.n_states == len(set(names))
    assert names[-2:] == ["crash", "finish"] and not any("," in n for n in names)
    s = states.encode(4, 1, 1, -2)
    assert names[s] == "r4c1v+1-2"
    assert (states.row[s], states.col[s], states.v_row[s], states.v_col[s]) == (4, 1, 1, -2)
    assert states.encode(0, 0, 0, 0) == -1  # a wall
    assert states.encode(0, 7, 0, 0) == -1  # a finish cell is not a state
    assert states.encode(4, 1, 3, 0) == -1  # too fast
    assert states.encode(-1, 3, 0, 0) == -1 and states.encode(0, 8, 0, 0) == -1  # off the map
    for s in range(states.crash):
        assert states.encode(*(int(x[s]) for x in (states.row, states.col, states.v_row, states.v_col))) == s


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty"),
        ("S.F\nS.", "row 1: 2 characters, row 0 has 3"),
        ("S.F\nSxF", "row 1, col 1: unknown character 'x'"),
        ("S.F \n", "row 0, col 3: unknown character ' '"),
        ("...F\n#..F", "no start cell"),
        ("S..\n#..", "no finish cell"),
    ],
)
def test_bad_track_text(text, message):
    with pytest.raises(ValueError, match=message) as err:
        parse_track(text)
    assert "\n" not in str(err.value)


def test_bad_parameters_and_file_errors(tmp_path):
    for max_speed in (0, 2.0, True):
        with pytest.raises(ValueError, match="max_speed"):
            build_racetrack("S.F", max_speed, 0.1)
    for slip in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="slip"):
            build_racetrack("S.F", 1, slip)
    bad = tmp_path / "bad.txt"
    bad.write_text("S.F\nS.\n")
    with pytest.raises(ValueError, match=r"bad\.txt: track row 1"):
        read_track(bad)
    np.testing.assert_array_equal(read_track(TRACKS / "tiny.txt").chars, parse_track(_text("tiny")).chars)


def test_track_files_are_pure_track_text():
    for path in sorted(TRACKS.glob("*.txt")):
        track = read_track(path)
        assert track.n_rows >= 1 and (track.chars == "F").any(), path


def test_large_track_has_over_50k_states():
    t0 = time.perf_counter()
    model, states = build_racetrack(read_track(TRACKS / "large.txt"), 4, 0.1)
    elapsed = time.perf_counter() - t0
    assert states.n_states == 696 * 81 + 2 >= 50_000
    assert model.start_states.size == 7
    # Not a timing assertion: measured ~0.3 s; far slower would mean the build lost its vectorisation.
    print(f"large track: {states.n_states} states in {elapsed:.2f} s")
