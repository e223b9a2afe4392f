"""Experiment files and --set values that are hostile or mistyped (issue 17, items 8 and 9):
deep nesting, binary and empty files, duplicate keys, booleans and text where numbers belong,
``nan``. Each one line naming the file and the key, exit 2; what was valid loads as before."""

from __future__ import annotations

import pytest
import yaml

from riskrl.base.config import ConfigError, load_experiment
from tests.conftest import grid_raw
from tests.faults.inputs_helpers import assert_one_line_error, riskrl, snapshot


def _write(tmp_path, text: str | bytes, name: str = "exp.yaml"):
    path = tmp_path / name
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


GOOD = yaml.safe_dump(grid_raw(), sort_keys=False)
NL = "\n"


def test_hostile_experiment_files_end_in_one_line_and_write_nothing(tmp_path):
    """Real processes: 10,000 levels of nesting (was an internal RecursionError) in the file and
    in a --set value, and a binary file."""
    _write(tmp_path, "name: " + "[" * 10_000 + "]" * 10_000 + "\n", "deep.yaml")
    _write(tmp_path, GOOD, "good.yaml")
    _write(tmp_path, b"name: x\n\x00\x01\x02\xff\xfe", "binary.yaml")
    before = snapshot(tmp_path)
    res = riskrl("train", "deep.yaml", "--out", "out", cwd=tmp_path)
    assert_one_line_error(
        res, "deep.yaml: malformed YAML at line 1, column", "nested more than 100 levels deep"
    )
    res = riskrl(
        "train",
        "good.yaml",
        "--set",
        "rewards.eta=" + "[" * 10_000 + "]" * 10_000,
        "--out",
        "out",
        cwd=tmp_path,
    )
    assert_one_line_error(res, "--set rewards.eta: malformed YAML", "nested more than 100 levels deep")
    res = riskrl("train", "binary.yaml", "--out", "out", cwd=tmp_path)
    assert_one_line_error(res, "binary.yaml: not a YAML text file")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "is empty; expected an experiment file"),
        ("# only a comment\n", "is empty; expected an experiment file"),
        (b"name: \xff\xfe\n", "not a YAML text file: byte 0xff at position 6 is not UTF-8"),
        ("name: x\x07\n", "not a YAML text file: character #x0007 at position 7 is not allowed"),
        (
            GOOD + "name: twice\n",
            f"line {GOOD.count(NL) + 1}, column 1: duplicate key 'name' (first given at line 1)",
        ),
        (GOOD.replace("  seeds: 2\n", "  seeds: 2\n  seeds: 3\n"), "duplicate key 'seeds'"),
    ],
)
def test_unreadable_experiment_files(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_experiment(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text, text


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("env.success_prob=true", "--set env.success_prob: expected a number, got true"),  # was 1.0
        (
            'train.seeds="2"',
            "--set train.seeds: expected a number, got the text '2' (a quoted number",
        ),  # was 2
        ("train.episodes=yes", "--set train.episodes: expected a number, got true"),
        ("rewards.eta=nan", "--set rewards.eta[0]: nan is not a finite number"),  # was "a valid list"
        ("rewards.eta=-inf", "--set rewards.eta[0]: -inf is not a finite number"),
        ("rewards.eta=abc", "--set rewards.eta[0]: expected a number, got the text 'abc'"),
        ('rewards.eta=[10, "20"]', "--set rewards.eta[1]: expected a number, got the text '20'"),
        ("env.start=[1, false]", "--set env.start[1]: expected a number, got false"),
        (
            "rewards.eta={a: 1, a: 2}",
            "--set rewards.eta: malformed YAML at line 1, column 8: duplicate key 'a'",
        ),
    ],
)
def test_strict_numbers_and_keys_in_overrides(tmp_path, override, message):
    path = _write(tmp_path, GOOD)
    with pytest.raises(ConfigError) as err:
        load_experiment(path, [override])
    assert message in str(err.value), err.value


def test_numbers_that_were_numbers_still_are(tmp_path):
    """An int where a float belongs, YAML 1.1's text exponents (1e6: text to PyYAML, taken as the
    number before), merge keys overriding a base: all load as before."""
    raw = grid_raw()
    raw["rewards"]["eta"] = 15
    raw["train"]["max_weight"] = "1e6"  # what PyYAML makes of an unquoted 1e6
    exp = load_experiment(_write(tmp_path, yaml.safe_dump(raw, sort_keys=False)))
    assert exp.rewards.eta == [15.0] and isinstance(exp.rewards.eta[0], float)
    assert exp.train.max_weight == 1e6
    assert load_experiment(_write(tmp_path, GOOD), ["train.episodes=2e2"]).train.episodes == 200
    text = GOOD.replace("  seeds: 2\n", "  <<: {seeds: 7, gamma: 0.5}\n  seeds: 2\n")
    exp = load_experiment(_write(tmp_path, text))  # a merge key overridden is no duplicate
    assert (exp.train.seeds, exp.train.gamma) == (2, 0.5)
