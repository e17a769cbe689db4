"""Profile of the compiled nearest-prototype search: boxes opened per state, against the minimum.

The kernel (:mod:`rplan.lattice.nearest_kernel`) is a depth-first branch and bound over a
tree of boxes. Any search that prunes with the same box bound must open every box whose
bound is below the state's final radius; :func:`profile` counts those (``minimum``) next to
what the kernel opens (``opened``, :func:`rplan.lattice.nearest_kernel.search_cost`) and the
distances it evaluates. When ``opened`` is close to ``minimum``, the time is set by the
bound, not by the search order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rplan.lattice import nearest_kernel as K


@njit(cache=False)
def _minimum(q, r, nodes, depth, lam):
    """Boxes whose bound is within ``r`` of ``q`` (the parents of every such box are within too)."""
    first = (1 << depth) - 1
    st = np.empty(256, np.int64)
    top, count = 0, 0
    st[0] = 0
    while top >= 0:
        node = st[top]
        top -= 1
        if K.box_bound(q, nodes, node, lam, np.inf) > r:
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
    opened, dists = K.search_cost(kt, q)
    radius = K.candidate_lists(kt, q, 0.0, False)[0] - 0.5 * K.SLACK
    minimum = [_minimum(x, r + K.SLACK, kt.nodes, kt.depth, kt.lam) for x, r in zip(q, radius)]
    return {"opened": float(opened.mean()), "minimum": float(np.mean(minimum)),
            "distances": float(dists.mean()), "boxes": float(len(kt.nodes))}
