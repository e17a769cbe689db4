"""Profile of the compiled nearest-prototype search: boxes opened per state, against the minimum.

The kernel (:mod:`rplan.lattice.nearest_kernel`) is a depth-first branch and bound over a
tree of boxes. Any search that prunes with the same box bound must open every box whose
bound is below the state's final radius; :func:`profile` counts those (``minimum``) next to
what the depth-first search opens (``opened``) and the distances it evaluates. When
``opened`` is close to ``minimum``, the time is set by the bound, not by the search order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rplan.lattice import nearest_kernel as K


@njit(cache=False)
def _opened(q, nodes, leaf_start, pts, depth, lam):
    first = (1 << depth) - 1
    st, sl = np.empty(256, np.int64), np.empty(256)
    top, d1, opened, dists = 0, np.inf, 0, 0
    st[0], sl[0] = 0, 0.0
    while top >= 0:
        node, lb0 = st[top], sl[top]
        top -= 1
        if lb0 > d1:
            continue
        opened += 1
        if node >= first:
            for k in range(leaf_start[node - first], leaf_start[node - first + 1]):
                dists += 1
                d = K._dist(q, pts, k, lam, d1)
                if d < d1:
                    d1 = d
            continue
        a, b = 2 * node + 1, 2 * node + 2
        la, lb = K._box_bound(q, nodes, a, lam, d1), K._box_bound(q, nodes, b, lam, d1)
        if la > lb:
            a, b, la, lb = b, a, lb, la
        if lb <= d1:
            top += 1
            st[top], sl[top] = b, lb
        if la <= d1:
            top += 1
            st[top], sl[top] = a, la
    return d1, opened, dists


@njit(cache=False)
def _minimum(q, r, nodes, depth, lam):
    first = (1 << depth) - 1
    st = np.empty(256, np.int64)
    top, count = 0, 0
    st[0] = 0
    while top >= 0:
        node = st[top]
        top -= 1
        if K._box_bound(q, nodes, node, lam, np.inf) > r:
            continue
        count += 1
        if node < first:
            st[top + 1], st[top + 2] = 2 * node + 1, 2 * node + 2
            top += 2
    return count


def profile(kt: K.KernelTree, states: np.ndarray) -> dict[str, float]:
    """Mean boxes opened, the minimum with this bound, and distances evaluated, per state."""
    q = np.array(states, dtype=float)
    q[:, 1::2] -= 360.0 * np.floor((q[:, 1::2] + 180.0) / 360.0)
    runs = np.array([_opened(x, kt.nodes, kt.leaf_start, kt.points, kt.depth, kt.lam) for x in q])
    minimum = [_minimum(x, r, kt.nodes, kt.depth, kt.lam) for x, r in zip(q, runs[:, 0])]
    return {"opened": float(runs[:, 1].mean()), "minimum": float(np.mean(minimum)),
            "distances": float(runs[:, 2].mean()), "boxes": float(len(kt.nodes))}
