"""Choice probes: a fitted plan's policy whose every decision is replaced by a worse-informed one.

A rung on which no rule can rewrite the plan's decision logs 100% plan-made decisions by construction,
so that share is no evidence that the plan's *choice* matters. A probe is the measurement that would
make it fail: :class:`ChoiceProbe` wraps a fitted :class:`rplan.plan.filter_policy.FilterPolicy` and
answers every decision with a replacement drawn as its ``kind`` says (:data:`PROBE_KINDS`):

* ``random_dbm``: a random DBM of the winner's behaviour (another one where the plan has another), its
  target a random filter state of that DBM: the same behaviour, ended where another situation ends it;
* ``random_state``: the winning DBM, its target a random filter state of that DBM;
* ``random_filter_state``: a random filter state of the whole plan, its DBM's behaviour and target;
* ``nearest_other_dbm``: the nearest filter state outside the winning DBM (what the plan does one
  filter over).

Run by the same rung, on the same episodes, each probe still logs every decision as the agent's own;
what changes is whether the robot reaches the goal. The draws are a function of ``seed`` and the
perceived state only (``default_rng([seed, *state bits])``), so an episode's decisions do not depend on
which episodes ran before it in the same process.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rplan.lattice import cspace
from rplan.lattice.nearest import check_states

#: What a probe replaces the plan's decision with (see the module docstring).
PROBE_KINDS = ("random_dbm", "random_state", "random_filter_state", "nearest_other_dbm")


class ChoiceProbe:
    """``policy`` (a fitted :class:`~rplan.plan.filter_policy.FilterPolicy`) with every decision replaced
    as ``kind`` (:data:`PROBE_KINDS`) says. Speaks the agents' ``step(state) -> (behaviour, info)``
    protocol (:class:`rplan.physics.agents.PolicyAgent`); ``execution_`` and ``base_`` are the wrapped
    policy's (its execution parameters, its other behaviours for ``blocked_alternative``)."""

    def __init__(self, policy: Any, kind: str, seed: int = 0) -> None:
        if kind not in PROBE_KINDS:
            raise ValueError(f"unknown probe {kind!r} (probes: {', '.join(PROBE_KINDS)})")
        self.base_ = policy
        self.kind = kind
        self.seed = int(seed)
        self.execution_ = policy.execution_
        self._rows_of = [np.flatnonzero(policy.prototype_dbm_ == g) for g in range(len(policy.dbm_sbm_))]
        beh = policy.dbm_behaviour_
        self._dbms_of = {int(b): np.flatnonzero(beh == b) for b in np.unique(beh)}

    def reset(self) -> None:
        """No episode state."""

    def _rng(self, state: np.ndarray) -> np.random.Generator:
        return np.random.default_rng([self.seed, *np.ascontiguousarray(state, np.float64).view(np.uint32)])

    def _replacement(self, state: np.ndarray, g: int, rng: np.random.Generator) -> tuple[int, int]:
        """``(dbm_index, row of prototypes_)`` to run instead of the winner ``g``."""
        p = self.base_
        if self.kind == "random_state":
            return g, int(rng.choice(self._rows_of[g]))
        if self.kind == "random_filter_state":
            r = int(rng.integers(len(p.prototypes_)))
            return int(p.prototype_dbm_[r]), r
        if self.kind == "random_dbm":
            same = self._dbms_of[int(p.dbm_behaviour_[g])]
            others = same[same != g]
            h = int(rng.choice(others if len(others) else same))
            return h, int(rng.choice(self._rows_of[h]))
        d = cspace.pairwise_distance(state[None, :], p.prototypes_, p.angle_weight_)[0]
        d = np.where(p.prototype_dbm_ == g, np.inf, d)
        r = int(np.argmin(d))
        return (int(p.prototype_dbm_[r]), r) if np.isfinite(d[r]) else (g, int(rng.choice(self._rows_of[g])))

    def step(self, state) -> tuple[int, dict]:
        """The probe's ``(behaviour, info)`` for one perceived state (``info`` as
        :meth:`FilterPolicy.step`'s, ``distance`` from the state to the replacement's filter state)."""
        s = check_states(state)[0]
        p = self.base_
        g = int(p.select_many(s[None, :])["dbm_index"][0])
        h, r = self._replacement(s, g, self._rng(s))
        j = int(p.target_index_[r])
        dist = float(cspace.pairwise_distance(s[None, :], p.prototypes_[r:r + 1], p.angle_weight_)[0, 0])
        return int(p.dbm_behaviour_[h]), {"sbm": int(p.dbm_sbm_[h]), "dbm": int(p.dbm_dbm_[h]), "distance": dist,
                                          "target": p.target_state(j), "dbm_index": h, "prototype": j}
