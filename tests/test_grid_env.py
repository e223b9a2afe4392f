"""The grid model: eq. (3) slips, clamping at the map edge, terminal kinds."""

import numpy as np

from riskrl.base.config import validate
from riskrl.envs.grid import (
    ACTIONS,
    CELL_GOAL,
    CELL_SAFE,
    CELL_UNSAFE,
    build_grid,
    grid_step,
    transition_matrix,
)
from tests import naive
from tests.conftest import grid_raw


def _cell(shape, r, c):
    return r * shape.n_cols + c


def test_paper_grid_kinds(paper_grid):
    model, shape = build_grid(paper_grid.env)
    assert (shape.n_rows, shape.n_cols) == (8, 8)
    assert model.start == _cell(shape, 1, 2)
    assert model.kind[_cell(shape, 6, 2)] == CELL_GOAL
    assert (model.kind == CELL_UNSAFE).sum() == 28 + 8  # the 8x8 border and the 4x2 obstacle
    assert model.kind[_cell(shape, 2, 2)] == CELL_UNSAFE and model.kind[_cell(shape, 1, 1)] == CELL_SAFE


def test_slips_follow_eq3(paper_grid):
    model, shape = build_grid(paper_grid.env)
    s = _cell(shape, 3, 5)
    P = transition_matrix(model)
    expected = {
        "N": {(2, 5): 0.9, (2, 4): 0.05, (2, 6): 0.05},
        "W": {(3, 4): 0.9, (2, 4): 0.05, (4, 4): 0.05},
        "S": {(4, 5): 0.9, (4, 4): 0.05, (4, 6): 0.05},
        "E": {(3, 6): 0.9, (2, 6): 0.05, (4, 6): 0.05},
    }
    for a, name in enumerate(ACTIONS):
        want = np.zeros(64)
        for (r, c), p in expected[name].items():
            want[_cell(shape, r, c)] = p
        np.testing.assert_allclose(P[s, a], want)
    np.testing.assert_allclose(P.sum(axis=2), 1.0)


def test_moves_off_the_map_are_clamped():
    exp = validate(grid_raw(layout="S.\n.G"), "x")
    model, shape = build_grid(exp.env)
    P = transition_matrix(model)
    # N from the top-left corner: intended and NW stay put, NE clamps to (0, 1).
    np.testing.assert_allclose(P[0, 0], [0.95, 0.05, 0.0, 0.0])
    # W from (0, 0): intended stays, NW stays, SW clamps to (1, 0).
    np.testing.assert_allclose(P[0, 1], [0.95, 0.0, 0.05, 0.0])


def test_grid_step_inverts_the_cdf(paper_grid):
    model, shape = build_grid(paper_grid.env)
    s, a = _cell(shape, 3, 5), 3  # E
    assert grid_step(model.next_state, model.cdf, s, a, 0.0) == _cell(shape, 3, 6)
    assert grid_step(model.next_state, model.cdf, s, a, 0.8999) == _cell(shape, 3, 6)
    assert grid_step(model.next_state, model.cdf, s, a, 0.9) == _cell(shape, 2, 6)
    assert grid_step(model.next_state, model.cdf, s, a, 0.9499) == _cell(shape, 2, 6)
    assert grid_step(model.next_state, model.cdf, s, a, 0.95) == _cell(shape, 4, 6)
    assert grid_step(model.next_state, model.cdf, s, a, 0.999999) == _cell(shape, 4, 6)


def _random_env(gen: np.random.Generator, n_rows: int, n_cols: int, start_in_layout: bool):
    """A random valid grid env: # with probability 0.3, one or more goals, the start anywhere
    safe (border cells included), as S in the layout or as env.start; a random success_prob."""
    cells = np.where(gen.random((n_rows, n_cols)) < 0.3, "#", ".")
    free = gen.permutation(n_rows * n_cols)
    goals = free[: gen.integers(1, max(2, len(free) // 3))]
    cells.flat[goals] = "G"
    start = int(free[-1]) if len(free) > len(goals) else None
    raw = {"layout": None, "success_prob": float(gen.choice([0.0, 1.0, 0.9, gen.random()]))}
    if start is not None:
        if start_in_layout:
            cells.flat[start] = "S"
        else:
            cells.flat[start] = "."
            raw["start"] = [start // n_cols, start % n_cols]
    raw["layout"] = "\n".join("".join(row) for row in cells)
    return raw, start


def _identical(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_build_grid_is_bit_identical_to_the_cell_by_cell_builder():
    """The vectorised builder against tests/naive.py's loop (the builder it replaced) on 300
    random layouts (seed 17): 1-row, 1-column, 1x2 and up to 12x15 maps, starts on the border
    and inside, in the layout or as env.start, several goals, success_prob 0, 1 and random.
    Every model array is compared byte for byte, with its dtype and shape."""
    gen = np.random.default_rng(17)
    sizes = [(1, 2), (2, 1), (1, 7), (9, 1), (2, 2), (8, 8)]
    sizes += [(int(gen.integers(1, 13)), int(gen.integers(1, 16))) for _ in range(60)]
    checked, border = 0, 0
    for n_rows, n_cols in sizes:
        if n_rows * n_cols < 2:
            continue
        for start_in_layout in (True, False, True, False, True):
            raw_env, start = _random_env(gen, n_rows, n_cols, start_in_layout)
            if start is None:
                continue
            raw = grid_raw()
            raw["env"].update(raw_env)
            env = validate(raw, "x").env
            model, shape = build_grid(env)
            want, want_shape = naive.build_grid(env)
            assert shape == want_shape
            for name in ("next_state", "cdf", "prob", "kind"):
                assert _identical(getattr(model, name), getattr(want, name)), (name, env.layout)
            assert model.start == want.start == start and type(model.start) is int
            r, c = divmod(start, n_cols)
            border += r in (0, n_rows - 1) or c in (0, n_cols - 1)
            checked += 1
    assert checked >= 250 and border >= 100  # the edge cases were drawn


def test_build_grid_of_a_paper_config_is_bit_identical(paper_grid):
    model, shape = build_grid(paper_grid.env)
    want, want_shape = naive.build_grid(paper_grid.env)
    assert shape == want_shape and model.start == want.start
    for name in ("next_state", "cdf", "prob", "kind"):
        assert _identical(getattr(model, name), getattr(want, name)), name
