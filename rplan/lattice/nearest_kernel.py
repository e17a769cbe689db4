"""Compiled exact range search under ``D``: the candidate sets of :mod:`rplan.lattice.nearest`.

For each query the kernel finds, by depth-first branch and bound over the
boxes of a :class:`rplan.lattice.nearest_bounds.LeafTree`, the distance ``R``
of its nearest prototype (or, with ``two_groups``, of the nearest prototype
whose group differs from the nearest one's group) and then lists every
prototype whose ``D`` is within ``R + margin`` (plus :data:`SLACK`). The box
bound is the exact lower bound of ``D`` (the three sub-space rectangles, the
angle gap the short way round). Rounding in the kernel is far below the
slack, so the list is a superset of the prototypes within the radius that the
caller computes in numpy from the listed candidates; the caller checks this
per row (``searched``) and the selection itself never uses the kernel's
distances. Functions release the GIL, so :func:`candidate_lists` runs chunks
of a large batch on threads.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from rplan.lattice.nearest_bounds import LeafTree

SLACK = 1e-7  # absolute slack (px) between the radius searched and the radius collected
_THREADED = 1024  # batches at least this large are split over threads
_STACK = 256  # depth-first stack (a complete binary tree of depth < 64 needs < 2 * 64)


class KernelTree:
    """Flat arrays of a :class:`LeafTree` for the compiled search (heap-ordered nodes)."""

    def __init__(self, tree, group: np.ndarray) -> None:
        depth = tree.depth
        self.depth = depth
        lo, hi = np.concatenate(tree.lo, axis=0), np.concatenate(tree.hi, axis=0)
        # one row per node, per sub-space: distance [lo, hi], angle arc start and width
        nodes = np.empty((len(lo), 12))
        nodes[:, 0::4], nodes[:, 1::4] = lo[:, 0::2], hi[:, 0::2]
        nodes[:, 2::4], nodes[:, 3::4] = lo[:, 1::2], hi[:, 1::2] - lo[:, 1::2]
        self.nodes = nodes
        self.leaf_start = np.ascontiguousarray(tree.leaf_start, dtype=np.int64)
        self.order = np.ascontiguousarray(tree.perm.astype(np.int64))  # leaf-major prototype order
        self.points = np.ascontiguousarray(tree.points[self.order])
        self.group = np.ascontiguousarray(np.asarray(group, dtype=np.int64)[self.order])
        self.lam = float(tree.lam)


@njit(cache=True, nogil=True, inline="always")
def _box_term(q, nodes, node, lam, j):
    """Sub-space ``j``'s share of the box bound: the 2-D distance to the box's rectangle."""
    qd = q[2 * j]
    dd = nodes[node, 4 * j] - qd
    e = qd - nodes[node, 4 * j + 1]
    if e > dd:
        dd = e
    if dd < 0.0:
        dd = 0.0
    u = q[2 * j + 1] - nodes[node, 4 * j + 2]
    if u < 0.0:
        u += 360.0
    w = nodes[node, 4 * j + 3]
    da = 0.0
    if u > w:  # outside the box's arc: the short way to its nearer end
        da = u - w
        v = 360.0 - u
        if v < da:
            da = v
        da *= lam
    return math.sqrt(dd * dd + da * da)


@njit(cache=True, nogil=True, inline="always")
def box_bound(q, nodes, node, lam, cap):
    """Lower bound of ``D`` from ``q`` (angles in [-180, 180)) to box ``node``; stops once above ``cap``.

    Unrolled, with plain comparisons: numba's float ``min``/``max`` and a
    loop with an early ``break`` cost several times as much here.
    """
    t = _box_term(q, nodes, node, lam, 0)
    if t > cap:
        return t
    t += _box_term(q, nodes, node, lam, 1)
    if t > cap:
        return t
    return t + _box_term(q, nodes, node, lam, 2)


@njit(cache=True, nogil=True, inline="always")
def _term(q, p, k, lam, j):
    dd = q[2 * j] - p[k, 2 * j]
    da = q[2 * j + 1] - p[k, 2 * j + 1]  # in (-360, 360): wrap to (-180, 180]
    if da > 180.0:
        da -= 360.0
    elif da <= -180.0:
        da += 360.0
    da *= lam
    return math.sqrt(dd * dd + da * da)


@njit(cache=True, nogil=True, inline="always")
def _dist(q, p, k, lam, cap):
    """``D`` from ``q`` (angles in [-180, 180)) to prototype ``k``; stops once above ``cap``."""
    t = _term(q, p, k, lam, 0)
    if t > cap:
        return t
    t += _term(q, p, k, lam, 1)
    if t > cap:
        return t
    return t + _term(q, p, k, lam, 2)


@njit(cache=True, nogil=True)
def _grow(a, size):
    b = np.empty(max(size, 2 * len(a)), a.dtype)
    b[:len(a)] = a
    return b


@njit(cache=True, nogil=True)
def _push(buf_k, buf_d, nb, k, d, lim):
    """Append ``(k, d)``; when full, drop what is beyond the (shrunk) radius ``lim``, growing if most is within."""
    if nb == len(buf_k):
        keep = 0
        for t in range(nb):
            if buf_d[t] <= lim:
                buf_k[keep], buf_d[keep] = buf_k[t], buf_d[t]
                keep += 1
        nb = keep
        if 2 * nb > len(buf_k):
            buf_k, buf_d = _grow(buf_k, 0), _grow(buf_d, 0)
    buf_k[nb], buf_d[nb] = k, d
    return buf_k, buf_d, nb + 1


@njit(cache=True, nogil=True)
def _query(q, margin, two_groups, nodes, leaf_start, pts, grp, depth, lam, st_node, st_lb, buf_k, buf_d):
    """Depth-first branch and bound for one query.

    Returns ``(radius, buffers, n, opened, distances)``: every prototype within the radius is in
    the buffers' first ``n``; ``opened`` boxes and ``distances`` evaluated are the search's cost.
    """
    first_leaf = (1 << depth) - 1
    d1, g1, d2 = np.inf, -1, np.inf
    nb, top, opened, dists = 0, 0, 0, 0
    st_node[0], st_lb[0] = 0, 0.0
    while top >= 0:
        node, lbn = st_node[top], st_lb[top]
        top -= 1
        lim = (d2 if two_groups else d1) + margin + SLACK
        if lbn > lim:
            continue
        opened += 1
        if node >= first_leaf:
            for k in range(leaf_start[node - first_leaf], leaf_start[node - first_leaf + 1]):
                dists += 1
                d = _dist(q, pts, k, lam, lim)
                if d > lim:
                    continue
                g = grp[k]
                if g == g1:
                    if d < d1:
                        d1 = d
                elif d < d1:  # a new nearest group: the old one is the nearest other group
                    d2, g1, d1 = d1, g, d
                elif d < d2:
                    d2 = d
                lim = (d2 if two_groups else d1) + margin + SLACK
                buf_k, buf_d, nb = _push(buf_k, buf_d, nb, k, d, lim)
            continue
        a, b = 2 * node + 1, 2 * node + 2
        la, lb = box_bound(q, nodes, a, lam, lim), box_bound(q, nodes, b, lam, lim)
        if la > lb:  # push the farther child first: the nearer is searched first
            a, b, la, lb = b, a, lb, la
        if lb <= lim:
            top += 1
            st_node[top], st_lb[top] = b, lb
        if la <= lim:
            top += 1
            st_node[top], st_lb[top] = a, la
    return (d2 if two_groups else d1) + margin, buf_k, buf_d, nb, opened, dists


@njit(cache=True, nogil=True)
def _search(s, margin, two_groups, nodes, leaf_start, pts, grp, depth, lam):
    """Every row's radius, and the leaf-order positions within it (CSR ``offsets``, ``out``)."""
    n = len(s)
    radius = np.empty(n)
    opened, dists = np.empty(n, np.int64), np.empty(n, np.int64)
    offsets = np.zeros(n + 1, np.int64)
    out = np.empty(max(16, 2 * n), np.int64)
    buf_k, buf_d = np.empty(64, np.int64), np.empty(64)
    st_node, st_lb = np.empty(_STACK, np.int64), np.empty(_STACK)
    q = np.empty(6)
    total = 0
    for i in range(n):
        for j in range(6):
            q[j] = s[i, j]
        for j in range(1, 6, 2):  # angles to [-180, 180): D only sees their differences
            q[j] -= 360.0 * math.floor((q[j] + 180.0) / 360.0)
        r, buf_k, buf_d, nb, opened[i], dists[i] = _query(q, margin, two_groups, nodes, leaf_start, pts, grp,
                                                          depth, lam, st_node, st_lb, buf_k, buf_d)
        radius[i] = r
        if total + nb > len(out):
            out = _grow(out, total + nb)
        for t in range(nb):
            if buf_d[t] <= r + SLACK:
                out[total] = buf_k[t]
                total += 1
        offsets[i + 1] = total
    return radius, offsets, out[:total], opened, dists


def _run(kt: KernelTree, s: np.ndarray, margin: float, two_groups: bool, stats: bool = False):
    radius, offsets, out, opened, dists = _search(s, float(margin), bool(two_groups), kt.nodes, kt.leaf_start,
                                                  kt.points, kt.group, kt.depth, kt.lam)
    if stats:
        return opened, dists
    return radius, np.diff(offsets), kt.order[out]


def search_cost(kt: KernelTree, states: np.ndarray, margin: float = 0.0, two_groups: bool = False):
    """Per row: ``(boxes opened, distances evaluated)`` by the search, one thread (for profiles)."""
    return _run(kt, np.ascontiguousarray(states, dtype=float), margin, two_groups, stats=True)


def candidate_lists(kt: KernelTree, states: np.ndarray, margin: float, two_groups: bool):
    """Per row: the searched radius and every prototype within it.

    Returns ``(searched, rows, prototypes)``: ``searched[i]`` is ``R_i + margin``
    (``R_i`` the nearest distance, or with ``two_groups`` the nearest of
    another group); every prototype whose ``D`` (as numpy computes it) is at
    most ``searched[i]`` appears in a ``(rows, prototypes)`` pair, rows
    ascending. ``R`` is ``inf`` (so every prototype is listed) when there is no
    other group.
    """
    s = np.ascontiguousarray(states, dtype=float)
    n = len(s)
    threads = min(len(os.sched_getaffinity(0)), max(1, n // (_THREADED // 2)))
    if threads <= 1:
        radius, count, proto = _run(kt, s, margin, two_groups)
    else:
        cuts = np.linspace(0, n, threads + 1).astype(np.int64)
        with ThreadPoolExecutor(threads) as ex:
            parts = list(ex.map(lambda ab: _run(kt, s[ab[0]:ab[1]], margin, two_groups), zip(cuts[:-1], cuts[1:])))
        radius = np.concatenate([p[0] for p in parts])
        count = np.concatenate([p[1] for p in parts])
        proto = np.concatenate([p[2] for p in parts])
    rows = np.repeat(np.arange(n, dtype=np.int64), count)
    return radius + 0.5 * SLACK, rows, proto


def warm() -> None:
    """Compile the kernel into numba's on-disk cache (``make`` runs this once after installing)."""
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(0, 100, 64), rng.uniform(-180, 180, 64)] * 3)
    kt = KernelTree(LeafTree(pts, 0.5), np.arange(64) % 4)
    candidate_lists(kt, pts[:4], 0.0, True)


@njit(cache=True, nogil=True)
def nearest_other(s, lam):
    """``(n,)`` per row of ``s`` ``(n, 6)`` (angles in (-180, 180]) the least ``D`` to another row (inf for a
    lone row; NaN if any of its distances is NaN, as numpy's ``min``): rule (c)'s covering radius. Each pair is
    :func:`_dist`'s, the float operations of :func:`rplan.lattice.cspace.distance` in its order (no fast-math),
    so each distance, and the least of them, is numpy's to the bit without a pairwise matrix."""
    n = s.shape[0]
    out = np.full(n, np.inf)
    for i in range(n):
        best = np.inf
        for j in range(n):
            if j == i:
                continue
            d = _dist(s[i], s, j, lam, np.inf)
            if d < best or d != d:
                best = d
                if d != d:
                    break
        out[i] = best
    return out
