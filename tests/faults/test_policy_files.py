"""Policy files of ``riskrl evaluate`` that are corrupt or mistyped (issue 17, items 8 and 9):
an .npz named .npy, text, complex or object arrays, fractional or missing cells of a CSV (a
truncated file), float actions: each one line naming the file and what is wrong, exit 2."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from riskrl.base.config import validate
from riskrl.base.errors import BadInput
from riskrl.worlds import world_of
from riskrl.worlds.foreign import Selection
from tests.conftest import grid_raw
from tests.faults.inputs_helpers import assert_one_line_error, riskrl, snapshot
from tests.test_evaluate import CONT

# The corridor "#####\n#S.G#\n#####": 3 x 5 cells, the safe ones (1, 1) and (1, 2).
GOOD_CSV = "row,col,action\n1,1,E\n1,2,E\n"


@pytest.fixture(scope="module")
def grid():
    return world_of(validate(grid_raw(), "corridor"))


@pytest.fixture(scope="module")
def cont():
    return world_of(validate(CONT, "cont"))


def test_corrupt_policy_files_end_in_one_line_and_write_nothing(tmp_path):
    """Real processes: the .npz named .npy (was an internal AttributeError), a truncated CSV
    (was "cell (-9223372036854775808, ...)" or a silently truncated cell)."""
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(grid_raw(), sort_keys=False))
    np.savez(tmp_path / "archive.npz", policy=np.full(15, 3))
    (tmp_path / "archive.npz").rename(tmp_path / "policy.npy")
    (tmp_path / "cut.csv").write_text(GOOD_CSV[:-4])  # "...\n1,1,E\n1,"
    before = snapshot(tmp_path)
    res = riskrl("evaluate", "exp.yaml", "policy.npy", "--out", "out", cwd=tmp_path)
    assert_one_line_error(res, "policy policy.npy: is an .npz archive (arrays policy), not a .npy array")
    res = riskrl("evaluate", "exp.yaml", "cut.csv", "--out", "out", cwd=tmp_path)
    assert_one_line_error(res, "policy cut.csv: line 3 has no col value (is the file truncated?)")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("row,col,action\n1,1.5,E\n1,2,E\n", "line 2: col 1.5 is not an integer"),  # was: truncated to 1
        ("row,col,action\n1,1,E\n1.9,2,E\n", "line 3: row 1.9 is not an integer"),
        ("row,col,action\n1,1,E\n1,2\n", "line 3 has no action value (is the file truncated?)"),
        ("row,col,action\n1,1,E\n\n1,", "line 4 has no col value"),  # blank lines keep the count
        ("row,col,action\n1,1,1.0\n1,2,2.5\n", "line 3: action 2.5 is not one of 0..3 (N, W, S, E)"),
        ("row,col,action\n1,1,E\n1,two,E\n", "line 3: col 'two' is not a number"),
        ("row,col,action\n1,1,E\ninf,2,E\n", "line 3: row inf is not a finite number"),
        ("row,col,p_N,p_W,p_S,p_E\n1,1,1,0,0,0\n1,2,0.5,0.5,0,\n", "line 3 has no p_E value"),
        ("row,col,p_N,p_W,p_S,p_E\n1,1,1,0,0,0\n1,2,1,0,0,x\n", "line 3: p_E 'x' is not a number"),
        ("eta,seed,row,col,action\n1,0,1,1,E\n1,0.5,1,2,E\n", "line 3: seed 0.5 is not an integer"),
        ("eta,seed,row,col,action\nx,0,1,1,E\n", "line 2: eta 'x' is not a number"),
        ("eta,seed,row,col,action\n1,,1,1,E\n", "line 2 has no seed value"),
    ],
)
def test_bad_grid_csv_cells_name_their_line(grid, tmp_path, content, message):
    (tmp_path / "p.csv").write_text(content)
    with pytest.raises(BadInput) as err:
        grid.foreign.read_policy(str(tmp_path / "p.csv"), Selection())
    text = str(err.value)
    assert text.startswith(f"policy {tmp_path / 'p.csv'}: ") and message in text, text
    assert "np.float64" not in text and "np.str_" not in text


@pytest.mark.parametrize(
    ("array", "message"),
    [
        (np.full((15, 4), "0.25"), "dtype <U4; expected real numbers"),  # was: read as 0.25
        (np.full((15, 4), 0.25 + 0j), "dtype complex128; expected real numbers"),  # was: imag dropped
        (np.full(15, 3 + 0j), "dtype complex128; expected real numbers"),
        (np.full(15, b"E"), "dtype |S1; expected real numbers"),
    ],
)
def test_npy_policies_must_be_real_numbers(grid, tmp_path, array, message):
    np.save(tmp_path / "p.npy", array)
    with pytest.raises(BadInput, match="^policy .*p.npy: " + message.replace("|", r"\|")):
        grid.foreign.read_policy(str(tmp_path / "p.npy"), Selection())


def test_whole_float_actions_are_actions(grid, tmp_path):
    """pandas reads a column with one ``2.0`` as floats: whole ones are actions, as in a .npy."""
    (tmp_path / "p.csv").write_text("row,col,action\n1,1,3\n1,2,2.0\n")
    assert grid.foreign.read_policy(str(tmp_path / "p.csv"), Selection()).data[[6, 7]].tolist() == [3, 2]


def test_npy_probabilities_name_the_state(grid, tmp_path):
    probs = np.tile([1.0, 0, 0, 0], (15, 1))
    probs[7] = [0.5, 0.6, 0, 0]  # state 7 = cell (1, 2)
    np.save(tmp_path / "p.npy", probs)
    with pytest.raises(BadInput, match=r"action probabilities of state 7 sum to 1.1, not 1$"):
        grid.foreign.read_policy(str(tmp_path / "p.npy"), Selection())


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("x,y,action\n0.25,0.25,N\n0.75,0.25,N\n0.25,0.75,N\n0.75,", "line 5 has no y value"),
        ("x,y,action\n0.25,0.25,N\n0.75,0.25,N\n0.25,0.75,N\n0.75,0.75,", "line 5 has no action value"),
        ("x,y,action\n0.25,0.25,N\n0.75,nan,N\n", "line 3 has no y value"),
        ("x,y,action\n0.25,0.25,0\n0.75,0.25,1\n0.25,0.75,2\n0.75,0.75,1.5\n", "line 5: action 1.5 is"),
    ],
)
def test_bad_lattice_cells_name_their_line(cont, tmp_path, content, message):
    (tmp_path / "lat.csv").write_text(content)
    with pytest.raises(BadInput) as err:
        cont.foreign.read_policy(str(tmp_path / "lat.csv"), Selection())
    assert message in str(err.value) and "np.float64" not in str(err.value), err.value
