"""io.write_columns writes the bytes pandas' to_csv(index=False) writes (it replaces pandas in
certify's start-up path)."""

import numpy as np
import pandas as pd
import pytest

from riskrl.io.columns import write_columns


def _columns(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    floats = rng.standard_normal(n) * 10.0 ** rng.integers(-20, 20, n)
    floats[::7] = np.nan
    special = np.array([0.0, -0.0, np.inf, -np.inf, 1e16, 1e-5, 1e-4, 0.1, 1 / 3, 123456789.0, 5e-324])
    floats[: len(special)] = special
    return {
        "batch": np.arange(n, dtype=np.int64),
        "count": rng.integers(-(2**40), 2**40, n),
        "small": rng.integers(0, 100, n).astype(np.int32),
        "x": floats,
        "x32": rng.standard_normal(n).astype(np.float32),
        "flag": rng.random(n) < 0.5,
        "outcome": rng.choice(np.array(["goal", "fail", "a,b", 'say "hi"', "", "multi\nline"]), n),
    }


@pytest.mark.parametrize("seed", range(3))
def test_bytes_equal_pandas(tmp_path, seed):
    cols = _columns(np.random.default_rng(seed), 500)
    write_columns(tmp_path / "ours.csv", cols)
    pd.DataFrame(cols).to_csv(tmp_path / "pandas.csv", index=False)
    assert (tmp_path / "ours.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()


def test_empty_and_unequal(tmp_path):
    cols = {"a": np.zeros(0, dtype=np.int64), "b": np.zeros(0)}
    write_columns(tmp_path / "ours.csv", cols)
    pd.DataFrame(cols).to_csv(tmp_path / "pandas.csv", index=False)
    assert (tmp_path / "ours.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()
    with pytest.raises(ValueError, match="unequal"):
        write_columns(tmp_path / "bad.csv", {"a": np.zeros(2), "b": np.zeros(3)})
