"""Nearest-filter action selection with a BM-tree plan (the paper's section 3.4, eq. 2).

:class:`FilterPolicy` picks, for a perceived 6-D state, the DBM whose
perception filter holds the state nearest under ``D`` (exactly, via
:class:`rplan.lattice.nearest.FilterIndex`); its parameters are
:class:`~rplan.plan.plan_params.PolicyParams`, one choice with its runner-up a :class:`Selection`.
Online mode and the memoryless index are described in
:mod:`rplan.plan.policy`, the home of the stateful
:class:`rplan.plan.policy.ContextPolicy` built on these.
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
from rplan.plan.plan_params import PolicyParams


@dataclass(frozen=True)
class Selection:
    """One action selection (:meth:`FilterPolicy.select`)."""

    sbm: int
    dbm: int
    behaviour: str
    behaviour_code: int
    distance: float
    runner_up: dict | None  # {"sbm", "dbm", "behaviour", "distance"} of the nearest other DBM
    #: The behaviour's target (see :mod:`rplan.physics.targets`): the filter state that won, or for a
    #: state added online the plan's filter state it was matched to.
    target: tuple[float, ...] | None = None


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
        # the filter state whose lattice configuration is each state's target: itself for the plan's,
        # for an online addition the state it was matched to (so a learnt state keeps a lattice target)
        self.target_index_ = np.arange(len(self.prototypes_), dtype=np.int64)
        self._buffer_target: list[int] = []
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
            self.target_index_ = np.concatenate([self.target_index_, np.asarray(self._buffer_target, np.int64)])
            self._buffer_states, self._buffer_dbm, self._buffer_target = [], [], []
            self._build()

    def _select_idx(self, s: np.ndarray, runner_up: bool):
        """(best dbm, distance, runner-up dbm, runner-up distance, the winner's target state) per row."""
        self._flush_buffer()
        bi, bd, ri, rd = self._index.query(s, runner_up)
        best = bi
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
            bdbm, bd, rdbm, rd, col, _ = best_two(cand_d, cand_g, self.dbm_rank_, tol, runner_up)
            buf_target = np.asarray(self._buffer_target, np.int64)
            # column 0 is the index's answer, the others the buffer's
            best = np.where(col == 0, bi, buf_target[np.clip(col - 1, 0, len(buf_target) - 1)])
        return bdbm, bd, rdbm, rd, np.where(best >= 0, self.target_index_[np.maximum(best, 0)], -1)

    def _learn(self, s: np.ndarray, dbm: np.ndarray, dist: np.ndarray, target: np.ndarray) -> None:
        """Online mode: each state joins its chosen filter (cap, no duplicates), keeping the target
        (``target_index_``) of the filter state it was matched to."""
        cap = self.params.online_cap
        for state, g, d, t in zip(s, dbm, dist, target):
            if g < 0 or d <= self.params.tie_tolerance or self.filter_size_[g] >= cap:
                continue
            self._buffer_states.append(np.array(state, dtype=float))
            self._buffer_dbm.append(int(g))
            self._buffer_target.append(int(t))
            self.filter_size_[g] += 1
            self.n_online_added_ += 1

    def select_many(self, states, runner_up: bool = False) -> dict[str, np.ndarray]:
        """Vectorised selection: dict of arrays ``sbm, dbm, dbm_index, behaviour,
        distance, prototype`` (the row of ``prototypes_`` whose lattice configuration is the behaviour's
        target: the winning filter state, or for an online addition the state it was matched to) (+ ``runner_up_sbm, runner_up_dbm, runner_up_behaviour,
        runner_up_distance`` when asked; -1 / inf when there is no other DBM).

        In online mode the states are then added to their chosen filters
        (batch-synchronous: states of one call do not see each other).
        """
        self._check_fitted()
        s = check_states(states)
        g, d, rg, rdist, best = self._select_idx(s, runner_up)
        out = {
            "sbm": self.dbm_sbm_[g], "dbm": self.dbm_dbm_[g], "dbm_index": g,
            "behaviour": self.dbm_behaviour_[g], "distance": d, "prototype": best,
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
            self._learn(s, g, d, best)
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
        target = self._target(int(r["prototype"][0]))
        return Selection(int(r["sbm"][0]), int(r["dbm"][0]), BEHAVIOURS[b], b, float(r["distance"][0]), ru, target)

    def _target(self, j: int) -> tuple[float, ...] | None:
        """The behaviour's target state: row ``j`` of ``prototypes_`` (``None`` for -1)."""
        return tuple(float(v) for v in self.prototypes_[j]) if j >= 0 else None

    # --- stateful interface (trivial for a memoryless policy) -----------
    def reset(self) -> None:
        """Start a new episode (no episode state in a memoryless policy)."""

    def step(self, state) -> tuple[int, dict]:
        """``(behaviour, {"sbm", "dbm", "distance", "target"})`` for one state (``target``: as in
        :class:`Selection`)."""
        r = self.select_many(np.asarray(state, float).reshape(1, -1))
        target = self._target(int(r["prototype"][0]))
        return int(r["behaviour"][0]), {"sbm": int(r["sbm"][0]), "dbm": int(r["dbm"][0]),
                                        "distance": float(r["distance"][0]), "target": target}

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
