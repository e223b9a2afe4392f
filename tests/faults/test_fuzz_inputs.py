"""Fuzzing the readers of user input (issue 17, "What to build"): the experiment file and its
--set values, grid policy CSVs and .npy files, continuous lattice CSVs and callables' return
values. Each case is a valid input mutated by a seeded generator (truncations, type swaps,
duplicated or dropped lines, deep nesting, binary garbage); the reader must either accept it or
raise the documented ``RiskrlError`` with a one-line message. Any other exception is a failure,
reported with the case number and the input (rerun one case: ``CASES[i]``).

Seeded (``random.Random(17 + reader)``), a few hundred cases per reader, a few seconds in all.
"""

from __future__ import annotations

import io
import random
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from riskrl.base.config import load_experiment, validate
from riskrl.base.errors import RiskrlError
from riskrl.worlds import world_of
from riskrl.worlds.continuous_eval import actions_of
from riskrl.worlds.foreign import ForeignPolicy, Selection
from tests.conftest import ROOT, grid_raw
from tests.test_evaluate import CONT

N_CASES = 300

YAML_TOKENS = [
    "true", "false", "yes", "null", "~", '"2"', "'x'", "nan", ".nan", ".inf", "-.inf", "1e400",
    "-1", "0", "1.5", "2e2", "1e6", "[]", "{}", "[1, 2]", "{a: 1}", "&a 1", "*a", "!!binary aGk=",
    "!!python/object:os.system x", "2001-12-14", "0x1F", "1_000", "|\n  x", "? [a]", "<<: 1",
    "---", "...", "\t", "@", "`", "[[[[[[", "{a: 1, a: 2}", "!!set {a, b}", "'\u2028'", "9" * 400,
]  # fmt: skip
CSV_TOKENS = [
    "", "nan", "NaN", "1.5", "-1", "X", "e", "1e300", "True", "\x00", "inf", "-inf", "9" * 30,
    '"', "'", ",", "\r", "\t", "N", "n", "0x1", " 1 ", "1,2", "3.0", "E", "p", "\u00e9", "#",
]  # fmt: skip


def _mutate_text(rng: random.Random, text: str, tokens: list[str], sep: str) -> bytes:
    """One to three random mutations of ``text``; returns bytes (some mutations are binary)."""
    lines = text.split("\n")
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(10)
        i = rng.randrange(len(lines))
        if op == 0:  # truncate
            joined = "\n".join(lines)
            lines = joined[: rng.randrange(len(joined) + 1)].split("\n")
        elif op == 1:  # swap a value for a token of another type
            head, s, _ = lines[i].rpartition(sep)
            lines[i] = (
                (head + s + (" " if sep == ":" else "") + rng.choice(tokens)) if s else rng.choice(tokens)
            )
        elif op == 2:
            lines.insert(i, lines[i])  # duplicate a line (a duplicate key, a duplicate cell)
        elif op == 3 and len(lines) > 1:
            del lines[i]
        elif op == 4:  # indentation
            lines[i] = " " * rng.randint(0, 6) + lines[i].lstrip()
        elif op == 5:  # deep nesting
            k = rng.choice([5, 99, 100, 101, 150])  # (PyYAML takes ~0.7 s to refuse 5,000: once, below)
            head, s, tail = lines[i].partition(sep)
            lines[i] = head + s + " " + "[" * k + tail.strip() + "]" * k
        elif op == 6:  # swap two lines
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == 7:  # one odd character
            if lines[i]:
                c = rng.randrange(len(lines[i]))
                odd = rng.choice(["\x00", "\x07", "\x1b", "\ufeff", "\u2028", "\ud800", "\t", "\r", '"'])
                lines[i] = lines[i][:c] + odd + lines[i][c + 1 :]
        elif op == 8:  # a cell of another row / a token
            lines[i] = lines[i].replace(rng.choice(["1", "0", "E", ".", ","]), rng.choice(tokens), 1)
        else:
            data = "\n".join(lines).encode("utf-8", "surrogatepass")
            at = rng.randrange(len(data) + 1)
            garbage = bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
            return data[:at] + garbage + data[at:]
    return "\n".join(lines).encode("utf-8", "surrogatepass")


def _check(cases: list, run) -> None:
    """Run every case; the failures (exceptions other than RiskrlError, multi-line messages)."""
    failures = []
    for i, case in enumerate(cases):
        try:
            run(case)
        except RiskrlError as e:
            if "\n" in str(e) or not str(e).strip():
                failures.append((i, case, f"message not one line: {str(e)!r}"))
        except BaseException as e:  # noqa: BLE001 -- anything else is what the fuzz looks for
            failures.append((i, case, f"{type(e).__name__}: {e}"))
    shown = "\n".join(
        f"case {i}: {str(err)[:300]}\n    input {repr(case)[:300]}" for i, case, err in failures[:10]
    )
    assert not failures, f"{len(failures)} of {len(cases)} cases raised the wrong error:\n{shown}"


# --------------------------------------------------------------------------------------------
# The experiment file and --set values

EXPERIMENT_TEXTS = [
    yaml.safe_dump(grid_raw(), sort_keys=False),
    yaml.safe_dump(CONT, sort_keys=False),
    (ROOT / "experiments" / "quick-grid.yaml").read_text(),
    (ROOT / "experiments" / "paper-grid-dual.yaml").read_text(),
]
KEYS = ["name", "env.success_prob", "env.start", "rewards.eta", "train.seeds", "train.episodes",
        "risk.timeout", "constraint.delta", "env", "train.schedule.every", "a.b.c", "rewards"]  # fmt: skip


def _config_cases() -> list[tuple[bytes, list[str]]]:
    rng = random.Random(17)
    cases = []
    for _ in range(N_CASES):
        text = _mutate_text(rng, rng.choice(EXPERIMENT_TEXTS), YAML_TOKENS, ":")
        overrides = [f"{rng.choice(KEYS)}={rng.choice(YAML_TOKENS)}" for _ in range(rng.choice([0, 0, 1, 2]))]
        cases.append((text, overrides))
    # A "billion laughs": 9 ** 9 ones by aliases (PyYAML shares them; nothing may expand them).
    bomb = "x1: &a [1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
    for p, c in zip("abcdefgh", "bcdefghi", strict=True):
        bomb += f"x{c}: &{c} [" + ", ".join([f"*{p}"] * 9) + "]\n"
    cases.append(((EXPERIMENT_TEXTS[0] + bomb).encode(), []))
    cases.append(((EXPERIMENT_TEXTS[0] + bomb).encode(), ["rewards.eta=1"]))  # deep-copied
    cases.append((EXPERIMENT_TEXTS[0].encode(), ["rewards.eta=" + "[" * 5000]))
    return cases


def test_fuzz_the_experiment_reader(tmp_path):
    path = tmp_path / "exp.yaml"

    def run(case):
        text, overrides = case
        path.write_bytes(text)
        load_experiment(path, overrides)

    _check(_config_cases(), run)


# --------------------------------------------------------------------------------------------
# Policy files


@pytest.fixture(scope="module")
def grid():
    return world_of(validate(grid_raw("......\n.S..#.\n......\n...G.."), "fuzz-grid"))


@pytest.fixture(scope="module")
def cont():
    return world_of(validate(CONT, "fuzz-cont"))


def _grid_csvs(world) -> list[str]:
    rows, cols = world.shape.n_rows, world.shape.n_cols
    safe = [(r, c) for r in range(rows) for c in range(cols) if world.model.kind[r * cols + c] == 0]
    det = "row,col,action\n" + "".join(f"{r},{c},{'NWSE'[(r + c) % 4]}\n" for r, c in safe)
    prob = "row,col,p_N,p_W,p_S,p_E\n" + "".join(f"{r},{c},0.25,0.25,0.5,0\n" for r, c in safe)
    runs = "eta,seed,row,col,action\n" + "".join(
        f"{e},{s},{r},{c},E\n" for e in (5, 10) for s in (0, 1) for r, c in safe
    )
    return [det, prob, runs]


def test_fuzz_the_grid_policy_csv_reader(grid, tmp_path):
    rng = random.Random(18)
    bases = _grid_csvs(grid)
    selections = [
        Selection(),
        Selection(eta=10),
        Selection(eta=10, seed=1),
        Selection(seed=0),
        Selection(delta=0.1),
    ]
    cases = [
        (_mutate_text(rng, rng.choice(bases), CSV_TOKENS, ","), rng.choice(selections))
        for _ in range(N_CASES)
    ]
    path = tmp_path / "policy.csv"

    def run(case):
        path.write_bytes(case[0])
        grid.foreign.read_policy(str(path), case[1])

    _check(cases, run)


NPY_DTYPES = ["int8", "uint8", "int64", "uint64", "float16", "float32", "float64", "complex128", "bool",
              "<U3", "S2", "datetime64[s]", "timedelta64[s]", "V8", [("a", "i4"), ("b", "f8")]]  # fmt: skip


def _npy_bytes(rng: random.Random, world) -> bytes:
    rows, cols = world.shape.n_rows, world.shape.n_cols
    shape = rng.choice(
        [(rows * cols,), (rows, cols), (rows * cols, 4), (rows, cols, 4), (), (3,), (rows * cols, 3), (0,)]
    )
    dtype = np.dtype(rng.choice(NPY_DTYPES))
    values = np.random.default_rng(rng.randrange(2**32)).choice(
        [0, 1, 3, 4, -1, 0.25, 0.5, np.nan, np.inf, 2.5], size=shape
    )
    if len(shape) and shape[-1] == 4 and rng.random() < 0.5:
        values = np.tile([0.25, 0.25, 0.5, 0.0], shape[:-1] + (1,))
    try:
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NaN cast to integers: garbage is the point
            arr = values.astype(dtype) if dtype.kind != "V" else np.zeros(shape, dtype)
    except (ValueError, TypeError, OverflowError):
        arr = np.zeros(shape, dtype)
    buf = io.BytesIO()
    if rng.random() < 0.1:
        np.savez(buf, a=arr)
    elif rng.random() < 0.05:
        np.save(buf, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    else:
        np.save(buf, arr)
    data = buf.getvalue()
    op = rng.randrange(5)
    if op == 0:
        data = data[: rng.randrange(len(data) + 1)]
    elif op == 1:
        i = rng.randrange(len(data))
        data = data[:i] + bytes([rng.randrange(256)]) + data[i + 1 :]
    elif op == 2:
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 200)))
    return data


def test_fuzz_the_npy_policy_reader(grid, tmp_path):
    rng = random.Random(19)
    cases = [_npy_bytes(rng, grid) for _ in range(N_CASES)]
    path = tmp_path / "policy.npy"

    def run(case):
        path.write_bytes(case)
        grid.foreign.read_policy(str(path), Selection())

    _check(cases, run)


def test_fuzz_the_lattice_csv_reader(cont, tmp_path):
    rng = random.Random(20)
    c = (np.arange(10) + 0.5) / 10
    cells = [(x, y, "NWSE"[(i + j) % 4]) for i, x in enumerate(c) for j, y in enumerate(c)]
    plain = "x,y,action\n" + "".join(f"{x:g},{y:g},{a}\n" for x, y, a in cells)
    runs = "eta,seed,x,y,action\n" + "".join(
        f"{e},{s},{x:g},{y:g},{a}\n" for e in (5, 10) for s in (0, 1) for x, y, a in cells
    )
    selections = [Selection(), Selection(eta=10, seed=1), Selection(seed=0)]
    cases = [
        (_mutate_text(rng, rng.choice([plain, runs]), CSV_TOKENS, ","), rng.choice(selections))
        for _ in range(N_CASES)
    ]
    path = tmp_path / "lattice.csv"

    def run(case):
        path.write_bytes(case[0])
        cont.foreign.read_policy(str(path), case[1])

    _check(cases, run)


class _Hostile:
    """An object whose array conversions, length, iteration and printing all raise."""

    def __array__(self, *args, **kwargs):
        raise RuntimeError("no array")

    def __len__(self):
        raise RuntimeError("no len")

    def __iter__(self):
        raise RuntimeError("no iter")

    def __repr__(self):
        raise RuntimeError("no repr")


class _Stop(BaseException):
    pass


def _return_value(rng: random.Random, n: int):
    """Something a policy might return (or raise) for n states."""
    kind = rng.randrange(14)
    gen = np.random.default_rng(rng.randrange(2**32))
    if kind == 0:
        return gen.integers(-1, 5, size=rng.choice([(n,), (n, 1), (1,), (n + 1,), ()]))
    if kind == 1:
        return gen.choice([0.0, 1.0, 2.5, np.nan, np.inf, -0.0], size=n).astype(
            rng.choice(["f2", "f4", "f8"])
        )
    if kind == 2:
        return (np.zeros(n, dtype=int), None)  # Stable-Baselines3
    if kind == 3:
        return [rng.choice(["N", "w", " S ", "E", "X", "", 1, 2.0, None]) for _ in range(n)]
    if kind == 4:
        return np.array(["N"] * n, dtype=rng.choice(["U1", "S1", "O"]))
    if kind == 5:
        return rng.choice([None, {}, "N", b"E", 3, 3.5, True, [[0], [1, 2]], set(), range(n)])
    if kind == 6:
        return _Hostile()
    if kind == 7:
        return np.zeros(n, dtype=rng.choice(["bool", "complex128", "datetime64[s]", "uint64", "int8"]))
    if kind == 8:
        return (i % 4 for i in range(n))  # a generator
    if kind == 9:
        raise rng.choice(
            [SystemExit(0), SystemExit(3), SystemExit("bye"), KeyboardInterrupt(), GeneratorExit()]
        )
    if kind == 10:
        raise rng.choice([ValueError("v"), MemoryError(), RecursionError(), OSError(28, "full"), _Stop()])
    if kind == 11:
        return np.ma.masked_array(np.zeros(n, dtype=int), mask=[rng.random() < 0.5 for _ in range(n)])
    if kind == 12:
        return np.full(n, 2**63, dtype=np.uint64)
    return np.zeros(n, dtype=int)


def test_fuzz_a_callables_return_value(cont):
    rng = random.Random(21)
    cases = [(rng.randrange(2**32), rng.choice([1, 2, 3, 50])) for _ in range(N_CASES)]

    def run(case):
        seed, n = case
        inner = random.Random(seed)
        pol = ForeignPolicy("callable", lambda states: _return_value(inner, len(states)), "fuzz:f")
        actions = actions_of(pol, np.full((n, 2), 0.5))
        assert actions.shape == (n,) and actions.dtype == np.int64 and ((actions >= 0) & (actions < 4)).all()

    _check(cases, run)


def test_the_fuzz_finds_what_it_looks_for(tmp_path):
    """The harness can fail: an exception of the wrong class is reported, with its case."""
    with pytest.raises(
        AssertionError, match=r"1 of 2 cases raised the wrong error:\s+case 1: KeyError: 2\s+input 2"
    ):
        _check([1, 2], lambda case: {}[case] if case == 2 else None)
    assert Path(tmp_path).exists()
