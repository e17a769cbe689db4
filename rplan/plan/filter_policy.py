"""Nearest-filter action selection with a BM-tree plan (the paper's section 3.4, eq. 2).

:class:`FilterPolicy` picks, for a perceived 6-D state, the DBM whose perception filter holds the
state nearest under the project's distance ``D`` (:func:`rplan.lattice.cspace.distance`, wrap-aware
and lambda-weighted; exactly, via :class:`rplan.lattice.nearest.FilterIndex`), across all SBMs;
ties (within ``tie_tolerance``) go to the lower SBM, then the lower DBM. Its parameters are
:class:`~rplan.plan.plan_params.PolicyParams`, one choice with its runner-up a :class:`Selection`.

Online growth (the paper: "the current state is added to the chosen filter") is
:meth:`FilterPolicy.partial_fit`, up to ``online_cap`` states per filter; it only changes the
policy object's own copy, never the plan it was fitted on (:meth:`FilterPolicy.to_plan` makes a
new plan version on request). Identical prototypes are de-duplicated in the memoryless index
(only the two best DBMs of an identical state can ever be chosen or be runner-up), which keeps
exact ties on lattice states from defeating the ``K``-candidate check. The stateful
:class:`rplan.plan.context_policy.ContextPolicy` is built on this one.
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
from rplan.plan.growth import target_rows
from rplan.plan.model import Plan, PlanExecution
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
    dbm_index: int | None = None  # the DBM's global index (what FilterPolicy.partial_fit takes)
    prototype: int | None = None  # the target's row of FilterPolicy.prototypes_ (-1: none)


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
    """Nearest-filter action selection over a plan, in scikit-learn's style.

    ``fit(plan)`` returns ``self``; ``select`` / ``select_many`` / ``predict`` / ``step`` never change
    the policy; :meth:`partial_fit` adds filter states (online growth: the paper's "the current state
    is added to the chosen filter" is an agent calling it after each decision, see
    :class:`rplan.physics.agents.PolicyAgent`); :meth:`to_plan` makes the grown plan. Fitted
    attributes end in ``_`` (``prototypes_`` every filter state, added ones included,
    ``prototype_dbm_``, ``target_index_``, ``dbm_sbm_``, ``dbm_dbm_``, ``dbm_behaviour_``,
    ``dbm_rank_``, ``filter_size_``, ``angle_weight_``, ``classes_``, ``n_features_in_``,
    ``n_added_``, ``origins_``, ``execution_`` the plan's :class:`~rplan.plan.model.PlanExecution`).
    Picklable (the index is rebuilt on unpickling).
    """

    stateful = False

    def __init__(self, params: PolicyParams = PolicyParams()) -> None:
        self.params = params

    @property
    def online(self) -> bool:
        """Whether an agent running this policy grows it (``params.online``)."""
        return bool(self.params.online)

    # --- fitting -------------------------------------------------------
    def fit(self, plan, y=None) -> "FilterPolicy":
        a = _plan_arrays(plan)
        self.plan_id_ = getattr(plan, "plan_id", None)
        self.execution_ = PlanExecution.of(getattr(plan, "params", {}))  # how the plan's behaviours run
        self.angle_weight_ = a["angle_weight"]
        self.dbm_sbm_ = a["dbm_sbm"].copy()
        self.dbm_dbm_ = a["dbm_dbm"].copy()
        self.dbm_behaviour_ = a["dbm_behaviour"].copy()
        # priority: DBM order by (sbm, dbm) -> lower SBM wins ties
        order = np.lexsort((self.dbm_dbm_, self.dbm_sbm_))
        rank = np.empty(len(order), dtype=np.int64)
        rank[order] = np.arange(len(order))
        self.dbm_rank_ = rank
        self.classes_ = np.arange(3)
        self.n_features_in_ = len(STATE_COLUMNS)
        n = len(a["states"])
        self.n_fitted_ = n
        self.n_added_ = 0
        self._origin_parts: list = []
        # the filter state whose lattice configuration is each state's target: itself for the plan's,
        # for an added state the one it was matched to (so a learnt state keeps a lattice target)
        self._store = {"states": a["states"].copy(), "dbm": a["dbm_index"].copy(),
                       "target": target_rows(plan.prototypes, a["states"])}  # a grown plan's: as it grew
        self._views(n)
        self.filter_size_ = np.bincount(self.prototype_dbm_, minlength=len(self.dbm_sbm_)).astype(np.int64)
        self._build()
        return self

    def _views(self, n: int) -> None:
        """``prototypes_``, ``prototype_dbm_``, ``target_index_``: the first ``n`` rows of the store."""
        self.prototypes_ = self._store["states"][:n]
        self.prototype_dbm_ = self._store["dbm"][:n]
        self.target_index_ = self._store["target"][:n]

    def _build(self, n: int | None = None) -> None:
        """The index of the first ``n`` states (default: all so far; states added later are searched
        brute force until ``params.rebuild_every`` of them accumulate: see :meth:`partial_fit`)."""
        n = len(self.prototypes_) if n is None else n
        self._n_indexed = n
        self._index = FilterIndex(self.prototypes_[:n], self.dbm_rank_[self.prototype_dbm_[:n]],
                                  self.prototype_dbm_[:n], self.angle_weight_, self.params.k_candidates,
                                  self.params.tie_tolerance, dedupe=True)
        self._full_index = None  # every indexed prototype (ContextPolicy needs all tied ones), built on demand

    def full_index(self) -> "FilterIndex":
        """An index of the first ``n_indexed_`` states of ``prototypes_``, ties kept (identical
        states of several DBMs all answer)."""
        if self._full_index is None:
            n = self._n_indexed
            self._full_index = FilterIndex(self.prototypes_[:n], self.dbm_rank_[self.prototype_dbm_[:n]],
                                           self.prototype_dbm_[:n], self.angle_weight_, self.params.k_candidates,
                                           self.params.tie_tolerance)
        return self._full_index

    @property
    def index_(self) -> "FilterIndex":
        """The deduplicated index :meth:`predict` and :meth:`select` search (read only; bench profiles it)."""
        self._check_fitted()
        return self._index

    @property
    def n_indexed_(self) -> int:
        """How many of ``prototypes_`` (the first ones) :meth:`full_index` holds."""
        return self._n_indexed

    def __getstate__(self):
        d = self.__dict__.copy()
        for k in ("_index", "_full_index", "_store", "prototypes_", "prototype_dbm_", "target_index_"):
            d.pop(k, None)
        if hasattr(self, "prototypes_"):
            d["_rows"] = (self.prototypes_.copy(), self.prototype_dbm_.copy(), self.target_index_.copy())
        return d

    def __setstate__(self, d):
        rows = d.pop("_rows", None)
        self.__dict__.update(d)
        if rows is not None:
            self._store = {"states": rows[0], "dbm": rows[1], "target": rows[2]}
            self._views(len(rows[0]))
            self._build(self._n_indexed)  # the same index as before pickling

    def _check_fitted(self) -> None:
        if not hasattr(self, "prototypes_"):
            raise RuntimeError("policy is not fitted: call fit(plan) first")

    # --- online growth -------------------------------------------------
    def partial_fit(self, states, dbm_index, target_index=None, origin: pd.DataFrame | None = None) -> "FilterPolicy":
        """Add each state to the filter of DBM ``dbm_index`` (global, as ``select_many()["dbm_index"]``).

        ``target_index``: the row of ``prototypes_`` whose lattice configuration is each state's
        behaviour target (``-1`` or ``None``: the state is its own target, a lattice state labelled
        by a search). ``origin``: optional frame of one row per state (e.g. ``episode, tick,
        rule``), kept in ``origins_`` for the states accepted and written by :meth:`to_plan`.
        A state is skipped when its DBM is ``-1``, its filter holds ``params.online_cap`` states,
        or it lies within ``tie_tolerance`` of its filter's nearest state (earlier states of the
        same call included). ``n_added_`` counts the accepted ones. The plan is never changed.
        """
        self._check_fitted()
        s = check_states(states)
        g = np.asarray(dbm_index, dtype=np.int64).reshape(-1)
        t = np.full(len(s), -1, np.int64) if target_index is None else np.asarray(target_index, np.int64).reshape(-1)
        if len(g) != len(s) or len(t) != len(s) or (origin is not None and len(origin) != len(s)):
            raise ValueError(f"partial_fit: {len(s)} states but {len(g)} dbm_index, {len(t)} target_index"
                             + ("" if origin is None else f", {len(origin)} origin rows"))
        if ((g < -1) | (g >= len(self.dbm_sbm_))).any():
            raise ValueError(f"partial_fit: dbm_index outside [-1, {len(self.dbm_sbm_)})")
        if ((t < -1) | (t >= len(self.prototypes_))).any():
            raise ValueError(f"partial_fit: target_index outside [-1, {len(self.prototypes_)})")
        accepted = [i for i in range(len(s)) if self._add(s[i], int(g[i]), int(t[i]))]
        if accepted:
            self.n_added_ += len(accepted)
            self._origin_parts.append(len(accepted) if origin is None
                                      else origin.iloc[accepted].reset_index(drop=True))
            if len(self.prototypes_) - self._n_indexed >= self.params.rebuild_every:
                self._build()
        return self

    def _add(self, state: np.ndarray, g: int, t: int) -> bool:
        """One state into filter ``g`` unless the cap or the no-duplicate rule refuses it."""
        if g < 0 or self.filter_size_[g] >= self.params.online_cap:
            return False
        members = self.prototypes_[self.prototype_dbm_ == g]
        if len(members) and cspace.pairwise_distance(state[None, :], members, self.angle_weight_).min() \
                <= self.params.tie_tolerance:
            return False
        n = len(self.prototypes_)
        if n == len(self._store["states"]):  # grow the store geometrically: amortised O(1) per state
            self._store = {k: np.concatenate([v, np.zeros((max(n, 16), *v.shape[1:]), v.dtype)])
                           for k, v in self._store.items()}
        self._store["states"][n] = state
        self._store["dbm"][n] = g
        self._store["target"][n] = n if t < 0 else self.target_index_[t]
        self._views(n + 1)
        self.filter_size_[g] += 1
        return True

    @property
    def origins_(self) -> pd.DataFrame:
        """One row per added state (in order), the ``origin`` columns given to :meth:`partial_fit`
        (null where a call gave none)."""
        self._check_fitted()
        parts = [pd.DataFrame(index=range(p)) if isinstance(p, int) else p for p in self._origin_parts]
        return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(index=range(0))

    # --- selection -----------------------------------------------------
    def _select_idx(self, s: np.ndarray, runner_up: bool):
        """(best dbm, distance, runner-up dbm, runner-up distance, the winner's target row) per row."""
        bi, bd, ri, rd = self._index.query(s, runner_up)
        best = bi
        bdbm = np.where(bi >= 0, self.prototype_dbm_[np.maximum(bi, 0)], -1)
        rdbm = np.where(ri >= 0, self.prototype_dbm_[np.maximum(ri, 0)], -1)
        n0 = self._n_indexed
        if len(self.prototypes_) > n0:  # brute force over the states added since the index was built
            d = cspace.pairwise_distance(s, self.prototypes_[n0:], self.angle_weight_)
            cand_d = np.concatenate([bd[:, None], d], axis=1)
            cand_g = np.concatenate([bdbm[:, None], np.broadcast_to(self.prototype_dbm_[n0:], d.shape)], axis=1)
            if runner_up:
                cand_d = np.concatenate([cand_d, rd[:, None]], axis=1)
                cand_g = np.concatenate([cand_g, rdbm[:, None]], axis=1)
            bdbm, bd, rdbm, rd, col, _ = best_two(cand_d, cand_g, self.dbm_rank_, self.params.tie_tolerance, runner_up)
            # column 0 is the index's answer, the others the added states'
            best = np.where(col == 0, bi, n0 + col - 1)
        return bdbm, bd, rdbm, rd, np.where(best >= 0, self.target_index_[np.maximum(best, 0)], -1)

    def select_many(self, states, runner_up: bool = False) -> dict[str, np.ndarray]:
        """Vectorised selection: dict of arrays ``sbm, dbm, dbm_index, behaviour,
        distance, prototype`` (the row of ``prototypes_`` whose lattice configuration is the behaviour's
        target: the winning filter state, or for an added state the one it was matched to) (+ ``runner_up_sbm,
        runner_up_dbm, runner_up_behaviour, runner_up_distance`` when asked; -1 / inf when there is no
        other DBM). Never changes the policy.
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
        j = int(r["prototype"][0])
        return Selection(int(r["sbm"][0]), int(r["dbm"][0]), BEHAVIOURS[b], b, float(r["distance"][0]), ru,
                         self.target_state(j), int(r["dbm_index"][0]), j)

    def nearest_excluding(self, state, behaviours) -> Selection | None:
        """The nearest filter state (exact, under the plan's ``D``) of a DBM whose behaviour code is
        not in ``behaviours``; ``None`` when every DBM's behaviour is excluded. Its ``runner_up`` and
        ``target`` are ``None``."""
        self._check_fitted()
        if not len(self.prototypes_):
            return None
        d = cspace.pairwise_distance(check_states(state), self.prototypes_, self.angle_weight_)[0]
        d = np.where(np.isin(self.dbm_behaviour_[self.prototype_dbm_], list(behaviours)), np.inf, d)
        j = int(np.argmin(d))
        if not np.isfinite(d[j]):
            return None
        g = int(self.prototype_dbm_[j])
        b = int(self.dbm_behaviour_[g])
        return Selection(int(self.dbm_sbm_[g]), int(self.dbm_dbm_[g]), BEHAVIOURS[b], b, float(d[j]), None,
                         None, g, j)

    def target_state(self, j: int) -> tuple[float, ...] | None:
        """The behaviour's target state: row ``j`` of ``prototypes_`` (``None`` for -1)."""
        return tuple(float(v) for v in self.prototypes_[j]) if j >= 0 else None

    # --- stateful interface (trivial for a memoryless policy) -----------
    def reset(self) -> None:
        """Start a new episode (no episode state in a memoryless policy)."""

    def step(self, state) -> tuple[int, dict]:
        """``(behaviour, {"sbm", "dbm", "distance", "target", "dbm_index", "prototype"})`` for one state
        (``target``: as in :class:`Selection`; ``dbm_index`` / ``prototype``: what
        :meth:`partial_fit` takes)."""
        r = self.select_many(np.asarray(state, float).reshape(1, -1))
        j = int(r["prototype"][0])
        return int(r["behaviour"][0]), {"sbm": int(r["sbm"][0]), "dbm": int(r["dbm"][0]),
                                        "distance": float(r["distance"][0]), "target": self.target_state(j),
                                        "dbm_index": int(r["dbm_index"][0]), "prototype": j}

    # --- the grown plan -------------------------------------------------
    def filters_table(self) -> pd.DataFrame:
        """Current filter states (the plan's, then the added ones): ``sbm, dbm`` and the state columns."""
        self._check_fitted()
        df = pd.DataFrame(self.prototypes_, columns=list(STATE_COLUMNS))
        df.insert(0, "sbm", self.dbm_sbm_[self.prototype_dbm_])
        df.insert(1, "dbm", self.dbm_dbm_[self.prototype_dbm_])
        return df

    def to_plan(self, plan, provenance: dict | None = None):
        """A new plan version whose filters include the added states (support 0, with the
        ``origins_`` columns, null for the parent's own states); its provenance gains
        ``parent_plan_id`` and ``added_states``.

        ``plan`` is the plan this policy was fitted on (it is not modified).
        """

        if getattr(plan, "plan_id", None) != self.plan_id_:
            raise ValueError("to_plan needs the plan this policy was fitted on")
        added = self.filters_table().iloc[self.n_fitted_:].reset_index(drop=True)
        added.insert(2, "support", 0)
        origins = self.origins_
        for c in origins.columns:
            added[c] = origins[c].to_numpy()
        protos = pd.concat([plan.prototypes, added], ignore_index=True)
        prov = dict(plan.provenance)
        prov.update(provenance or {})
        prov["parent_plan_id"] = plan.plan_id
        prov["added_states"] = int(len(added))
        summary = copy.deepcopy(plan.summary)
        summary["prototypes"] = int(len(protos))
        order = np.lexsort((np.arange(len(protos)), protos.dbm.to_numpy(), protos.sbm.to_numpy()))
        protos = protos.iloc[order].reset_index(drop=True)
        dbms = plan.dbms.copy()
        dbms["n_prototypes"] = protos.groupby(["sbm", "dbm"]).size().reindex(
            pd.MultiIndex.from_frame(plan.dbms[["sbm", "dbm"]])).fillna(0).astype(np.int64).to_numpy()
        return Plan(dbms=dbms, prototypes=protos, params=copy.deepcopy(plan.params), provenance=prov,
                    table1=plan.table1.copy(), summary=summary, stats=dict(plan.stats))
