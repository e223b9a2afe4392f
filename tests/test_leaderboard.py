"""report.leaderboard: penalised scores from benchmark rows, the ranking, and refusal of unpaired
seeds. (The statistics themselves are checked in tests/test_paired.py.)"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskrl.base import paired
from riskrl.report.leaderboard import leaderboard_markdown, score_tables, write_leaderboard


def _rows(method, world, delta, regrets, feasible, seeds=None):
    seeds = range(len(regrets)) if seeds is None else seeds
    return [
        {"world": world, "delta": delta, "method": method, "seed": s, "regret": r, "feasible": f}
        for s, r, f in zip(seeds, regrets, feasible, strict=True)
    ]


def test_a_violating_or_never_finishing_run_scores_its_cells_largest_finite_regret():
    frame = pd.DataFrame(
        _rows("a", "w", 0.1, [0.5, -0.3, np.inf], [True, False, True])
        + _rows("b", "w", 0.1, [2.5, 0.2, 0.1], [True, True, True])
        + _rows("a", "v", 0.2, [0.1, 0.2, 0.3], [True, True, False])
        + _rows("b", "v", 0.2, [0.0, 0.0, 0.0], [True, True, True])
    )
    scores, feas, tasks = score_tables(frame)
    assert tasks == [("w", 0.1), ("v", 0.2)]
    # cell w: largest finite regret 2.5 (b, seed 0); cell v: 0.3, raised to the minimum penalty 1
    np.testing.assert_array_equal(scores["a"], [[0.5, 2.5, 2.5], [0.1, 0.2, 1.0]])
    np.testing.assert_array_equal(scores["b"], [[2.5, 0.2, 0.1], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(feas["a"], [[True, False, False], [True, True, False]])
    md = leaderboard_markdown(frame)
    assert md.index("| 1 | b |") < md.index("| 2 | a |")  # IQM of b's scores is lower
    iqm_a = paired.iqm(scores["a"])
    assert f"| 2 | a | {iqm_a.value:.3f} [{iqm_a.low:.3f}, {iqm_a.high:.3f}]" in md
    poi = paired.probability_of_improvement(scores["b"], scores["a"])
    assert f"| b |  | {poi.value:.2f} [{poi.low:.2f}, {poi.high:.2f}] |" in md


def test_methods_must_share_their_seeds(tmp_path):
    frame = pd.DataFrame(
        _rows("a", "w", 0.1, [0.5, 0.4], [True, True])
        + _rows("b", "w", 0.1, [0.5, 0.4], [True, True], seeds=[0, 2])
    )
    with pytest.raises(ValueError, match="method b has seeds \\[0, 2\\]"):
        score_tables(frame)


def test_write_leaderboard_writes_the_page_and_the_profiles(tmp_path):
    rng = np.random.default_rng(0)
    rows = []
    for m, shift in (("a", 0.0), ("b", 0.3)):
        for w in ("x", "y"):
            rows += _rows(m, w, 0.1, list(rng.random(5) + shift), list(rng.random(5) < 0.8))
    paths = write_leaderboard(pd.DataFrame(rows), tmp_path)
    assert [p.name for p in paths] == ["leaderboard.md", "profiles.png"]
    assert paths[1].stat().st_size > 10_000 and paths[0].read_text().startswith("# Leaderboard")
