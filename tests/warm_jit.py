"""Compile the Numba kernels once before the test workers start (``make test``).

Every kernel is ``cache=True``: the test workers then load the compiled code instead of each
compiling the same kernels at once (three workers compiling in parallel cost ~1.5 CPU-minutes of
a fresh clone's test run). Tiny runs of the commands the tests use most; nothing is kept."""

from __future__ import annotations

import tempfile
from pathlib import Path

from riskrl.pipelines.solve import solve
from riskrl.pipelines.train import run

ROOT = Path(__file__).resolve().parents[1]
TINY = ["train.seeds=2", "train.episodes=400", "train.log_every=100", "risk.episodes=200",
        "risk.mc_episodes=200", "risk.log_every=100"]  # fmt: skip


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in (("quick-grid", []), ("quick-continuous", []),
                            ("paper-grid-dual", ["constraint.update_every=200"])):  # fmt: skip
            run(ROOT / "experiments" / f"{name}.yaml", Path(tmp) / name, [*TINY, *extra])
        solve(ROOT / "experiments" / "quick-grid.yaml", [0.4], None, Path(tmp) / "solve", None, [], False)


if __name__ == "__main__":
    main()
