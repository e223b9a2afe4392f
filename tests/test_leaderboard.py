"""report.leaderboard: penalised scores from benchmark rows, the ranking, and refusal of unpaired
seeds. (The statistics themselves are checked in tests/test_paired.py.)"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskrl.base import paired
from riskrl.report.leaderboard import leaderboard_markdown, score_tables, write_leaderboard


def _rows(method, world, delta, regrets, feasible, seeds=None, j_star=10.0):
    seeds = range(len(regrets)) if seeds is None else seeds
    return [
        {
            "world": world,
            "delta": delta,
            "method": method,
            "seed": s,
            "regret": r,
            "feasible": f,
            "j_star": j_star,
        }
        for s, r, f in zip(seeds, regrets, feasible, strict=True)
    ]


def test_scores_are_relative_regret_capped_and_a_violation_scores_the_cap():
    """Cell w: J* = -20 (scale 20); cell v: J* = 0.4 (scale raised to MIN_SCALE = 1)."""
    frame = pd.DataFrame(
        _rows("a", "w", 0.1, [5.0, -3.0, np.inf], [True, False, True], j_star=-20.0)
        + _rows("b", "w", 0.1, [30.0, 2.0, -1.0], [True, True, True], j_star=-20.0)
        + _rows("a", "v", 0.2, [0.1, 0.2, 0.3], [True, True, False], j_star=0.4)
        + _rows("b", "v", 0.2, [0.0, 0.0, 0.0], [True, True, True], j_star=0.4)
    )
    scores, feas, tasks = score_tables(frame)
    assert tasks == [("w", 0.1), ("v", 0.2)]
    # w: 5/20; a violation (-3, infeasible) and a never-finishing run score 1; b: 30/20 capped at 1,
    # 2/20, and -1/20 (a feasible run beating the reference keeps its negative score); v: / 1
    np.testing.assert_array_equal(scores["a"], [[0.25, 1.0, 1.0], [0.1, 0.2, 1.0]])
    np.testing.assert_array_equal(scores["b"], [[1.0, 0.1, -0.05], [0.0, 0.0, 0.0]])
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
