"""The box tree of the exact nearest-prototype search, and the candidate blocks' layout.

The prototypes are split recursively at the median of their widest axis
(distances in px, angles scaled by ``lambda``) into a complete binary tree of
``2**depth`` leaves of ``leaf_size`` or fewer points; every node keeps the
per-axis ``[min, max]`` of its points in the original coordinates (raw
angles). :mod:`rplan.lattice.nearest_kernel` searches it by branch and bound.
"""

from __future__ import annotations

import numpy as np


def _split_boundaries(m: int, depth: int) -> list[np.ndarray]:
    """Node boundaries per level (node ``j`` of a level is ``perm[b[j]:b[j+1]]``)."""
    levels = [np.array([0, m], dtype=np.int64)]
    for _ in range(depth):
        b = levels[-1]
        mid = b[:-1] + (b[1:] - b[:-1]) // 2
        nb = np.empty(2 * (len(b) - 1) + 1, dtype=np.int64)
        nb[0:-1:2], nb[1::2], nb[-1] = b[:-1], mid, m
        levels.append(nb)
    return levels


class LeafTree:
    """Boxes over ``points``: ``lo[level]``, ``hi[level]`` per node, ``perm`` the leaf-major point order,
    ``leaf_start`` where each leaf's points begin in it."""

    def __init__(self, points: np.ndarray, angle_weight: float, leaf_size: int = 8) -> None:
        pts = np.asarray(points, dtype=float)
        m = len(pts)
        self.points, self.lam, self.m = pts, float(angle_weight), m
        depth = 0
        while (m + (1 << depth) - 1) >> depth > leaf_size:
            depth += 1
        self.depth = depth
        bounds = _split_boundaries(m, depth)
        scaled = pts * np.tile([1.0, self.lam], 3)
        perm = np.arange(m)
        for b in bounds[:-1]:
            xs = scaled[perm]
            node = np.repeat(np.arange(len(b) - 1), b[1:] - b[:-1])
            spread = np.maximum.reduceat(xs, b[:-1], axis=0) - np.minimum.reduceat(xs, b[:-1], axis=0)
            ax = np.argmax(spread, axis=1)[node]
            perm = perm[np.lexsort((xs[np.arange(m), ax], node))]
        self.perm = perm
        xp = pts[perm]
        self.lo = [np.minimum.reduceat(xp, b[:-1], axis=0) for b in bounds]
        self.hi = [np.maximum.reduceat(xp, b[:-1], axis=0) for b in bounds]
        self.leaf_start = bounds[-1]  # leaf j holds perm[leaf_start[j]:leaf_start[j + 1]]


def pad_blocks(n: int, qi: np.ndarray, pi: np.ndarray, d: np.ndarray, budget: int = 1 << 21):
    """``(row, prototype, D)`` triplets sorted by row -> padded ``(pos, idx, d)`` blocks (every row once)."""
    cnt = np.bincount(qi, minlength=n)
    start = np.cumsum(cnt) - cnt
    pi, d = np.append(pi, -1), np.append(d, np.inf)  # the padding entry
    order = np.argsort(cnt, kind="stable")
    c = np.maximum(cnt[order], 1)
    lo = 0
    while lo < n:
        fits = c[lo:] * np.arange(1, n - lo + 1) <= budget
        hi = lo + max(1, int(np.argmin(fits)) if not fits.all() else n - lo)
        pos = order[lo:hi]
        col = np.arange(c[hi - 1])
        take = col < cnt[pos][:, None]
        src = np.where(take, start[pos][:, None] + col, len(pi) - 1)
        yield pos, pi[src], d[src]
        lo = hi


def dedupe_keep(points, priority, group) -> np.ndarray:
    """Rows to keep of identical states: the first of each state and the first of another group.

    Only the two best distinct groups of an identical state can ever be
    chosen (best, runner-up), so the rest are dropped (fewer exact ties).
    """
    _, key = np.unique(points, axis=0, return_inverse=True)
    key = key.ravel()
    order = np.lexsort((priority, key))
    k_s, g_s = key[order], group[order]
    new_key = np.ones(len(order), bool)
    new_key[1:] = k_s[1:] != k_s[:-1]
    grp_start = np.maximum.accumulate(np.where(new_key, np.arange(len(order)), 0))
    first_g = g_s[grp_start]
    other = g_s != first_g
    first_other = np.zeros(len(order), bool)
    if other.any():
        oi = np.flatnonzero(other)
        _, fo = np.unique(grp_start[oi], return_index=True)
        first_other[oi[fo]] = True
    return np.sort(order[new_key | first_other])
