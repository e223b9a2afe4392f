"""A deterministic policy on a finite model, evaluated by a direct solve in the topological
order of its chain (``exact.grid.evaluate_policy`` calls it for any ``FiniteModel``).

Under a deterministic policy most states of a racetrack-like model lie on no cycle: the chain's
strongly connected components (Tarjan) in completion order make ``I - P`` block triangular, and
each component is solved given the ones it leads to -- a division for a single state, a dense LU
for a cycle. That is Gaussian elimination in that order with no fill between components: 13 ms
instead of SuperLU's 300 ms on a 56,378-state racetrack, equal to 1e-13. A chain with a cycle of
more than ``MAX_BLOCK`` states (a grid's slips make long ones) is left to SuperLU.
"""

from __future__ import annotations

import numpy as np

from riskrl.base.jit import jit

# The largest cycle of states (strongly connected component) solved as a dense block.
MAX_BLOCK = 400


@jit
def _tarjan(indptr, indices):
    """Strongly connected components of the graph of a CSR matrix (edge i -> j for each entry).

    Iterative Tarjan. Returns ``order`` (n,) the vertices component by component, in completion
    order (a component after every component reachable from it), and ``starts`` (c + 1,) the
    offsets of the components in ``order``.
    """
    n = indptr.size - 1
    index = np.full(n, -1, dtype=np.int64)
    low = np.zeros(n, dtype=np.int64)
    on_stack = np.zeros(n, dtype=np.bool_)
    stack = np.empty(n, dtype=np.int64)
    call_v = np.empty(n, dtype=np.int64)  # the DFS call stack: vertex and next edge position
    call_e = np.empty(n, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    starts = np.zeros(n + 1, dtype=np.int64)
    top = 0
    counter = 0
    n_out = 0
    n_comp = 0
    for root in range(n):
        if index[root] >= 0:
            continue
        depth = 0
        call_v[0] = root
        call_e[0] = indptr[root]
        index[root] = counter
        low[root] = counter
        counter += 1
        stack[top] = root
        top += 1
        on_stack[root] = True
        while depth >= 0:
            v = call_v[depth]
            e = call_e[depth]
            if e < indptr[v + 1]:
                call_e[depth] = e + 1
                w = indices[e]
                if index[w] < 0:
                    index[w] = counter
                    low[w] = counter
                    counter += 1
                    stack[top] = w
                    top += 1
                    on_stack[w] = True
                    depth += 1
                    call_v[depth] = w
                    call_e[depth] = indptr[w]
                elif on_stack[w] and index[w] < low[v]:
                    low[v] = index[w]
                continue
            if low[v] == index[v]:  # v roots a component: pop it
                while True:
                    top -= 1
                    w = stack[top]
                    on_stack[w] = False
                    order[n_out] = w
                    n_out += 1
                    if w == v:
                        break
                n_comp += 1
                starts[n_comp] = n_out
            depth -= 1
            if depth >= 0:
                u = call_v[depth]
                if low[v] < low[u]:
                    low[u] = low[v]
    return order, starts[: n_comp + 1]


@jit
def evaluate_deterministic(next_state, prob, policy, kind, max_block):
    """``evaluate_policy`` of a deterministic policy on a finite model, in one pass.

    The policy's chain (edge s -> next_state[s, policy[s], k] where prob > 0, terminal states
    without edges) is split into strongly connected components (``_tarjan``); in completion
    order (a component after those it leads to) each is solved given its successors: P_fail
    and P_goal from ``(I - P_BB) x = P_B,out x_out``, a division for a single state, a dense LU
    for a cycle; a component with no edge out never terminates (0, 0, inf steps). Expected
    steps where P_fail + P_goal > 1 - 1e-9 ("surely terminates"; edges to other states are
    dropped, as ``evaluate_policy``'s SuperLU path does), else inf. Returns the three (S,)
    arrays and True, or False (nothing solved) when a component has more than ``max_block``
    states.
    """
    n, _, n_out = next_state.shape
    indptr = np.zeros(n + 1, dtype=np.int64)
    for s in range(n):
        deg = 0
        if kind[s] == 0:
            for k in range(n_out):
                if prob[s, policy[s], k] > 0.0:
                    deg += 1
        indptr[s + 1] = indptr[s] + deg
    indices = np.empty(indptr[n], dtype=np.int64)
    weights = np.empty(indptr[n])
    for s in range(n):
        e = indptr[s]
        if kind[s] == 0:
            for k in range(n_out):
                p = prob[s, policy[s], k]
                if p > 0.0:
                    indices[e] = next_state[s, policy[s], k]
                    weights[e] = p
                    e += 1
    order, starts = _tarjan(indptr, indices)
    p_fail = np.zeros(n)
    p_goal = np.zeros(n)
    steps = np.full(n, np.inf)
    if np.max(np.diff(starts)) > max_block:  # a long cycle: a dense block would not pay
        return p_fail, p_goal, steps, False
    pos = np.full(n, -1, dtype=np.int64)
    for c in range(starts.size - 1):
        lo, hi = starts[c], starts[c + 1]
        m = hi - lo
        if m == 1 and kind[order[lo]] != 0:
            s = order[lo]
            p_fail[s] = 1.0 if kind[s] == 1 else 0.0
            p_goal[s] = 1.0 if kind[s] == 2 else 0.0
            steps[s] = 0.0
            continue
        if m == 1:  # a single state (most of them): scalars, no allocation
            s = order[lo]
            diag, f, g, out = 1.0, 0.0, 0.0, False
            for e in range(indptr[s], indptr[s + 1]):
                t = indices[e]
                if t == s:
                    diag -= weights[e]
                else:
                    out = True
                    f += weights[e] * p_fail[t]
                    g += weights[e] * p_goal[t]
            if out:
                p_fail[s] = f / diag
                p_goal[s] = g / diag
                if p_fail[s] + p_goal[s] > 1.0 - 1e-9:
                    acc = 1.0
                    for e in range(indptr[s], indptr[s + 1]):
                        t = indices[e]
                        if t != s and np.isfinite(steps[t]):
                            acc += weights[e] * steps[t]
                    steps[s] = acc / diag
            continue
        for i in range(m):
            pos[order[lo + i]] = i
        block = np.zeros((m, m))
        b = np.zeros((m, 2))
        leaks = False
        for i in range(m):
            s = order[lo + i]
            block[i, i] = 1.0
            for e in range(indptr[s], indptr[s + 1]):
                t = indices[e]
                j = pos[t]
                if j >= 0:
                    block[i, j] -= weights[e]
                else:
                    leaks = True
                    b[i, 0] += weights[e] * p_fail[t]
                    b[i, 1] += weights[e] * p_goal[t]
        if leaks:
            if m == 1:
                x0 = b[0, 0] / block[0, 0]
                x1 = b[0, 1] / block[0, 0]
                p_fail[order[lo]] = x0
                p_goal[order[lo]] = x1
            else:
                sol = np.linalg.solve(block, b)
                for i in range(m):
                    p_fail[order[lo + i]] = sol[i, 0]
                    p_goal[order[lo + i]] = sol[i, 1]
            sure = True
            for i in range(m):
                s = order[lo + i]
                if not p_fail[s] + p_goal[s] > 1.0 - 1e-9:
                    sure = False
            if sure:
                bs = np.ones((m, 1))
                for i in range(m):
                    s = order[lo + i]
                    for e in range(indptr[s], indptr[s + 1]):
                        t = indices[e]
                        if pos[t] < 0 and np.isfinite(steps[t]):
                            bs[i, 0] += weights[e] * steps[t]
                if m == 1:
                    steps[order[lo]] = bs[0, 0] / block[0, 0]
                else:
                    sol = np.linalg.solve(block, bs)
                    for i in range(m):
                        steps[order[lo + i]] = sol[i, 0]
        for i in range(m):
            pos[order[lo + i]] = -1
    return p_fail, p_goal, steps, True
