"""Exact nearest neighbours under the project's distance ``D`` on the angle torus.

``D`` is a sum of three 2-D Euclidean norms, so with ``E`` the Euclidean norm
of the 6-vector ``(dd, lambda*wrap(da), ...)``, ``E <= D <= sqrt(3) * E``.
``E`` is exactly the Euclidean metric of the embedding
``(d, lambda * (a mod 360))`` on a torus with period ``360 * lambda`` in the
angle axes, which :class:`scipy.spatial.cKDTree` supports (``boxsize``). For
each query we take the ``K`` nearest prototypes under ``E``, compute their
exact ``D`` and keep the best; any prototype not among them has
``D >= E >= E_K``, so the answer is exact whenever ``E_K`` exceeds the best
``D`` (plus the tie tolerance). Rows where it does not are re-queried with
``4K`` candidates until it does (or every prototype is a candidate). The
result is verified against brute force in the tests.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from rplan.lattice import cspace
from rplan.lattice.cspace import STATE_COLUMNS

DIST_BOX = float(2**24)  # period of the (non-periodic) distance axes: far beyond any state
_CHUNK = 1 << 15
_BUDGET = 1 << 21  # candidate (row, prototype) pairs held at once


def embed(states: np.ndarray, angle_weight: float) -> np.ndarray:
    """Torus embedding ``(d, lambda * (a mod 360), ...)``: Euclidean there is ``E``."""
    s = np.asarray(states, dtype=float)
    x = np.empty(s.shape, dtype=float)
    x[..., 0::2] = s[..., 0::2]
    x[..., 1::2] = np.mod(s[..., 1::2], 360.0) * angle_weight
    # mod can return exactly 360.0 for tiny negative inputs; keep it in [0, L)
    x[..., 1::2] = np.where(x[..., 1::2] >= 360.0 * angle_weight, 0.0, x[..., 1::2])
    return x


def check_states(states) -> np.ndarray:
    s = np.asarray(states, dtype=float)
    if s.ndim == 1:
        s = s[None, :]
    if s.ndim != 2 or s.shape[1] != len(STATE_COLUMNS):
        raise ValueError(f"states must have shape (n, {len(STATE_COLUMNS)}), got {s.shape}")
    if not np.isfinite(s).all():
        raise ValueError("states must be finite")
    d = s[:, 0::2]
    if np.any(d < 0) or np.any(d >= DIST_BOX):
        raise ValueError(f"state distances must be in [0, {DIST_BOX:g})")
    return s


class FilterIndex:
    """Exact nearest prototypes under ``D`` with a priority tie-break.

    ``priority`` orders equally distant prototypes (lower wins); ``group``
    (e.g. the DBM) lets :meth:`query` also return the nearest prototype of a
    *different* group (the runner-up).
    """

    def __init__(self, points: np.ndarray, priority: np.ndarray, group: np.ndarray, angle_weight: float,
                 k0: int = 8, tie_tolerance: float = 1e-9, dedupe: bool = False) -> None:
        points = np.asarray(points, dtype=float)
        priority = np.asarray(priority, dtype=np.int64)
        group = np.asarray(group, dtype=np.int64)
        self.orig_index = np.arange(len(points))
        if dedupe and len(points):
            # identical states: only the two best distinct groups can ever be
            # chosen (best, runner-up), so drop the rest (fewer exact ties)
            _, key = np.unique(points, axis=0, return_inverse=True)
            key = key.ravel()
            order = np.lexsort((priority, key))
            k_s, g_s = key[order], group[order]
            new_key = np.ones(len(order), bool)
            new_key[1:] = k_s[1:] != k_s[:-1]
            first_g = g_s[np.maximum.accumulate(np.where(new_key, np.arange(len(order)), 0))]
            # keep the first row of each key and the first row of another group
            other = g_s != first_g
            grp_start = np.maximum.accumulate(np.where(new_key, np.arange(len(order)), 0))
            first_other = np.zeros(len(order), bool)
            if other.any():
                oi = np.flatnonzero(other)
                _, fo = np.unique(grp_start[oi], return_index=True)
                first_other[oi[fo]] = True
            keep = np.sort(order[new_key | first_other])
            self.orig_index = keep
            points, priority, group = points[keep], priority[keep], group[keep]
        self.points = points
        self.priority = priority
        self.group = group
        self.angle_weight = float(angle_weight)
        self.k0 = int(k0)
        self.tie_tolerance = float(tie_tolerance)
        m = len(self.points)
        self.m = m
        if m:
            box = np.tile([DIST_BOX, 360.0 * self.angle_weight], 3)
            self.tree = cKDTree(embed(self.points, self.angle_weight), boxsize=box)
        else:
            self.tree = None

    def _candidates(self, x: np.ndarray, k: int):
        e, i = self.tree.query(x, k=k, workers=-1)
        if k == 1:
            e, i = e[:, None], i[:, None]
        return e, i

    def candidates(self, states: np.ndarray, radius):
        """Exact candidate sets, block by block.

        ``radius(d, idx)`` gets the exact distances ``d`` (rows x K, ``inf`` for
        padding) of the current candidates and their indices and returns per
        row the radius that must be covered. Yields ``(rows, idx, d)`` blocks
        in which every prototype with ``D <= radius`` of its row is among the
        candidates (``idx`` is ``-1`` for padding).
        """
        s = np.asarray(states, dtype=float)
        n = len(s)
        if self.m == 0 or n == 0:
            return
        x = embed(s, self.angle_weight)
        k = min(self.k0, self.m)
        for lo in range(0, n, _CHUNK):
            pb = np.arange(lo, min(n, lo + _CHUNK))
            e, idx = self._candidates(x[pb], k)
            valid = idx < self.m
            idxc = np.where(valid, idx, 0)
            d = cspace.distance(s[pb][:, None, :], self.points[idxc], self.angle_weight)
            d = np.where(valid, d, np.inf)
            idxv = np.where(valid, idx, -1)
            need = radius(d, idxv)
            done = (e[:, -1] > need) if k < self.m else np.ones(len(pb), bool)
            if done.any():
                yield pb[done], idxv[done], d[done]
            rest, r = pb[~done], need[~done]
            if rest.size:
                yield from self._ball(s, x, rest, r)

    def _ball(self, s, x, rows, r):
        """Exact candidates by a ball query at each row's needed radius (``E <= D``)."""
        rq = np.where(np.isfinite(r), r, 0.0) * (1 + 1e-12) + 1e-12
        fin = np.isfinite(r)
        if fin.any():  # huge balls (far-off states): brute force beats building long lists
            cnt = np.zeros(len(r), dtype=np.int64)
            cnt[fin] = self.tree.query_ball_point(x[rows[fin]], rq[fin], workers=-1, return_length=True)
            fin &= cnt <= max(64, self.m // 8)
        if (~fin).any():  # unbounded radius or huge ball: every prototype is a candidate
            allrows = rows[~fin]
            step = max(1, _BUDGET // self.m)
            for lo in range(0, len(allrows), step):
                rr = allrows[lo:lo + step]
                idx = np.broadcast_to(np.arange(self.m), (len(rr), self.m))
                yield rr, np.ascontiguousarray(idx), cspace.distance(s[rr][:, None, :], self.points[idx], self.angle_weight)
        rows, rq = rows[fin], rq[fin]
        if not rows.size:
            return
        lists = self.tree.query_ball_point(x[rows], rq, workers=-1, return_sorted=False)
        lens = np.fromiter((len(v) for v in lists), dtype=np.int64, count=len(lists))
        lo = 0
        while lo < len(rows):
            # rows of this block hold at most _BUDGET padded entries
            hi = lo + 1
            kmax = int(lens[lo])
            while hi < len(rows) and max(kmax, lens[hi]) * (hi + 1 - lo) <= _BUDGET:
                kmax = max(kmax, int(lens[hi]))
                hi += 1
            kmax = max(kmax, 1)
            ln = lens[lo:hi]
            flat = np.concatenate([np.asarray(v, dtype=np.int64) for v in lists[lo:hi]]) if ln.sum() else np.zeros(0, np.int64)
            rid = np.repeat(np.arange(hi - lo), ln)
            col = np.arange(len(flat)) - np.repeat(np.cumsum(ln) - ln, ln)
            idx = np.full((hi - lo, kmax), -1, dtype=np.int64)
            idx[rid, col] = flat
            d = np.full((hi - lo, kmax), np.inf)
            d[rid, col] = cspace.distance(s[rows[lo:hi]][rid], self.points[flat], self.angle_weight)
            yield rows[lo:hi], idx, d
            lo = hi

    def query(self, states: np.ndarray, runner_up: bool = False):
        """Best (and optionally runner-up group) per row.

        Returns ``(best_idx, best_d, ru_idx, ru_d)`` with ``ru_*`` = -1 / inf
        when there is no other group (or ``runner_up`` is False).
        """
        n = len(states)
        best = np.full(n, -1, dtype=np.int64)
        bestd = np.full(n, np.inf)
        ru = np.full(n, -1, dtype=np.int64)
        rud = np.full(n, np.inf)
        tol = self.tie_tolerance
        pri_all = self.priority
        grp_all = self.group

        def pick(d, idx):
            g = np.where(idx >= 0, grp_all[np.maximum(idx, 0)], -1)
            p = np.where(idx >= 0, pri_all[np.maximum(idx, 0)], 0)
            return best_two(d, g, None, tol, runner_up, priority=p, index=idx)

        def radius(d, idx):
            _, bd, _, rd, _, _ = pick(d, idx)
            # the runner-up must be among the candidates too (inf: look further)
            return np.where(np.isfinite(rd), rd, np.inf) + tol if runner_up else bd + tol

        for rows, idx, d in self.candidates(states, radius):
            _, bd, _, rd, bi, ri = pick(d, idx)
            best[rows], bestd[rows] = bi, bd
            if runner_up:
                ru[rows], rud[rows] = ri, rd
        # back to the caller's prototype numbering
        best = np.where(best >= 0, self.orig_index[np.maximum(best, 0)], -1)
        ru = np.where(ru >= 0, self.orig_index[np.maximum(ru, 0)], -1)
        return best, bestd, ru, rud


def best_two(cand_d, cand_g, rank, tol, runner_up, priority=None, index=None):
    """Best and runner-up group per row from candidate columns.

    ``cand_d`` distances, ``cand_g`` groups (-1: no candidate); ties within
    ``tol`` go to the lower ``priority`` (default ``rank[group]``). Returns
    ``(best_group, best_d, ru_group, ru_d, best_index, ru_index)`` where the
    indices are ``index`` entries (or column numbers) of the winners.
    """
    n = len(cand_d)
    big = np.iinfo(np.int64).max
    valid = (cand_g >= 0) & np.isfinite(cand_d)
    gsafe = np.where(valid, cand_g, 0)
    if priority is None:
        priority = rank[gsafe]
    if index is None:
        index = np.broadcast_to(np.arange(cand_d.shape[1]), cand_d.shape)
    d = np.where(valid, cand_d, np.inf)
    dmin = d.min(axis=1) if d.shape[1] else np.full(n, np.inf)
    r = np.arange(n)
    if d.shape[1] == 0:
        e = np.full(n, -1, np.int64)
        return e, np.full(n, np.inf), e, np.full(n, np.inf), e, e
    pri = np.where(valid & (d <= dmin[:, None] + tol), priority, big)
    j = np.argmin(pri, axis=1)
    ok = np.isfinite(dmin)
    bg = np.where(ok, gsafe[r, j], -1)
    bd = np.where(ok, d[r, j], np.inf)
    bi = np.where(ok, index[r, j], -1)
    rg = np.full(n, -1, np.int64)
    rd = np.full(n, np.inf)
    ri = np.full(n, -1, np.int64)
    if runner_up:
        other = valid & (gsafe != bg[:, None])
        d2 = np.where(other, d, np.inf)
        d2min = d2.min(axis=1)
        pri2 = np.where(other & (d2 <= d2min[:, None] + tol), priority, big)
        j2 = np.argmin(pri2, axis=1)
        ok2 = np.isfinite(d2min)
        rg = np.where(ok2, gsafe[r, j2], -1)
        rd = np.where(ok2, d2[r, j2], np.inf)
        ri = np.where(ok2, index[r, j2], -1)
    return bg, bd, rg, rd, bi, ri
