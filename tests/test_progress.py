"""Progress display: plain lines when not a terminal, nothing with --quiet or in library use,
and the same results with it on."""

from __future__ import annotations

import io

import numpy as np

from riskrl.base import progress
from riskrl.base.config import load_experiment
from riskrl.worlds import world_of
from riskrl.worlds.training import train
from tests.conftest import PAPER_GRID


def test_lines_when_not_a_terminal_and_the_same_results(monkeypatch):
    world = world_of(load_experiment(PAPER_GRID, ["train.episodes=20000", "train.seeds=3"]))
    quiet = train(world)
    out = io.StringIO()
    monkeypatch.setattr(progress, "LINE_EVERY", 0.0)  # a line at every chunk
    monkeypatch.setattr(progress, "TARGET", 1e-4)  # many small chunks
    progress.configure(True, out)
    try:
        shown = train(world)
    finally:
        progress.configure(False)
    lines = out.getvalue().splitlines()
    assert len(lines) >= 2 and all(line.startswith("riskrl: train: ") for line in lines)
    assert "/20,000 episodes (" in lines[0] and "x 6 runs" in lines[0] and "ETA" in lines[0]
    np.testing.assert_array_equal(shown.params, quiet.params)
    for a, b in zip(shown.log, quiet.log, strict=True):
        np.testing.assert_array_equal(a, b)


def test_off_by_default_and_with_quiet(tmp_path, write_yaml, monkeypatch, capsys):
    from typer.testing import CliRunner

    from riskrl.cli import app
    from tests.conftest import grid_raw

    assert progress.ticker("x", 1) is None  # library use: off
    monkeypatch.setattr(progress, "LINE_EVERY", 0.0)
    monkeypatch.setattr(progress, "TARGET", 1e-5)
    exp = write_yaml(grid_raw(episodes=4000))
    res = CliRunner().invoke(app, ["--quiet", "train", str(exp), "--out", str(tmp_path / "a")])
    assert res.exit_code == 0 and "episodes (" not in res.output
    res = CliRunner().invoke(app, ["train", str(exp), "--out", str(tmp_path / "b")])
    progress.configure(False)
    assert res.exit_code == 0 and "/4,000 episodes (" in res.output  # on by default in the CLI
