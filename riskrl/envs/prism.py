"""PRISM's explicit MDP export (``.tra`` transitions, ``.lab`` labels) as finite-model arrays.

``prism model.prism -exportmodel out.tra,lab`` (Storm: ``--exportexplicit``) writes

* ``out.tra``: a header ``S C T`` (states, choices, transitions), then one line per transition
  ``s c t p [action]``: from state s, its choice c (0, 1, ... per state), to t with probability p;
* ``out.lab``: a header of label indices ``0="init" 1="deadlock" 2="goal" ...``, then per state
  with labels ``s: 0 2``.

Read as riskrl's arrays (``envs.finite``): the choices are the actions; a state with fewer
choices than the most any state has repeats its last choice (the same choice twice changes
nothing), successors are padded with probability 0. The start is the ``init`` state (a uniform
distribution if several); ``kind`` is 1 where the ``unsafe`` label holds, 2 where the ``goal``
label holds (label names chosen by the caller). Action names come from the transitions' action
column where every state names its choices alike, else ``c0, c1, ...``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

_LABEL = re.compile(r'(\d+)="([^"]*)"')


def read_prism(tra: Path, lab: Path, unsafe: str = "unsafe", goal: str = "goal") -> dict[str, np.ndarray]:
    """The arrays (next_state, prob, kind, start, action_names) of a PRISM explicit export;
    ValueError naming the file and line for anything malformed."""
    rows = _transitions(tra)
    n_states = rows["n_states"]
    s, c, t, p = rows["s"], rows["c"], rows["t"], rows["p"]
    n_choices = np.zeros(n_states, dtype=np.int64)
    np.maximum.at(n_choices, s, c + 1)
    n_actions = int(n_choices.max())
    # successors per (s, c): position of each transition within its (s, c) group
    key = s * n_actions + c
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    first = np.r_[0, np.flatnonzero(np.diff(key_sorted)) + 1]
    counts = np.diff(np.r_[first, key_sorted.size])
    slot = np.arange(key_sorted.size) - np.repeat(first, counts)
    n_succ = int(counts.max())
    next_state = np.empty((n_states, n_actions, n_succ), dtype=np.int64)
    prob = np.zeros((n_states, n_actions, n_succ))
    next_state[:] = np.arange(n_states)[:, None, None]  # states without choices: self-loops
    prob[:, :, 0] = 1.0
    has = np.zeros((n_states, n_actions), dtype=bool)
    has[s, c] = True
    prob[has] = 0.0
    ss, cc = s[order], c[order]
    next_state[ss, cc, slot] = t[order]
    prob[ss, cc, slot] = p[order]
    # pad the successors of each filled (s, c) with its first successor at probability 0
    filled = np.zeros_like(prob, dtype=bool)
    filled[ss, cc, slot] = True
    pad = has[:, :, None] & ~filled
    next_state[pad] = np.broadcast_to(next_state[:, :, :1], next_state.shape)[pad]
    # a state with fewer choices repeats its last one
    for a in range(1, n_actions):
        missing = (n_choices <= a) & (n_choices > 0)
        next_state[missing, a] = next_state[missing, n_choices[missing] - 1]
        prob[missing, a] = prob[missing, n_choices[missing] - 1]
    labels = _labels(lab, n_states)
    for name in (unsafe, goal, "init"):
        if name not in labels:
            raise ValueError(f"{lab}: no label {name!r} (labels: {', '.join(sorted(labels)) or 'none'})")
    kind = np.zeros(n_states, dtype=np.int64)
    kind[labels[unsafe]] = 1
    kind[labels[goal]] = 2
    init = labels["init"]
    start = np.zeros(n_states)
    start[init] = 1.0 / init.size
    out = {"next_state": next_state, "prob": prob, "kind": kind, "start": start}
    names = _action_names(rows["action"], s, c, n_actions)
    if names is not None:
        out["action_names"] = np.array(names)
    return out


def _transitions(path: Path) -> dict:
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read ({e})") from None
    if not lines:
        raise ValueError(f"{path}: empty; expected a PRISM .tra header 'states choices transitions'")
    head = lines[0].split()
    if len(head) != 3 or not all(x.isdigit() for x in head):
        raise ValueError(
            f"{path}: line 1: expected 'states choices transitions' (an MDP export), got {lines[0]!r}"
        )
    n_states, _, n_tr = (int(x) for x in head)
    body = [ln.split() for ln in lines[1:] if ln.strip()]
    if len(body) != n_tr:
        raise ValueError(f"{path}: the header says {n_tr} transitions, the file has {len(body)}")
    s, c, t, p, action = [], [], [], [], []
    for i, parts in enumerate(body, 2):
        if len(parts) not in (4, 5):
            raise ValueError(
                f"{path}: line {i}: expected 's choice t probability [action]', got {' '.join(parts)!r}"
            )
        try:
            s.append(int(parts[0]))
            c.append(int(parts[1]))
            t.append(int(parts[2]))
            p.append(float(parts[3]))
        except ValueError:
            raise ValueError(f"{path}: line {i}: not numbers: {' '.join(parts[:4])!r}") from None
        action.append(parts[4] if len(parts) == 5 else None)
    arr = {k: np.array(v, dtype=np.int64) for k, v in (("s", s), ("c", c), ("t", t))}
    for name in ("s", "t"):
        bad = (arr[name] < 0) | (arr[name] >= n_states)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{path}: line {i + 2}: state {arr[name][i]} is not a state (0..{n_states - 1})")
    if (arr["c"] < 0).any():
        raise ValueError(f"{path}: line {int(np.flatnonzero(arr['c'] < 0)[0]) + 2}: negative choice")
    return {"n_states": n_states, **arr, "p": np.array(p), "action": action}


def _labels(path: Path, n_states: int) -> dict[str, np.ndarray]:
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read ({e})") from None
    if not lines:
        raise ValueError(f'{path}: empty; expected a PRISM .lab header like 0="init" 1="goal"')
    names = {int(i): name for i, name in _LABEL.findall(lines[0])}
    if not names:
        raise ValueError(f'{path}: line 1: expected label indices like 0="init" 1="goal"')
    members: dict[str, list[int]] = {name: [] for name in names.values()}
    for i, ln in enumerate(lines[1:], 2):
        state, sep, rest = ln.partition(":")
        if not sep or not state.strip().isdigit():
            raise ValueError(f"{path}: line {i}: expected 'state: label ...', got {ln!r}")
        s = int(state)
        if not 0 <= s < n_states:
            raise ValueError(f"{path}: line {i}: state {s} is not a state (0..{n_states - 1})")
        for token in rest.split():
            if not token.isdigit() or int(token) not in names:
                raise ValueError(f"{path}: line {i}: {token!r} is not a label index of line 1")
            members[names[int(token)]].append(s)
    return {k: np.array(sorted(set(v)), dtype=np.int64) for k, v in members.items()}


def _action_names(action: list, s: np.ndarray, c: np.ndarray, n_actions: int) -> list[str] | None:
    """Names of the choices if every state names choice c alike (and no name repeats)."""
    if any(a is None for a in action):
        return None
    names: dict[int, str] = {}
    for ci, a in zip(c.tolist(), action, strict=True):
        if names.setdefault(ci, a) != a:
            return None
    if len(names) != n_actions or len(set(names.values())) != n_actions:
        return None
    return [names[i] for i in range(n_actions)]
