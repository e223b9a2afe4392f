"""Foreign code contained (issue 17, item 6): a user policy ``module:function`` of ``riskrl
evaluate`` that exits, interrupts itself, raises, or returns something that is not actions ends
in one line naming the policy, exit 2, nothing written; a real Ctrl-C is still an interrupt.

The process-level cases (``sys.exit`` would end riskrl itself) run real processes; the rest of
the matrix calls the same reader in-process."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from riskrl.base.config import validate
from riskrl.base.errors import BadInput
from riskrl.worlds import world_of
from riskrl.worlds.continuous_eval import actions_of, policy_actions
from riskrl.worlds.foreign import Selection, call_foreign
from tests.faults.inputs_helpers import assert_one_line_error, riskrl, riskrl_env, snapshot
from tests.test_evaluate import CONT

HOSTILE = """
import os, sys, time
import numpy as np

def exits0(states):
    sys.exit(0)

def exits3(states):
    sys.exit(3)

def exits_text(states):
    sys.exit("bye")

def interrupts(states):
    raise KeyboardInterrupt

class Stop(BaseException):
    pass

def raises_base(states):
    raise Stop("not an Exception")

class Unprintable(Exception):
    def __str__(self):
        raise RuntimeError("no")

def raises_unprintable(states):
    raise Unprintable()

def sb3(states):  # Stable-Baselines3: return model.predict(states)
    return np.zeros(len(states), dtype=np.int64), None

def nan(states):
    return np.full(len(states), np.nan)

def fraction(states):
    return np.full(len(states), 1.5)

def words(states):
    return np.array(["up"] * len(states))

def ragged(states):
    return [[0], [1, 2]] * len(states)

class BadArray:
    def __array__(self, *args, **kwargs):
        raise RuntimeError("boom")

def bad_array(states):
    return BadArray()

def two_actions(states):  # a tuple of actions is fine: one per state
    return tuple(int(i % 4) for i in range(len(states)))

def later(states):  # fine on the first calls (the start point, the digest's probe), then exits
    if len(states) == 500:  # during Monte Carlo: its first step, 500 live episodes
        sys.exit(0)
    return np.zeros(len(states), dtype=np.int64)

def slow(states):  # for the Ctrl-C test: says it is running, then takes its time
    open(os.environ["RISKRL_TEST_MARK"], "w").close()
    time.sleep(60)
    return np.zeros(len(states), dtype=np.int64)
"""


@pytest.fixture
def hostile(tmp_path, monkeypatch):
    """A directory with the experiment and the policy module, as the current directory."""
    (tmp_path / "hostile.py").write_text(HOSTILE)
    (tmp_path / "exits_on_import.py").write_text("import sys\nsys.exit(0)\n")
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(CONT, sort_keys=False))
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize(
    ("policy", "fragments"),
    [
        ("hostile:exits0", ["policy hostile:exits0: raised SystemExit(0)"]),  # was: exit 0, silent
        ("hostile:exits3", ["policy hostile:exits3: raised SystemExit(3)"]),  # was: exit 3 (infeasible)
        ("hostile:interrupts", ["policy hostile:interrupts: raised KeyboardInterrupt", "not a Ctrl-C"]),
        ("hostile:sb3", ["policy hostile:sb3: returned a tuple", "model.predict(states)[0]"]),
        ("hostile:later", ["policy hostile:later: raised SystemExit(0)", "called with 500 states"]),
        ("exits_on_import:f", ["policy exits_on_import:f: importing exits_on_import failed: SystemExit(0)"]),
    ],
)
def test_a_hostile_policy_is_one_line_naming_it(hostile, policy, fragments):
    (hostile / "small.yaml").write_text(
        yaml.safe_dump({**CONT, "risk": {**CONT["risk"], "mc_episodes": 500}}, sort_keys=False)
    )
    before = snapshot(hostile)
    res = riskrl("evaluate", "small.yaml", policy, "--method", "mc", "--out", "out", cwd=hostile)
    assert_one_line_error(res, *fragments)
    assert snapshot(hostile) == before and not (hostile / "out").exists()


def test_a_real_ctrl_c_during_the_policy_is_still_an_interrupt(hostile):
    """SIGINT while the policy runs: exit 130 and the interrupt's line, not a policy error.

    A guard, passing before the change too: containing the policy's own KeyboardInterrupt must
    not swallow a real one (``foreign.call_foreign`` watches the signals during the call)."""
    mark = hostile / "running"
    env = riskrl_env() | {"RISKRL_TEST_MARK": str(mark)}
    cmd = [sys.executable, "-m", "riskrl", "--quiet", "evaluate", "exp.yaml", "hostile:slow", "--out", "out"]
    proc = subprocess.Popen(cmd, cwd=hostile, env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not mark.exists():
            assert proc.poll() is None and time.monotonic() < deadline, "the policy never ran"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["riskrl: error: interrupted; nothing was left half-written"]
    assert not (hostile / "out").exists()


@pytest.fixture(scope="module")
def world():
    return world_of(validate(CONT, "cont"))


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("exits0", "raised SystemExit(0)"),
        ("exits_text", "raised SystemExit('bye')"),
        ("interrupts", "raised KeyboardInterrupt (not a Ctrl-C: none arrived)"),
        ("raises_base", "raised Stop: not an Exception"),
        ("raises_unprintable", "raised Unprintable: (its message cannot be printed)"),
        ("sb3", "returned a tuple (actions, NoneType), as Stable-Baselines3's model.predict does"),
        ("nan", "returned action nan for state 0; expected integers 0..3"),
        ("fraction", "returned action 1.5 for state 0"),
        ("words", "action 'up' is not one of N, W, S, E"),
        ("ragged", "returned a list that is not an array of 1 actions (ValueError"),
        ("bad_array", "returned a BadArray that is not an array of 1 actions (RuntimeError: boom)"),
    ],
)
def test_every_bad_callable_is_a_bad_input_naming_it(hostile, world, name, message):
    with pytest.raises(BadInput) as err:
        world.foreign.read_policy(f"hostile.py:{name}", Selection())
    text = str(err.value)
    assert text.startswith(f"policy hostile.py:{name}: ") and message in text, text
    assert "\n" not in text


def test_a_tuple_of_actions_is_still_actions(hostile, world):
    """A guard of what was accepted before: refusing the SB3 tuple refuses no tuple of actions."""
    pol = world.foreign.read_policy("hostile.py:two_actions", Selection())
    states = np.zeros((6, 2))
    assert actions_of(pol, states).tolist() == [0, 1, 2, 3, 0, 1]
    # The SB3 refusal needs an array of n actions first: (1, 3) for 2 states is 2 actions.
    assert policy_actions((1, 3), 2, "p").tolist() == [1, 3]
    assert policy_actions(np.array([2.0, 0.0]), 2, "p").tolist() == [2, 0]


def test_riskrls_own_refusals_pass_through_unchanged():
    def refuse():
        raise BadInput("policy p: returned shape (3,)")

    with pytest.raises(BadInput, match=r"^policy p: returned shape \(3,\)$"):
        call_foreign("policy p", refuse, lambda e: f"raised {e}")
