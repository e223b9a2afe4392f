"""A table of named columns (numpy arrays) written as CSV without pandas.

``riskrl certify`` writes ``episodes.csv`` with this: importing pandas costs ~0.25 s of its
start-up (issue 20's target is a warm certify under 2 s). The bytes are those of
``pandas.DataFrame(columns).to_csv(path, index=False)`` (``tests/test_io_columns.py`` checks
it on every dtype riskrl writes): floats in their shortest round-trip form, NaN as an empty
field, booleans as ``True`` / ``False``, strings quoted only when they must be.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def _cells(col: np.ndarray) -> list:
    """One column as the values csv.writer formats as pandas does (floats: repr, NaN: '')."""
    col = np.asarray(col)
    if col.dtype.kind == "f":  # float64: Python's repr; float32: its own shortest form (numpy's str)
        values = col.tolist() if col.dtype == np.float64 else [str(v) for v in col]
        return ["" if nan else v for v, nan in zip(values, np.isnan(col).tolist(), strict=True)]
    return col.tolist()


def write_columns(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write ``columns`` (equal lengths) to ``path`` as CSV, a header line then one row each."""
    cells = [_cells(c) for c in columns.values()]
    if len({len(c) for c in cells}) > 1:
        raise ValueError(f"{path}: columns of unequal lengths")
    with open(path, "w", newline="") as f:
        out = csv.writer(f, lineterminator="\n")
        out.writerow(list(columns))
        out.writerows(zip(*cells, strict=True))


__all__ = ["write_columns"]
