"""The exact solver's loops, compiled: the backward multi-source Dijkstra, the greedy policy and its walk.

:func:`dijkstra` gives the same distances to the bit as any correct Dijkstra on the same graph
(``scipy.sparse.csgraph.dijkstra`` included): with nonnegative weights, a state's distance is the
least ``d(u) + w`` over its in-edges, whatever order ties are settled in. :func:`greedy_actions`
and :func:`walk` do the float additions and comparisons of their numpy formulation, in the same
order, per state and per path. All release the GIL.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _pop(key, node, size):
    """Remove the root of the 4-ary heap ``key[:size]``; the new size."""
    size -= 1
    if not size:
        return size
    k, x = key[size], node[size]
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        m, km = c, key[c]
        for cc in range(c + 1, min(c + 4, size)):
            if key[cc] < km:
                m, km = cc, key[cc]
        if km >= k:
            break
        key[i], node[i] = km, node[m]
        i = m
    key[i], node[i] = k, x
    return size


@njit(cache=True, nogil=True, inline="always")
def _push(key, node, size, k, x):
    """Add ``(k, x)`` to the 4-ary heap ``key[:size]``; the new size."""
    i = size
    while i:
        p = (i - 1) // 4
        if key[p] <= k:
            break
        key[i], node[i] = key[p], node[p]
        i = p
    key[i], node[i] = k, x
    return size + 1


@njit(cache=True, nogil=True)
def dijkstra(indptr, indices, weights, sources, n):
    """Distances from the nearest of ``sources`` over the CSR graph (``inf`` where unreachable); a 4-ary
    heap with stale entries skipped (:func:`dijkstra_until` never stopped)."""
    return dijkstra_until(indptr, indices, weights, sources, n, -1, 0.0)[0]


@njit(cache=True, nogil=True)
def edge_costs(out, flat, base, move_term, move, src, dst, d_bg, a_bg, angle_weight):
    """``out.flat[flat] = base + move_term[move] + bg`` per edge, ``bg`` the box-goal term of
    :func:`rplan.lattice.cspace.subspace_distance` (its operations, in its order)."""
    o = out.reshape(-1)
    for e in range(len(flat)):
        c = base[e] + move_term[move[e]]
        dd = d_bg[src[e]] - d_bg[dst[e]]
        da = a_bg[src[e]] - a_bg[dst[e]]
        da = (da - 360.0 * np.ceil((da - 180.0) / 360.0)) * angle_weight
        o[flat[e]] = c + np.sqrt(dd * dd + da * da)


@njit(cache=True, nogil=True)
def greedy_actions(succ, costs, v, is_goal, tie_tolerance):
    """Per state, the first behaviour whose ``cost + v(next)`` is within ``tie_tolerance`` of the best;
    -1 at goal states and where no behaviour reaches a goal."""
    n = succ.shape[0]
    act = np.full(n, -1, np.int64)
    q = np.empty(3)
    for s in range(n):
        if is_goal[s]:
            continue
        best = np.inf
        for a in range(3):
            t = succ[s, a]
            q[a] = costs[s, a] + v[t] if np.isfinite(costs[s, a]) else np.inf
            if q[a] < best:
                best = q[a]
        if best == np.inf:
            continue
        bound = best + tie_tolerance
        act[s] = 0
        for a in range(3):
            if q[a] <= bound:
                act[s] = a
                break
    return act


@njit(cache=True, nogil=True)
def walk(starts, succ, act, solvable, is_goal):
    """Each start's greedy path: per path its steps, and all paths' states and behaviours end to end
    (an unsolvable start keeps its start state only)."""
    n = len(starts)
    steps = np.zeros(n, np.int64)
    for i in range(n):
        if solvable[i]:
            s = starts[i]
            while not is_goal[s]:
                s = succ[s, act[s]]
                steps[i] += 1
                if steps[i] > succ.shape[0]:  # v strictly decreases along the path: a broken invariant
                    raise RuntimeError("greedy walk did not terminate")
    states = np.empty(n + steps.sum(), np.int64)
    actions = np.empty(steps.sum(), np.int64)
    k = j = 0
    for i in range(n):
        s = starts[i]
        states[k] = s
        k += 1
        for _ in range(steps[i]):
            a = act[s]
            s = succ[s, a]
            actions[j] = a
            states[k] = s
            j += 1
            k += 1
    return steps, states, actions


@njit(cache=True, nogil=True)
def dijkstra_start(sources, n, cap):
    """A Dijkstra from ``sources`` before its first pop: ``(dist, settled, key, node, size)``, a heap of
    ``cap`` entries (at least the graph's edges plus ``len(sources)``), for :func:`dijkstra_resume`."""
    dist = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    key = np.empty(cap)
    node = np.empty(cap, np.int64)
    size = 0
    for s in sources:
        dist[s] = 0.0
        size = _push(key, node, size, 0.0, s)
    return dist, done, key, node, size


@njit(cache=True, nogil=True)
def dijkstra_resume(indptr, indices, weights, dist, done, key, node, size, target, slack):
    """Go on with the Dijkstra of :func:`dijkstra_start` (its arrays changed in place) until every state
    within ``slack`` of ``target``'s distance is settled (``target < 0``: to the end): ``(size, limit)``.
    Stopped only between pops, the run resumed is a prefix of the whole run (the same pops and
    relaxations, in the same order), so a settled state's distance is :func:`dijkstra`'s to the bit, and
    every state not settled is farther than ``limit`` (``inf``: ``target`` unreachable, the run whole)."""
    limit = dist[target] + slack if target >= 0 and done[target] else np.inf
    while size:
        d, u = key[0], node[0]
        if d > limit:
            break
        size = _pop(key, node, size)
        if done[u]:
            continue
        done[u] = True
        if u == target:
            limit = d + slack
        for j in range(indptr[u], indptr[u + 1]):
            v = indices[j]
            if done[v]:
                continue
            nd = d + weights[j]
            if nd < dist[v]:
                dist[v] = nd
                size = _push(key, node, size, nd, v)
    return size, limit


@njit(cache=True, nogil=True)
def dijkstra_until(indptr, indices, weights, sources, n, target, slack):
    """:func:`dijkstra` stopped once every state within ``slack`` of ``target``'s distance is settled
    (:func:`dijkstra_resume` from the start): ``(dist, settled, limit)``."""
    dist, done, key, node, size = dijkstra_start(sources, n, len(indices) + len(sources))
    size, limit = dijkstra_resume(indptr, indices, weights, dist, done, key, node, size, target, slack)
    return dist, done, limit


@njit(cache=True, nogil=True)
def walk_one(start, succ, costs, v, settled, is_goal, tie_tolerance, limit):
    """One start's greedy path on a partial cost-to-go (:func:`dijkstra_until`): ``(states, actions,
    ok)``. At each state it makes :func:`greedy_actions`' choice, which needs only the settled
    successors when the tie bound is at most ``limit`` (an unsettled successor's ``cost + v`` is
    beyond it); ``ok`` is False where that does not hold (then nothing is certain: solve in full)."""
    n = succ.shape[0]
    states = np.empty(n + 1, np.int64)
    actions = np.empty(n, np.int64)
    states[0] = start
    k, s = 0, start
    q = np.empty(3)
    while not is_goal[s]:
        if k >= n or not settled[s]:
            return states[:1].copy(), actions[:0].copy(), False
        best = np.inf
        for a in range(3):
            t = succ[s, a]
            q[a] = costs[s, a] + v[t] if np.isfinite(costs[s, a]) and settled[t] else np.inf
            if q[a] < best:
                best = q[a]
        bound = best + tie_tolerance
        if not bound <= limit:
            return states[:1].copy(), actions[:0].copy(), False
        b = 0
        for a in range(3):
            if q[a] <= bound:
                b = a
                break
        s = succ[s, b]
        actions[k] = b
        k += 1
        states[k] = s
    return states[:k + 1].copy(), actions[:k].copy(), True
