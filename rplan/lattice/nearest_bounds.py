"""Exact range search under ``D`` by branch and bound over a tree of boxes.

The prototypes are split recursively at the median of their widest axis
(distances in px, angles scaled by ``lambda``) into a complete binary tree of
``2**depth`` leaves of ``leaf_size`` or fewer points; every node keeps the
per-axis ``[min, max]`` of its points in the original coordinates (raw
angles). The exact lower bound of ``D`` from a query to a node is the sum over
the three sub-spaces of the 2-D distance from the query's ``(d, lambda * a)``
to the node's rectangle, the angle gap taken the short way round the torus.
:meth:`LeafTree.within` descends level by level, vectorised over all
(query, node) pairs, and keeps the nodes whose bound is within the query's
radius (plus a rounding slack); the points of the surviving leaves get their
exact :func:`rplan.lattice.cspace.distance`.
"""

from __future__ import annotations

import numpy as np

from rplan.lattice import cspace

_PAIR_BUDGET = 1 << 20  # (query, node) pairs held at once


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
    """Boxes over ``points`` for exact ``D`` range queries (:meth:`within`)."""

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
        leaf_b = bounds[-1]
        size = leaf_b[1:] - leaf_b[:-1]
        width = int(size.max())
        cols = np.arange(width)
        self.leaf_idx = np.where(cols < size[:, None], perm[np.minimum(leaf_b[:-1, None] + cols, m - 1)], -1)

    def lower_bound(self, q: np.ndarray, level: int, node: np.ndarray) -> np.ndarray:
        """Lower bound of ``D`` from each query row ``q[i]`` to box ``node[i]`` of ``level``."""
        lo, hi = self.lo[level][node], self.hi[level][node]
        dd = np.maximum(np.maximum(lo[:, 0::2] - q[:, 0::2], q[:, 0::2] - hi[:, 0::2]), 0.0)
        w = hi[:, 1::2] - lo[:, 1::2]
        u = np.mod(q[:, 1::2] - lo[:, 1::2], 360.0)
        da = np.where((u <= w) | (w >= 360.0), 0.0, np.minimum(u - w, 360.0 - u)) * self.lam
        da = np.maximum(da, 0.0)
        t = np.sqrt(dd * dd + da * da)
        return t[:, 0] + t[:, 1] + t[:, 2]

    def within(self, s: np.ndarray, r: np.ndarray):
        """Every ``(row, prototype, D)`` with ``D <= r[row]`` (a superset by rounding slack).

        ``s`` are query states, ``r`` finite radii per row. Returns three
        arrays sorted by row.
        """
        s = np.asarray(s, dtype=float)
        slack = 1e-9 * (1.0 + r + np.abs(s[:, 0::2]).max(axis=1, initial=0.0))
        lim = r + slack
        out = list(self._descend(s, lim, np.arange(len(s)), np.zeros(len(s), np.int64), 0))
        if not out:
            e = np.zeros(0, np.int64)
            return e, e, np.zeros(0)
        qi = np.concatenate([o[0] for o in out])
        pi = np.concatenate([o[1] for o in out])
        d = np.concatenate([o[2] for o in out])
        order = np.argsort(qi, kind="stable")
        return qi[order], pi[order], d[order]

    def _descend(self, s, lim, qi, node, level):
        while True:
            keep = self.lower_bound(s[qi], level, node) <= lim[qi]
            qi, node = qi[keep], node[keep]
            if not len(qi):
                return
            if level == self.depth:
                break
            if 2 * len(qi) > _PAIR_BUDGET and qi[0] != qi[-1]:
                cut = np.searchsorted(qi, qi[len(qi) // 2])
                cut = cut if cut > 0 else np.searchsorted(qi, qi[0], side="right")
                yield from self._descend(s, lim, qi[:cut], node[:cut], level)
                yield from self._descend(s, lim, qi[cut:], node[cut:], level)
                return
            qi = np.repeat(qi, 2)
            node = (np.repeat(node, 2) * 2) + np.tile([0, 1], len(node))
            level += 1
        idx = self.leaf_idx[node]
        ok = idx >= 0
        qq = np.broadcast_to(qi[:, None], idx.shape)[ok]
        pp = idx[ok]
        d = cspace.distance(s[qq], self.points[pp], self.lam)
        hit = d <= lim[qq]
        yield qq[hit], pp[hit], d[hit]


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
