"""Exact nearest neighbours under the project's distance ``D`` on the angle torus.

``D`` is a sum of three 2-D Euclidean norms of ``(dd, lambda * wrap(da))``.
:class:`FilterIndex` answers "which prototype is nearest, and which nearest
prototype of another group (the runner-up)?" with a priority tie-break. The
candidates come from the compiled branch and bound of
:mod:`rplan.lattice.nearest_kernel` (boxes, exact lower bounds of ``D``): for
each row, every prototype within a margin of its nearest (or nearest other
group). Their distances are then computed here in numpy, so the kernel's own
rounding never decides anything, and each row checks that its candidates
cover the radius the selection needs (else it gets every prototype).

Where a result depends on the order of candidates (a tie in distance *and*
priority), :meth:`FilterIndex.query` recomputes the row with the original
algorithm (torus KD-tree, ``k0`` nearest, ball or brute force) so that results
match it bit for bit. Verified against brute force in the tests.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from rplan.lattice import cspace
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.nearest_bounds import LeafTree, dedupe_keep, pad_blocks
from rplan.lattice.nearest_kernel import KernelTree, candidate_lists

DIST_BOX = float(2**24)  # period of the (non-periodic) distance axes: far beyond any state
_CHUNK = 1 << 15
_BUDGET = 1 << 21  # candidate (row, prototype) pairs held at once
_LEAF = 8  # prototypes per leaf box of the compiled search
_BRUTE_ONE = 4096  # prototypes up to which one state's best is found by brute force (quicker than the kernel)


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
            keep = dedupe_keep(points, priority, group)
            self.orig_index = keep
            points, priority, group = points[keep], priority[keep], group[keep]
        self.points = points
        self.priority = priority
        self.group = group
        self.angle_weight = float(angle_weight)
        self.k0 = int(k0)
        self.tie_tolerance = float(tie_tolerance)
        self.m = len(self.points)
        self._tree = None
        self._kernel = None

    @property
    def tree(self) -> cKDTree | None:
        """KD-tree of the torus embedding (periodic angle axes), built on first use."""
        if self._tree is None and self.m:
            box = np.tile([DIST_BOX, 360.0 * self.angle_weight], 3)
            self._tree = cKDTree(embed(self.points, self.angle_weight), boxsize=box)
        return self._tree

    # --- fast path: the compiled branch and bound of :mod:`rplan.lattice.nearest_kernel`
    @property
    def kernel(self) -> KernelTree:
        """Flat box tree for the compiled search, built on first use."""
        if self._kernel is None:
            self._kernel = KernelTree(LeafTree(self.points, self.angle_weight, leaf_size=_LEAF), self.group)
        return self._kernel

    def candidates(self, states: np.ndarray, radius, margin: float = 0.0, runner_up: bool = False):
        """Exact candidate sets, block by block.

        ``radius(d, idx)`` gets the exact distances ``d`` (rows x K, ``inf`` for
        padding) of the current candidates and their indices and returns per
        row the radius that must be covered. Yields ``(rows, idx, d)`` blocks
        in which every prototype with ``D <= radius`` of its row is among the
        candidates (``idx`` is ``-1`` for padding). The compiled search lists
        every prototype within ``margin`` of the nearest one (``runner_up``:
        of the nearest one of another group); a row whose ``radius`` reaches
        beyond that gets every prototype.
        """
        s = np.asarray(states, dtype=float)
        n = len(s)
        if self.m == 0 or n == 0:
            return
        for lo in range(0, n, _CHUNK):
            pb = np.arange(lo, min(n, lo + _CHUNK))
            searched, qi, pi = candidate_lists(self.kernel, s[pb], margin, runner_up)
            d = cspace.distance(s[pb][qi], self.points[pi], self.angle_weight)
            for pos, idx, dd in pad_blocks(len(pb), qi, pi, d):
                ok = radius(dd, idx) <= searched[pos]
                if ok.any():
                    yield pb[pos[ok]], idx[ok], dd[ok]
                if not ok.all():
                    yield from self._all_blocks(s, pb[pos[~ok]])

    def _all_blocks(self, s, rows):
        """Every prototype is a candidate of ``rows``."""
        step = max(1, _BUDGET // self.m)
        for lo in range(0, len(rows), step):
            rr = rows[lo:lo + step]
            idx = np.broadcast_to(np.arange(self.m), (len(rr), self.m))
            yield rr, np.ascontiguousarray(idx), cspace.distance(s[rr][:, None, :], self.points[idx], self.angle_weight)

    # --- reference path (the original algorithm), for exact ties ----------
    def _legacy_candidates(self, s: np.ndarray, radius):
        """Candidates as the original K-nearest (torus KD-tree) + ball / brute force search.

        Used for the rows whose result depends on the order of equally good
        candidates, so that those rows get the original answer bit for bit.
        """
        x = embed(s, self.angle_weight)
        k = min(self.k0, self.m)
        for lo in range(0, len(s), _CHUNK):
            pb = np.arange(lo, min(len(s), lo + _CHUNK))
            e, idx = self.tree.query(x[pb], k=k, workers=-1)
            if k == 1:
                e, idx = e[:, None], idx[:, None]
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
                yield from self._legacy_ball(s, x, rest, r)

    def _legacy_ball(self, s, x, rows, r):
        """Exact candidates by a ball query at each row's needed radius (``E <= D``)."""
        rq = np.where(np.isfinite(r), r, 0.0) * (1 + 1e-12) + 1e-12
        fin = np.isfinite(r)
        if fin.any():  # huge balls (far-off states): brute force beats building long lists
            cnt = np.zeros(len(r), dtype=np.int64)
            cnt[fin] = self.tree.query_ball_point(x[rows[fin]], rq[fin], workers=-1, return_length=True)
            fin &= cnt <= max(64, self.m // 8)
        if (~fin).any():  # unbounded radius or huge ball: every prototype is a candidate
            yield from self._all_blocks(s, rows[~fin])
        rows, rq = rows[fin], rq[fin]
        if not rows.size:
            return
        lists = self.tree.query_ball_point(x[rows], rq, workers=-1, return_sorted=False)
        lens = np.fromiter((len(v) for v in lists), dtype=np.int64, count=len(lists))
        flat = np.concatenate([np.asarray(v, dtype=np.int64) for v in lists]) if lens.sum() else np.zeros(0, np.int64)
        qi = np.repeat(np.arange(len(rows)), lens)
        d = cspace.distance(s[rows][qi], self.points[flat], self.angle_weight)
        for pos, idx, dd in pad_blocks(len(rows), qi, flat, d):
            yield rows[pos], idx, dd

    # --- selection ---------------------------------------------------------
    def _pick(self, d, idx, runner_up):
        g = np.where(idx >= 0, self.group[np.maximum(idx, 0)], -1)
        p = np.where(idx >= 0, self.priority[np.maximum(idx, 0)], 0)
        return best_two(d, g, None, self.tie_tolerance, runner_up, priority=p, index=idx)

    def _order_dependent(self, d, idx, bi, ri, runner_up):
        """Rows whose winner (or runner-up) ties another candidate in distance and priority.

        Only there does the answer depend on the order of the candidates, so
        only there can the fast path differ from the original algorithm.
        """
        tol = self.tie_tolerance
        valid = (idx >= 0) & np.isfinite(d)
        ic = np.maximum(idx, 0)
        p = self.priority[ic]
        dv = np.where(valid, d, np.inf)
        near = valid & (dv <= dv.min(axis=1)[:, None] + tol)
        out = (bi >= 0) & ((near & (p == self.priority[np.maximum(bi, 0)][:, None])).sum(axis=1) > 1)
        if runner_up:
            other = valid & (self.group[ic] != self.group[np.maximum(bi, 0)][:, None])
            d2 = np.where(other, dv, np.inf)
            near2 = other & (d2 <= d2.min(axis=1)[:, None] + tol)
            out |= (ri >= 0) & ((near2 & (p == self.priority[np.maximum(ri, 0)][:, None])).sum(axis=1) > 1)
        return out

    def _query_one(self, s: np.ndarray):
        """:meth:`query` of one state, best only, by brute force over the (few) prototypes: the same
        distances and the same rule (:func:`best_two`); ``None`` where the answer depends on the
        order of candidates (the caller's general path decides)."""
        d = cspace.distance(s, self.points, self.angle_weight)
        near = d <= d.min() + self.tie_tolerance
        p = np.where(near, self.priority, np.iinfo(np.int64).max)
        j = int(np.argmin(p))
        if not np.isfinite(d[j]) or np.count_nonzero(p == p[j]) > 1:
            return None
        e = np.full(1, -1, dtype=np.int64)
        return np.array([self.orig_index[j]]), d[j:j + 1].copy(), e, np.full(1, np.inf)

    def query(self, states: np.ndarray, runner_up: bool = False):
        """Best (and optionally runner-up group) per row.

        Returns ``(best_idx, best_d, ru_idx, ru_d)`` with ``ru_*`` = -1 / inf
        when there is no other group (or ``runner_up`` is False).
        """
        s = np.asarray(states, dtype=float)
        n = len(s)
        if n == 1 and not runner_up and 0 < self.m <= _BRUTE_ONE and np.all(np.abs(s[0, 1::2]) <= 180.0):
            # one decision of an agent: no search (angles as features give them; outside, the kernel's answer)
            one = self._query_one(s[0])
            if one is not None:
                return one
        best, bestd = np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
        ru, rud = np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
        tol = self.tie_tolerance
        redo = np.zeros(n, bool)

        def radius(d, idx):
            _, bd, _, rd, _, _ = self._pick(d, idx, runner_up)
            # the runner-up must be among the candidates too (inf: look further)
            return np.where(np.isfinite(rd), rd, np.inf) + tol if runner_up else bd + tol

        def take(rows, idx, d, check):
            _, bd, _, rd, bi, ri = self._pick(d, idx, runner_up)
            best[rows], bestd[rows] = bi, bd
            if runner_up:
                ru[rows], rud[rows] = ri, rd
            if check:
                redo[rows] = self._order_dependent(d, idx, bi, ri, runner_up)

        if self.m and n:
            for rows, idx, d in self.candidates(s, radius, tol, runner_up):
                take(rows, idx, d, True)
        if redo.any():
            sub = np.flatnonzero(redo)
            for rows, idx, d in self._legacy_candidates(s[sub], radius):
                take(sub[rows], idx, d, False)
        # back to the caller's prototype numbering
        if self.m:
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
