"""Issue 17, case 8 (run directories): a corrupt, truncated or foreign file of a run is one line
naming it, exit 2, found before any computation, with the run left as it was. The commands run
in this process (Typer's runner, the CLI's own error handling): what they read is the point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.faults.helpers import SLOW_RISK, inproc, one_error_line, snapshot, temps, train_here


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run = train_here(tmp_path_factory.mktemp("corrupt") / "run")
    assert inproc("estimate-risk", run, "--method", "exact,td", "--set", "risk.episodes=2000").returncode == 0
    return run


def _copy(trained, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(trained, run)
    return run


def _truncate(p):
    p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])


def _npz_as_npy(p):
    np.save(p.with_suffix(".tmp.npy"), np.zeros((4, 3)))
    p.with_suffix(".tmp.npy").replace(p)


def _wrong_shape(p):
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = arrays["q"][:, :5]
    np.savez(p, **arrays)


def _strings(p):
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = arrays["q"].astype(str)
    np.savez(p, **arrays)


CASES = {
    "q.npz empty": ("q.npz", lambda p: p.write_bytes(b"")),
    "q.npz truncated": ("q.npz", _truncate),
    "q.npz an .npy": ("q.npz", _npz_as_npy),
    "q.npz wrong shape": ("q.npz", _wrong_shape),
    "q.npz strings": ("q.npz", _strings),
    "manifest invalid": ("manifest.json", lambda p: p.write_text("{not json")),
    "manifest []": ("manifest.json", lambda p: p.write_text("[]")),
    "manifest {}": ("manifest.json", lambda p: p.write_text("{}")),
    "manifest binary": ("manifest.json", lambda p: p.write_bytes(bytes(range(256)))),
    "risk_summary binary": ("risk_summary.csv", lambda p: p.write_bytes(bytes(range(256)) * 8)),
    "risk_summary empty": ("risk_summary.csv", lambda p: p.write_bytes(b"")),
    "risk_summary foreign": ("risk_summary.csv", lambda p: p.write_text("a,b\n1,2\n")),
}


@pytest.mark.parametrize("case", CASES)
def test_estimate_risk_refuses_a_corrupt_run_before_computing(trained, tmp_path, case):
    run = _copy(trained, tmp_path)
    name, spoil = CASES[case]
    spoil(run / name)
    before = snapshot(run)
    res = inproc("estimate-risk", run, "--method", "mc", *SLOW_RISK)  # minutes if it computed
    line = one_error_line(res)
    assert name in line, line
    assert "risk:" not in res.stderr  # no estimation began
    assert snapshot(run) == before and temps(tmp_path) == []


@pytest.mark.parametrize(
    "name, content",
    [("train.csv", b""), ("train.csv", bytes(range(256)) * 8), ("risk.csv", b""),
     ("risk.csv", b"\x00\x01\x02garbage\xff\xfe"), ("risk_summary.csv", bytes(range(256)))],
)  # fmt: skip
def test_report_names_the_corrupt_table(trained, tmp_path, name, content):
    run = _copy(trained, tmp_path)
    (run / name).write_bytes(content)
    before = snapshot(run)
    line = one_error_line(inproc("report", run))
    assert name in line, line
    assert snapshot(run) == before and temps(tmp_path) == []


def test_a_truncated_train_csv_is_not_called_another_configuration(trained, tmp_path):
    run = _copy(trained, tmp_path)
    text = (run / "train.csv").read_text()
    (run / "train.csv").write_text(text[: len(text) // 2].rsplit("\n", 1)[0][:-7] + "\n")
    line = one_error_line(inproc("report", run))
    assert "train.csv" in line and "truncated" in line and "another configuration" not in line


def test_the_manifest_of_a_good_run_still_reads(trained):
    """The checks accept what riskrl writes (the other half of every test above)."""
    data = json.loads((trained / "manifest.json").read_text())
    assert {"master_seed", "seeds", "phases"} <= set(data)
    assert inproc("report", trained).returncode == 0
