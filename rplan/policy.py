"""Action selection with a BM-tree plan (the paper's section 3.4, eq. 2).

:class:`FilterPolicy` picks, for a perceived 6-D state, the DBM whose
perception filter holds the state nearest under the project's distance
``D`` (:func:`rplan.cspace.distance`, wrap-aware and lambda-weighted), across
all SBMs; ties (within ``tie_tolerance``) go to the lower SBM, then the lower
DBM. Its behaviour is executed.

Exact nearest neighbour under ``D`` fast
----------------------------------------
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

Online mode (the paper: "the current state is added to the chosen filter")
adds each perceived state to the chosen DBM's filter, up to ``online_cap``
states per filter; it only changes the policy object's own copy, never the
plan it was fitted on (:meth:`FilterPolicy.to_plan` makes a new plan version
on request).

:class:`ContextPolicy` is stateful: it remembers the SBM it is working in and,
among the filters within a small margin of the nearest one, prefers the next
lower SBM (where a run of the current SBM ends), then the current one (the
BM tree's order). No memoryless table can do that.

Identical prototypes are de-duplicated in the memoryless index (only the two
best DBMs of an identical state can ever be chosen or be runner-up), which
keeps exact ties on lattice states from defeating the ``K``-candidate check.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from . import cspace
from .cspace import STATE_COLUMNS

_DIST_BOX = float(2**24)  # period of the (non-periodic) distance axes: far beyond any state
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


def _check_states(states) -> np.ndarray:
    s = np.asarray(states, dtype=float)
    if s.ndim == 1:
        s = s[None, :]
    if s.ndim != 2 or s.shape[1] != len(STATE_COLUMNS):
        raise ValueError(f"states must have shape (n, {len(STATE_COLUMNS)}), got {s.shape}")
    if not np.isfinite(s).all():
        raise ValueError("states must be finite")
    d = s[:, 0::2]
    if np.any(d < 0) or np.any(d >= _DIST_BOX):
        raise ValueError(f"state distances must be in [0, {_DIST_BOX:g})")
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
            box = np.tile([_DIST_BOX, 360.0 * self.angle_weight], 3)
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
            return _best_two(d, g, None, tol, runner_up, priority=p, index=idx)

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


@dataclass(frozen=True)
class Selection:
    """One action selection (:meth:`FilterPolicy.select`)."""

    sbm: int
    dbm: int
    behaviour: str
    behaviour_code: int
    distance: float
    runner_up: dict | None  # {"sbm", "dbm", "behaviour", "distance"} of the nearest other DBM


@dataclass(frozen=True)
class PolicyParams:
    """Parameters of :class:`FilterPolicy`.

    online
        Add each perceived state to the chosen filter (the paper's 3.4).
    online_cap
        Most states a filter may hold in online mode (prototypes included);
        a full filter takes no more. Bounds memory and query time.
    k_candidates
        First number of Euclidean candidates per query (grown x4 where needed;
        exactness does not depend on it, speed does).
    tie_tolerance
        Distances within this are ties (lower SBM, then lower DBM, wins).
    rebuild_every
        Online additions are searched brute force until this many accumulate,
        then merged into the KD-tree.
    """

    online: bool = False
    online_cap: int = 64
    k_candidates: int = 8
    tie_tolerance: float = 1e-9
    rebuild_every: int = 256

    def __post_init__(self) -> None:
        if self.online_cap < 1:
            raise ValueError("online_cap must be >= 1")
        if self.k_candidates < 1:
            raise ValueError("k_candidates must be >= 1")
        if not self.tie_tolerance >= 0:
            raise ValueError("tie_tolerance must be >= 0")


def _plan_arrays(plan) -> dict:
    """Prototype arrays from a :class:`rplan.plan.Plan` (or a duck-typed one)."""
    protos = plan.prototypes
    dbms = plan.dbms
    key = dbms.set_index(["sbm", "dbm"])
    gidx = pd.Series(np.arange(len(dbms)), index=key.index)
    pi = gidx.loc[list(zip(protos.sbm, protos.dbm))].to_numpy(np.int64)
    return {
        "states": protos[list(STATE_COLUMNS)].to_numpy(float),
        "dbm_index": pi,
        "dbm_sbm": dbms.sbm.to_numpy(np.int64),
        "dbm_dbm": dbms.dbm.to_numpy(np.int64),
        "dbm_behaviour": dbms.behaviour_code.to_numpy(np.int64),
        "angle_weight": float(plan.angle_weight),
    }


class FilterPolicy:
    """Nearest-filter action selection over a plan (memoryless unless online).

    scikit-learn conventions: ``fit(plan)`` returns ``self``; fitted
    attributes end in ``_`` (``prototypes_``, ``prototype_dbm_``,
    ``dbm_sbm_``, ``dbm_dbm_``, ``dbm_behaviour_``, ``angle_weight_``,
    ``classes_``, ``n_features_in_``). Picklable (the KD-tree is rebuilt on
    unpickling).
    """

    stateful = False

    def __init__(self, params: PolicyParams = PolicyParams()) -> None:
        self.params = params

    # --- fitting -------------------------------------------------------
    def fit(self, plan, y=None) -> "FilterPolicy":
        a = _plan_arrays(plan)
        self.plan_id_ = getattr(plan, "plan_id", None)
        self.angle_weight_ = a["angle_weight"]
        self.dbm_sbm_ = a["dbm_sbm"].copy()
        self.dbm_dbm_ = a["dbm_dbm"].copy()
        self.dbm_behaviour_ = a["dbm_behaviour"].copy()
        # priority: DBM order by (sbm, dbm) -> lower SBM wins ties
        order = np.lexsort((self.dbm_dbm_, self.dbm_sbm_))
        rank = np.empty(len(order), dtype=np.int64)
        rank[order] = np.arange(len(order))
        self.dbm_rank_ = rank
        self.prototypes_ = a["states"].copy()
        self.prototype_dbm_ = a["dbm_index"].copy()
        self.classes_ = np.arange(3)
        self.n_features_in_ = len(STATE_COLUMNS)
        self.filter_size_ = np.bincount(self.prototype_dbm_, minlength=len(self.dbm_sbm_)).astype(np.int64)
        self.n_online_added_ = 0
        self._buffer_states: list[np.ndarray] = []
        self._buffer_dbm: list[int] = []
        self._build()
        return self

    def _build(self) -> None:
        self._index = FilterIndex(self.prototypes_, self.dbm_rank_[self.prototype_dbm_], self.prototype_dbm_,
                                  self.angle_weight_, self.params.k_candidates, self.params.tie_tolerance, dedupe=True)
        self._full_index = None  # every prototype (ContextPolicy needs all tied ones), built on demand

    def full_index(self) -> "FilterIndex":
        if self._full_index is None:
            self._full_index = FilterIndex(self.prototypes_, self.dbm_rank_[self.prototype_dbm_], self.prototype_dbm_,
                                           self.angle_weight_, self.params.k_candidates, self.params.tie_tolerance)
        return self._full_index

    def __getstate__(self):
        d = self.__dict__.copy()
        d.pop("_index", None)
        d.pop("_full_index", None)
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        if hasattr(self, "prototypes_"):
            self._build()

    def _check_fitted(self) -> None:
        if not hasattr(self, "prototypes_"):
            raise RuntimeError("policy is not fitted: call fit(plan) first")

    # --- selection -----------------------------------------------------
    def _flush_buffer(self, force: bool = False) -> None:
        if self._buffer_states and (force or len(self._buffer_states) >= self.params.rebuild_every):
            self.prototypes_ = np.concatenate([self.prototypes_, np.asarray(self._buffer_states)])
            self.prototype_dbm_ = np.concatenate([self.prototype_dbm_, np.asarray(self._buffer_dbm, np.int64)])
            self._buffer_states, self._buffer_dbm = [], []
            self._build()

    def _select_idx(self, s: np.ndarray, runner_up: bool):
        """(best dbm, distance, runner-up dbm, runner-up distance) per row."""
        self._flush_buffer()
        bi, bd, ri, rd = self._index.query(s, runner_up)
        bdbm = np.where(bi >= 0, self.prototype_dbm_[np.maximum(bi, 0)], -1)
        rdbm = np.where(ri >= 0, self.prototype_dbm_[np.maximum(ri, 0)], -1)
        if self._buffer_states:  # brute force over the (small) online buffer
            buf = np.asarray(self._buffer_states)
            bdb = np.asarray(self._buffer_dbm, np.int64)
            d = cspace.pairwise_distance(s, buf, self.angle_weight_)
            tol = self.params.tie_tolerance
            cand_d = np.concatenate([bd[:, None], d], axis=1)
            cand_g = np.concatenate([bdbm[:, None], np.broadcast_to(bdb, d.shape)], axis=1)
            if runner_up:
                cand_d = np.concatenate([cand_d, rd[:, None]], axis=1)
                cand_g = np.concatenate([cand_g, rdbm[:, None]], axis=1)
            bdbm, bd, rdbm, rd, _, _ = _best_two(cand_d, cand_g, self.dbm_rank_, tol, runner_up)
        return bdbm, bd, rdbm, rd

    def _learn(self, s: np.ndarray, dbm: np.ndarray, dist: np.ndarray) -> None:
        """Online mode: each state joins its chosen filter (cap, no duplicates)."""
        cap = self.params.online_cap
        for state, g, d in zip(s, dbm, dist):
            if g < 0 or d <= self.params.tie_tolerance or self.filter_size_[g] >= cap:
                continue
            self._buffer_states.append(np.array(state, dtype=float))
            self._buffer_dbm.append(int(g))
            self.filter_size_[g] += 1
            self.n_online_added_ += 1

    def select_many(self, states, runner_up: bool = False) -> dict[str, np.ndarray]:
        """Vectorised selection: dict of arrays ``sbm, dbm, dbm_index, behaviour,
        distance`` (+ ``runner_up_sbm, runner_up_dbm, runner_up_behaviour,
        runner_up_distance`` when asked; -1 / inf when there is no other DBM).

        In online mode the states are then added to their chosen filters
        (batch-synchronous: states of one call do not see each other).
        """
        self._check_fitted()
        s = _check_states(states)
        g, d, rg, rdist = self._select_idx(s, runner_up)
        out = {
            "sbm": self.dbm_sbm_[g], "dbm": self.dbm_dbm_[g], "dbm_index": g,
            "behaviour": self.dbm_behaviour_[g], "distance": d,
        }
        if runner_up:
            ok = rg >= 0
            rgc = np.maximum(rg, 0)
            out.update({
                "runner_up_sbm": np.where(ok, self.dbm_sbm_[rgc], -1),
                "runner_up_dbm": np.where(ok, self.dbm_dbm_[rgc], -1),
                "runner_up_behaviour": np.where(ok, self.dbm_behaviour_[rgc], -1),
                "runner_up_distance": rdist,
            })
        if self.params.online:
            self._learn(s, g, d)
        return out

    def kneighbors(self, states) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(sbm, dbm, distance)`` arrays of the chosen filter per state."""
        r = self.select_many(states)
        return r["sbm"], r["dbm"], r["distance"]

    def predict(self, states) -> np.ndarray:
        """Behaviour codes (0 forward, 1 turn_left, 2 turn_right) per state."""
        return self.select_many(states)["behaviour"].astype(np.int64)

    def select(self, state) -> Selection:
        """The chosen DBM for one state, with the runner-up (nearest other DBM)."""
        from .world import BEHAVIOURS

        r = self.select_many(np.asarray(state, float).reshape(1, -1), runner_up=True)
        ru = None
        if r["runner_up_dbm"][0] >= 0:
            ru = {"sbm": int(r["runner_up_sbm"][0]), "dbm": int(r["runner_up_dbm"][0]),
                  "behaviour": BEHAVIOURS[int(r["runner_up_behaviour"][0])],
                  "distance": float(r["runner_up_distance"][0])}
        b = int(r["behaviour"][0])
        return Selection(int(r["sbm"][0]), int(r["dbm"][0]), BEHAVIOURS[b], b, float(r["distance"][0]), ru)

    # --- stateful interface (trivial for a memoryless policy) -----------
    def reset(self) -> None:
        """Start a new episode (no episode state in a memoryless policy)."""

    def step(self, state) -> tuple[int, dict]:
        r = self.select_many(np.asarray(state, float).reshape(1, -1))
        return int(r["behaviour"][0]), {"sbm": int(r["sbm"][0]), "dbm": int(r["dbm"][0]),
                                        "distance": float(r["distance"][0])}

    # --- online results -> a new plan version ----------------------------
    def filters_table(self) -> pd.DataFrame:
        """Current filter states (prototypes plus online additions)."""
        self._check_fitted()
        self._flush_buffer(force=True)
        df = pd.DataFrame(self.prototypes_, columns=list(STATE_COLUMNS))
        df.insert(0, "sbm", self.dbm_sbm_[self.prototype_dbm_])
        df.insert(1, "dbm", self.dbm_dbm_[self.prototype_dbm_])
        return df

    def to_plan(self, plan, provenance: dict | None = None):
        """A new plan version whose filters include the online additions.

        ``plan`` is the plan this policy was fitted on (it is not modified).
        """
        from .plan import Plan

        if getattr(plan, "plan_id", None) != self.plan_id_:
            raise ValueError("to_plan needs the plan this policy was fitted on")
        filt = self.filters_table()
        sbm_dbm = plan.dbms[["sbm", "dbm"]]
        protos = filt.copy()
        protos["support"] = 0
        orig = plan.prototypes
        n0 = len(orig)
        protos.loc[: n0 - 1, "support"] = orig["support"].to_numpy() if "support" in orig else 0
        prov = dict(plan.provenance)
        prov.update(provenance or {})
        prov["parent_plan_id"] = plan.plan_id
        prov["online_additions"] = int(len(filt) - n0)
        summary = copy.deepcopy(plan.summary)
        summary["prototypes"] = int(len(filt))
        order = np.lexsort((np.arange(len(protos)), protos.dbm.to_numpy(), protos.sbm.to_numpy()))
        protos = protos.iloc[order].reset_index(drop=True)
        dbms = plan.dbms.copy()
        dbms["n_prototypes"] = protos.groupby(["sbm", "dbm"]).size().reindex(
            pd.MultiIndex.from_frame(sbm_dbm)).fillna(0).astype(np.int64).to_numpy()
        return Plan(dbms=dbms, prototypes=protos, params=copy.deepcopy(plan.params), provenance=prov,
                    table1=plan.table1.copy(), summary=summary, stats=dict(plan.stats))


def _best_two(cand_d, cand_g, rank, tol, runner_up, priority=None, index=None):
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


@dataclass(frozen=True)
class ContextParams:
    """Parameters of :class:`ContextPolicy`.

    margin
        Filters within ``margin`` (px of ``D``) of the nearest one count as
        candidates (``0``: exact ties only, within ``tie_tolerance``). The
        default 1 px (a twentieth of a cell) only re-decides near-ties.
    prefer
        Order of preference among candidates, relative to the SBM ``c`` the
        robot is working in: ``"current-then-lower"`` ranks SBM ``c`` (keep the
        running DBM's task), then ``c - 1`` (where a run of SBM ``c`` ends),
        then the rest; ``"lower"`` (default: measured best on the paper world)
        ranks ``c - 1`` before ``c``. Within a rank the nearer filter wins,
        then the lower SBM / DBM.
    """

    margin: float = 1.0
    prefer: str = "lower"

    def __post_init__(self) -> None:
        if not self.margin >= 0:
            raise ValueError("margin must be >= 0")
        if self.prefer not in ("current-then-lower", "lower"):
            raise ValueError(f"unknown prefer {self.prefer!r} (expected 'current-then-lower' or 'lower')")


class ContextPolicy:
    """Stateful action selection using the BM tree's order.

    The episode's context is the SBM the robot is working in (``0`` before the
    first decision: then it is the memoryless choice). Each decision gathers
    every filter within ``margin`` of the nearest one (exactly, via
    :meth:`FilterIndex.candidates`) and prefers, among them, the current SBM,
    then the next lower one (:class:`ContextParams`); the chosen SBM becomes the
    new context. Where 6-D states alias different world states (near walls),
    the memoryless tie-break (lower SBM) often picks the wrong task; the
    context remembers which task the robot is in.

    In online mode (``policy_params.online``) the chosen filters learn as in
    :class:`FilterPolicy`; the context search sees the additions once
    ``rebuild_every`` of them have accumulated (the KD-tree is rebuilt then).

    Interfaces: ``predict(states)`` is the memoryless choice (an episode's
    first decision); ``init_context(n)`` / ``predict_context(states, ctx) ->
    (codes, ctx)`` for vectorised episodes; ``reset()`` / ``step(state) ->
    (behaviour, info)`` for one episode. Fitted attributes end in ``_``.
    """

    stateful = True

    def __init__(self, params: ContextParams = ContextParams(), policy_params: PolicyParams = PolicyParams()) -> None:
        self.params = params
        self.policy_params = policy_params

    def fit(self, plan, y=None) -> "ContextPolicy":
        self.base_ = FilterPolicy(self.policy_params).fit(plan)
        b = self.base_
        self.n_features_in_ = b.n_features_in_
        self.classes_ = b.classes_
        self.angle_weight_ = b.angle_weight_
        self.reset()
        return self

    def predict(self, states) -> np.ndarray:
        return self.base_.predict(states)

    def init_context(self, n: int) -> np.ndarray:
        return np.zeros(n, dtype=np.int64)

    def select_context(self, states, ctx) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Selection under contexts; returns (selection arrays, new contexts)."""
        b = self.base_
        s = _check_states(states)
        ctx = np.asarray(ctx, dtype=np.int64)
        n = len(s)
        g = np.full(n, -1, np.int64)
        dist = np.full(n, np.inf)
        tol = b.params.tie_tolerance
        margin = self.params.margin + tol
        psbm = b.dbm_sbm_[b.prototype_dbm_]
        prank = b.dbm_rank_[b.prototype_dbm_]
        big = np.iinfo(np.int64).max
        b._flush_buffer()

        def radius(d, idx):
            return d.min(axis=1) + margin

        for rows, idx, d in b.full_index().candidates(s, radius):
            ok = idx >= 0
            ic = np.maximum(idx, 0)
            near = ok & (d <= d.min(axis=1)[:, None] + margin)
            c = ctx[rows][:, None]
            sb = psbm[ic]
            if self.params.prefer == "current-then-lower":
                cls = np.where(sb == c, 0, np.where(sb == c - 1, 1, 2))
            else:
                cls = np.where(sb == c - 1, 0, np.where(sb == c, 1, 2))
            cls = np.where(c <= 0, 2, cls)
            cmin = np.where(near, cls, 3).min(axis=1)
            inclass = near & (cls == cmin[:, None])
            dd = np.where(inclass, d, np.inf)
            dmin = dd.min(axis=1)
            pri = np.where(inclass & (dd <= dmin[:, None] + tol), prank[ic], big)
            j = np.argmin(pri, axis=1)
            r = np.arange(len(rows))
            g[rows] = b.prototype_dbm_[ic[r, j]]
            dist[rows] = d[r, j]
        out = {"sbm": b.dbm_sbm_[g], "dbm": b.dbm_dbm_[g], "dbm_index": g,
               "behaviour": b.dbm_behaviour_[g], "distance": dist}
        if b.params.online:
            b._learn(s, g, dist)
        return out, out["sbm"].astype(np.int64)

    def predict_context(self, states, ctx) -> tuple[np.ndarray, np.ndarray]:
        out, new = self.select_context(states, ctx)
        return out["behaviour"].astype(np.int64), new

    def reset(self) -> None:
        """Start a new episode (forget the SBM context)."""
        self._ctx = self.init_context(1)

    def step(self, state) -> tuple[int, dict]:
        out, self._ctx = self.select_context(np.asarray(state, float).reshape(1, -1), self._ctx)
        return int(out["behaviour"][0]), {"sbm": int(out["sbm"][0]), "dbm": int(out["dbm"][0]),
                                          "distance": float(out["distance"][0])}
