"""Action selection with a BM-tree plan (the paper's section 3.4, eq. 2).

:class:`FilterPolicy` picks, for a perceived 6-D state, the DBM whose
perception filter holds the state nearest under the project's distance
``D`` (:func:`rplan.lattice.cspace.distance`, wrap-aware and lambda-weighted), across
all SBMs; ties (within ``tie_tolerance``) go to the lower SBM, then the lower
DBM. Its behaviour is executed.

Exact nearest neighbour under ``D`` is :mod:`rplan.lattice.nearest`.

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
from dataclasses import dataclass

import numpy as np
import pandas as pd

from rplan.lattice import cspace
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.nearest import FilterIndex, best_two, check_states
from rplan.lattice.world import BEHAVIOURS
from rplan.plan.model import Plan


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
            bdbm, bd, rdbm, rd, _, _ = best_two(cand_d, cand_g, self.dbm_rank_, tol, runner_up)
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
        s = check_states(states)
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

    def predict(self, states) -> np.ndarray:
        """Behaviour codes (0 forward, 1 turn_left, 2 turn_right) per state."""
        return self.select_many(states)["behaviour"].astype(np.int64)

    def select(self, state) -> Selection:
        """The chosen DBM for one state, with the runner-up (nearest other DBM)."""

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
        s = check_states(states)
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

        for rows, idx, d in b.full_index().candidates(s, radius, margin):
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
