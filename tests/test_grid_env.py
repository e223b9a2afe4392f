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
