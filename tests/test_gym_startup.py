"""``import riskrl.gym`` stays light: no pandas, no SciPy beyond what numba loads itself.

numba's own start-up imports the bare ``scipy`` package (its version check, ~10 ms), so the
test allows exactly the SciPy modules that ``import numba`` alone loads; pandas (~0.4 s) and
``scipy.optimize`` / ``scipy.sparse`` / ``scipy.special`` (~0.5 s) must not come with the envs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("gymnasium")

HEAVY = ("pandas", "scipy")


def _loaded(code: str) -> set[str]:
    """The modules of HEAVY's packages in sys.modules after running ``code`` in a fresh process."""
    listing = f"sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})"
    probe = f"{code}\nimport json, sys\nprint(json.dumps({listing}))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, env=dict(os.environ)
    )
    return set(json.loads(out.stdout.splitlines()[-1]))


def test_import_riskrl_gym_loads_neither_pandas_nor_scipy():
    numba_own = _loaded("import numba")
    loaded = _loaded("import riskrl.gym")
    assert not {m for m in loaded if m.split(".")[0] == "pandas"}, sorted(loaded)
    assert loaded <= numba_own, sorted(loaded - numba_own)
    assert "scipy.optimize" not in loaded and "scipy.sparse" not in loaded


def test_making_and_stepping_an_env_still_loads_no_pandas():
    """The envs never need a table: a made paper grid steps without pandas or scipy.sparse."""
    loaded = _loaded(
        "import gymnasium, riskrl.gym\n"
        "env = gymnasium.make('riskrl/PaperGrid-v0')\n"
        "env.reset(seed=0)\n"
        "env.step(1)"
    )
    assert not {m for m in loaded if m.split(".")[0] == "pandas"}, sorted(loaded)
    assert "scipy.sparse" not in loaded and "scipy.optimize" not in loaded
