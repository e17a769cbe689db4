"""The BM-tree context policy: nearest-filter selection (:mod:`rplan.plan.filter_policy`, the
paper's eq. 2) that remembers the SBM it is working in.

:class:`ContextPolicy` is stateful: among the filters within a small margin of the nearest one it
prefers the next lower SBM (where a run of the current SBM ends), then the current one (the BM
tree's order). No memoryless table can do that. It uses only
:class:`~rplan.plan.filter_policy.FilterPolicy`'s public API; online growth is
:meth:`ContextPolicy.partial_fit`, forwarded to its base policy.
"""

from __future__ import annotations

import numpy as np

from rplan.lattice.nearest import check_states
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.plan_params import ContextParams, PolicyParams

__all__ = ["ContextPolicy"]


class ContextPolicy:
    """Stateful action selection using the BM tree's order.

    The episode's context is the SBM the robot is working in (``0`` before the
    first decision: then it is the memoryless choice). Each decision gathers
    every filter within ``margin`` of the nearest one (exactly, via
    :meth:`FilterIndex.candidates`) and prefers, among them, the current SBM,
    then the next lower one (:class:`~rplan.plan.plan_params.ContextParams`); the chosen SBM becomes the
    new context. Where 6-D states alias different world states (near walls),
    the memoryless tie-break (lower SBM) often picks the wrong task; the
    context remembers which task the robot is in.

    :meth:`partial_fit` grows the base policy (``base_``, a
    :class:`~rplan.plan.filter_policy.FilterPolicy` with ``policy_params``); the context search
    sees the added states once ``rebuild_every`` of them have accumulated (the index is rebuilt
    then). Selection never changes the policy.

    Interfaces: ``predict(states)`` is the memoryless choice (an episode's
    first decision); ``init_context(n)`` / ``predict_context(states, ctx) ->
    (codes, ctx)`` for vectorised episodes; ``reset()`` / ``step(state) ->
    (behaviour, info)`` for one episode. Fitted attributes end in ``_``.
    """

    stateful = True

    def __init__(self, params: ContextParams = ContextParams(), policy_params: PolicyParams = PolicyParams()) -> None:
        self.params = params
        self.policy_params = policy_params

    @property
    def online(self) -> bool:
        """Whether an agent running this policy grows it (``policy_params.online``)."""
        return bool(self.policy_params.online)

    def fit(self, plan, y=None) -> "ContextPolicy":
        self.base_ = FilterPolicy(self.policy_params).fit(plan)
        b = self.base_
        self.n_features_in_ = b.n_features_in_
        self.classes_ = b.classes_
        self.angle_weight_ = b.angle_weight_
        self.reset()
        return self

    def partial_fit(self, states, dbm_index, target_index=None, origin=None) -> "ContextPolicy":
        """:meth:`FilterPolicy.partial_fit` of the base policy."""
        self.base_.partial_fit(states, dbm_index, target_index, origin)
        return self

    def predict(self, states) -> np.ndarray:
        return self.base_.predict(states)

    def nearest_excluding(self, state, behaviours):
        """:meth:`FilterPolicy.nearest_excluding` of the base policy."""
        return self.base_.nearest_excluding(state, behaviours)

    def init_context(self, n: int) -> np.ndarray:
        return np.zeros(n, dtype=np.int64)

    def select_context(self, states, ctx) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Selection under contexts; returns (selection arrays ``sbm, dbm, dbm_index, behaviour,
        distance, prototype`` as :meth:`FilterPolicy.select_many`'s, new contexts)."""
        b = self.base_
        s = check_states(states)
        ctx = np.asarray(ctx, dtype=np.int64)
        n = len(s)
        g = np.full(n, -1, np.int64)
        row = np.full(n, -1, np.int64)
        dist = np.full(n, np.inf)
        tol = b.params.tie_tolerance
        margin = self.params.margin + tol
        psbm = b.dbm_sbm_[b.prototype_dbm_]
        prank = b.dbm_rank_[b.prototype_dbm_]
        big = np.iinfo(np.int64).max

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
            row[rows] = ic[r, j]
            g[rows] = b.prototype_dbm_[ic[r, j]]
            dist[rows] = d[r, j]
        out = {"sbm": b.dbm_sbm_[g], "dbm": b.dbm_dbm_[g], "dbm_index": g,
               "behaviour": b.dbm_behaviour_[g], "distance": dist,
               "prototype": np.where(row >= 0, b.target_index_[np.maximum(row, 0)], -1)}
        return out, out["sbm"].astype(np.int64)

    def predict_context(self, states, ctx) -> tuple[np.ndarray, np.ndarray]:
        out, new = self.select_context(states, ctx)
        return out["behaviour"].astype(np.int64), new

    def reset(self) -> None:
        """Start a new episode (forget the SBM context)."""
        self._ctx = self.init_context(1)

    def step(self, state) -> tuple[int, dict]:
        """``(behaviour, {"sbm", "dbm", "distance", "dbm_index", "prototype"})`` (the last two: what
        :meth:`partial_fit` takes)."""
        out, self._ctx = self.select_context(np.asarray(state, float).reshape(1, -1), self._ctx)
        return int(out["behaviour"][0]), {"sbm": int(out["sbm"][0]), "dbm": int(out["dbm"][0]),
                                          "distance": float(out["distance"][0]),
                                          "dbm_index": int(out["dbm_index"][0]),
                                          "prototype": int(out["prototype"][0])}
