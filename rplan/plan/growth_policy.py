"""One policy growing over a parent plan by a growth rule (:mod:`rplan.plan.growth`), through
:meth:`rplan.plan.filter_policy.FilterPolicy.partial_fit`."""

from __future__ import annotations

import numpy as np
import pandas as pd

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.growth import ADDITION_COLUMNS, TARGET_COLUMNS, EpisodeDecisions, GrowthRule
from rplan.plan.plan_params import PolicyParams


def _origin(rule: str, ep: EpisodeDecisions, policy: FilterPolicy) -> pd.DataFrame:
    g = np.asarray(ep.dbm_index, np.int64)
    states = np.asarray(ep.states, float)
    t = np.asarray(ep.target_index, np.int64)
    # target -1: the state is its own target (rule (c)'s lattice states), not the last row of prototypes_
    targets = np.where((t >= 0)[:, None], policy.prototypes_[np.maximum(t, 0)], states)
    cols = {"episode": np.full(len(ep), ep.episode, np.int64), "tick": np.asarray(ep.ticks, np.int64),
            "rule": rule, "sbm": policy.dbm_sbm_[g], "dbm": policy.dbm_dbm_[g]}
    cols.update({c: states[:, k] for k, c in enumerate(STATE_COLUMNS)})
    cols.update({c: targets[:, k] for k, c in enumerate(TARGET_COLUMNS)})
    return pd.DataFrame(cols)  # one frame at once: column by column cost more than the episode's physics


class Growth:
    """One policy growing over ``plan`` by ``rule``; :meth:`learn` takes episodes' decisions.

    ``policy`` is the current policy (replaced, not changed, when a forgetting rule refits), and
    :meth:`additions` the table of every state it holds beyond the plan's (:data:`ADDITION_COLUMNS`).
    """

    def __init__(self, plan, rule: GrowthRule, params: PolicyParams = PolicyParams()) -> None:
        self.plan, self.rule = plan, rule
        self.params = rule.policy_params(params)
        self.policy = FilterPolicy(self.params).fit(plan)
        self.n_plan = int(len(self.policy.prototypes_))
        self.base_size = np.bincount(self.policy.prototype_dbm_, minlength=len(self.policy.dbm_sbm_))
        self.candidates = 0  # decision states offered to partial_fit

    def learn(self, episodes: list[EpisodeDecisions], rng: np.random.Generator) -> int:
        """Add what the rule chooses of ``episodes`` (in order); the number of states added."""
        before = self.filter_states
        for ep in episodes:
            chosen = self.rule.chosen(self.policy, ep, rng)
            if chosen is None or not len(chosen):
                continue
            self.candidates += len(chosen)
            if self.rule.forget:
                self._forget_for(chosen)
            self.policy.partial_fit(chosen.states, chosen.dbm_index, chosen.target_index,
                                    _origin(self.rule.name, chosen, self.policy))
        return self.filter_states - before

    def _forget_for(self, new: EpisodeDecisions) -> None:
        """Make room for ``new``: refit without each full filter's oldest added states (FIFO)."""
        cap = self.params.online_cap
        held = self.additions()
        base = self.base_size
        size = np.bincount(self.policy.prototype_dbm_, minlength=len(base))
        incoming = np.bincount(np.asarray(new.dbm_index, np.int64), minlength=len(base))
        excess = np.maximum(size + incoming - cap, 0)
        excess = np.minimum(excess, size - base)  # only added states are forgotten
        if not excess.any():
            return
        g = self._dbm_index(held)
        drop = np.zeros(len(held), bool)
        for d in np.flatnonzero(excess):
            drop[np.flatnonzero(g == d)[:excess[d]]] = True  # the oldest first
        kept = held[~drop].reset_index(drop=True)
        targets = self.policy.target_index_[self.n_plan:][~drop]
        self.policy = FilterPolicy(self.params).fit(self.plan)
        if len(kept):
            self.policy.partial_fit(kept[list(STATE_COLUMNS)].to_numpy(float), g[~drop], targets,
                                    kept)

    def _dbm_index(self, table: pd.DataFrame) -> np.ndarray:
        """The DBM index (rows of ``dbm_sbm_``) of each (sbm, dbm) of ``table``."""
        pos = {(int(s), int(d)): i for i, (s, d) in enumerate(zip(self.policy.dbm_sbm_, self.policy.dbm_dbm_))}
        return np.array([pos[(int(s), int(d))] for s, d in zip(table.sbm, table.dbm)], np.int64)

    @property
    def filter_states(self) -> int:
        return int(len(self.policy.prototypes_))

    def additions(self) -> pd.DataFrame:
        """Every state added so far, with its origin and target (:data:`ADDITION_COLUMNS`,
        :data:`TARGET_COLUMNS`), in the order added."""
        cols = [*ADDITION_COLUMNS, *TARGET_COLUMNS]
        o = self.policy.origins_
        if o is None or not len(o):
            return pd.DataFrame({c: pd.Series(dtype=object if c == "rule" else float) for c in cols})
        return o[cols].reset_index(drop=True)
