"""The paper's A* (eq. 1) from one start state, compiled.

The search of :class:`rplan.lattice.search.astar.AstarGraph`: the open list is a binary heap of
``(f, h, counter, state)`` tuples (numba's ``heapq``, CPython's algorithm), so ties go to the lower
``f``, then the lower ``h``, then the first inserted; successors in behaviour order; an entry is
skipped when its state was closed at a ``g`` no larger than its current one, or when it is stale
(``f > g + h + 1e-12``). The float operations are those of the reference in
``tests/lattice/test_astar_kernel.py`` in the same order, so paths, costs and expansion counts
are the same to the bit.

The per-state scratch arrays (:class:`Scratch`) are allocated once per goal graph and reset after
each search from the list of the states it touched, so a search costs what it expands.
"""

from __future__ import annotations

import heapq

import numpy as np
from numba import njit

FOUND, UNREACHABLE, STOPPED = 0, 1, 2  # status codes of astar_path


class Scratch:
    """Per-state work arrays of one graph's searches (``g`` and ``closed`` at +inf between searches)."""

    def __init__(self, n_states: int) -> None:
        self.g = np.full(n_states, np.inf)
        self.closed = np.full(n_states, np.inf)
        self.parent = np.zeros(n_states, np.int64)  # parent state * 3 + behaviour
        self.touched = np.zeros(n_states, np.int64)


@njit(cache=True, nogil=True)
def _trace(start, s, parent):
    """States and behaviours from ``start`` to ``s`` along the parent links."""
    n, t = 0, s
    while t != start:
        t = parent[t] // 3
        n += 1
    states = np.empty(n + 1, np.int64)
    actions = np.empty(n, np.int64)
    states[n] = s
    for i in range(n - 1, -1, -1):
        p = parent[s]
        s = p // 3
        states[i] = s
        actions[i] = p % 3
    return states, actions


@njit(cache=True, nogil=True)
def _reset(g, closed, touched, n):
    for i in range(n):
        g[touched[i]] = np.inf
        closed[touched[i]] = np.inf


@njit(cache=True, nogil=True)
def astar_path(start, succ, costs, h, is_goal, max_expansions, g, closed, parent, touched):
    """A* from ``start``: ``(status, expansions, states, actions)``, status :data:`FOUND`,
    :data:`UNREACHABLE` or :data:`STOPPED` (more than ``max_expansions``, if that is >= 0, expanded)."""
    empty = np.empty(0, np.int64)
    if is_goal[start]:
        return FOUND, 0, np.full(1, start, np.int64), empty
    g[start] = 0.0
    touched[0] = start
    n_touched = 1
    counter = 0
    heap = [(h[start], h[start], 0, start)]
    expansions = 0
    status, end = UNREACHABLE, -1
    while len(heap):
        f, hs, _, s = heapq.heappop(heap)
        gs = g[s]
        if closed[s] <= gs:  # closed at a g no larger (+inf: never closed)
            continue
        if f > gs + hs + 1e-12:  # stale entry (a cheaper g was found later)
            continue
        if is_goal[s]:
            status, end = FOUND, s
            break
        closed[s] = gs
        expansions += 1
        if max_expansions >= 0 and expansions > max_expansions:
            status = STOPPED
            break
        for a in range(3):
            t = succ[s, a]
            if t < 0:
                continue
            nt = gs + costs[s, a]
            if nt < g[t]:
                if g[t] == np.inf:
                    touched[n_touched] = t
                    n_touched += 1
                g[t] = nt
                parent[t] = s * 3 + a
                counter += 1
                ht = h[t]
                heapq.heappush(heap, (nt + ht, ht, counter, t))
    if status == FOUND:
        states, actions = _trace(start, end, parent)
    else:
        states, actions = empty, empty
    _reset(g, closed, touched, n_touched)
    return status, expansions, states, actions
