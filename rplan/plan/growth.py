"""Growth rules: which decision states of a training episode join the plan's filters (the paper's 3.4).

The paper lets a small plan grow: "the current state is added to the chosen perception filter as a
new state". A rule of :data:`GROWTH_RULES` says which of a training episode's decision states
(:class:`EpisodeDecisions`: the perceived state, the DBM it chose and the filter state that was the
behaviour's target) join, through :meth:`rplan.plan.filter_policy.FilterPolicy.partial_fit`, which
keeps each addition's origin (episode, tick, rule) and applies the per-filter cap and the
no-duplicate rule. :class:`rplan.plan.growth_policy.Growth` holds one growing policy over a parent
plan; running the episodes is the physics layer's (:mod:`rplan.physics.training`). This module is
light (numpy, pandas, the parameter dataclasses): a spec names its rules without loading the policy.

One entry per rule, data rather than code (like :mod:`rplan.physics.rungs`):

* ``literal`` -- the paper's rule as written: every decision state joins the filter that won it,
  win or lose; learning is sequential (each episode runs on everything learnt before it);
* ``success_gated`` -- an episode's decision states join only if the episode reached the goal;
  a batch of episodes may run in parallel against a frozen snapshot of the policy (``batch``);
* ``success_capped`` -- success-gated, at most :data:`SMALL_CAP` states per filter (a full filter
  takes no more);
* ``success_forgetting`` -- success-gated under the same cap, but a full filter forgets its oldest
  added state for the new one (first in, first out; the plan's own states are never forgotten);
* ``search_labelled`` -- rule (c): its labeller (``labeller``, ``"module:function"``, imported on
  first use: :func:`rplan.plan.search_label.episode_labeller`) answers far states by search and
  returns the states to add with their targets.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import pandas as pd

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.plan.plan_params import PolicyParams

#: Where an added state came from (``FilterPolicy.origins_``, written with the grown plan).
ORIGIN_COLUMNS = ("episode", "tick", "rule")
#: The additions table: one row per state a growth run added, in the order they were added.
ADDITION_COLUMNS = (*ORIGIN_COLUMNS, "sbm", "dbm", *STATE_COLUMNS)
#: An added state's target (the filter state it was matched to), kept beside it in a grown plan's
#: filters so that the plan, reloaded, runs each added state's behaviour to the same target.
TARGET_COLUMNS = tuple(f"target_{c}" for c in STATE_COLUMNS)
#: Seeds for choosing parameters and for training (a growth run's seeds); reported figures use the
#: seeds from 1000 (``REPORT_SEEDS``), so a grown plan is never judged on the episodes it grew on.
TUNING_SEEDS = range(0, 1000)
REPORT_SEEDS = range(1000, 2**32)
#: The per-filter cap of the capped rules (the policy's default cap is ``PolicyParams.online_cap``).
SMALL_CAP = 16
#: A run's cap (``GrowthRule.cap``, the spec's ``growth.cap``) that means no cap: a filter takes every
#: state the rule adds.
NO_CAP = 0
Gate = Literal["every", "success", "labelled"]
#: ``online_cap`` of an uncapped filter: more states than a filter's int64 row counts can hold.
_UNCAPPED = int(np.iinfo(np.int64).max)


@dataclass(frozen=True)
class EpisodeDecisions:
    """What one training episode decided: one row per decision, in order."""

    episode: int              # the episode's position in the training suite
    success: bool
    ticks: np.ndarray         # (n,) the control tick of each decision
    states: np.ndarray        # (n, 6) the perceived state
    dbm_index: np.ndarray     # (n,) the DBM it chose (``select_many()["dbm_index"]``)
    target_index: np.ndarray  # (n,) the row of ``prototypes_`` whose state was the behaviour's target
    distance: np.ndarray      # (n,) D to the winning filter state (the nearest filter state)
    #: What the rule prepared in the worker that ran the episode, against the same frozen policy
    #: (:meth:`GrowthRule.prepare`; rule (c): its searches), for :meth:`GrowthRule.chosen`.
    prepared: Any = None

    def __len__(self) -> int:
        return len(self.ticks)

    def take(self, keep: np.ndarray) -> "EpisodeDecisions":
        """The decisions at ``keep`` (a boolean mask or positions)."""
        return replace(self, ticks=self.ticks[keep], states=self.states[keep], dbm_index=self.dbm_index[keep],
                       target_index=self.target_index[keep], distance=self.distance[keep])


#: Rule (c)'s signature: the growing policy, one episode's decisions, the run's generator -> the
#: decisions to add (states, their DBMs and targets), or ``None`` for none.
Labeller = Callable[[Any, EpisodeDecisions, np.random.Generator], "EpisodeDecisions | None"]


#: A rule's preparer: the frozen policy an episode ran on and its decisions -> what the rule's
#: labeller reads from :attr:`EpisodeDecisions.prepared` (picklable: it comes back from a worker).
Preparer = Callable[[Any, EpisodeDecisions], Any]


def _named(ref: str) -> Callable:
    """The function ``"module:function"`` names (imported on first use)."""
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class GrowthRule:
    """One growth rule: which decisions join (``gate``), the filters' cap, and whether full filters forget."""

    name: str
    gate: Gate
    describes: str
    cap: int | None = None    # most states a filter holds (None: PolicyParams.online_cap; NO_CAP: no cap)
    forget: bool = False      # a full filter drops its oldest added state for a new one
    batched: bool = False     # episodes of a batch may run against a frozen snapshot
    novelty: float | None = None  # a state joins only if its nearest filter state is farther (D, px)
    labeller: str | None = None   # rule (c)'s labeller, ``"module:function"`` (a :data:`Labeller`)
    preparer: str | None = None   # ``"module:function"`` (a :data:`Preparer`) run where the episode ran

    def policy_params(self, base: PolicyParams) -> PolicyParams:
        """``base`` with this rule's cap (:data:`NO_CAP`: as many states as a filter can index), never
        online (growth is ``partial_fit``'s, not ``select``'s)."""
        cap = base.online_cap if self.cap is None else self.cap
        return replace(base, online=False, online_cap=_UNCAPPED if cap == NO_CAP else cap)

    def with_cap(self, cap: int | None) -> "GrowthRule":
        """This rule with the per-filter cap ``cap`` (``None``: the rule's own; :data:`NO_CAP`: none)."""
        if cap is not None and cap < 0:
            raise ValueError(f"growth rule {self.name}: cap {cap} must be >= 0 ({NO_CAP}: no cap)")
        return self if cap is None else replace(self, cap=int(cap))

    def chosen(self, policy: Any, ep: EpisodeDecisions, rng: np.random.Generator) -> EpisodeDecisions | None:
        """The decisions of ``ep`` this rule adds (``None``: none)."""
        if self.gate == "every":
            return self._novel(ep)
        if self.gate == "success":
            return self._novel(ep) if ep.success else None
        return self.labelling()(policy, ep, rng)

    def prepare(self, policy: Any, ep: EpisodeDecisions) -> EpisodeDecisions:
        """``ep`` with what :attr:`preparer` computes of it against ``policy``, the frozen snapshot
        the episode ran on (in the episode's worker, so a batch's work is spread over the workers;
        :meth:`chosen` then runs in order on the growing policy and gives what it would without)."""
        return ep if self.preparer is None else replace(ep, prepared=_named(self.preparer)(policy, ep))

    def labelling(self) -> Labeller:
        """The labeller ``labeller`` names (imported on first use: its search loads only when it labels)."""
        if self.labeller is None:
            raise ValueError(f"growth rule {self.name}: no labeller")
        return _named(self.labeller)

    def _novel(self, ep: EpisodeDecisions) -> EpisodeDecisions:
        """The decisions whose nearest filter state is farther than ``novelty`` (all without one)."""
        return ep if self.novelty is None else ep.take(np.asarray(ep.distance) > self.novelty)


_RULES: dict[str, GrowthRule] = {r.name: r for r in (
    GrowthRule("literal", "every", "the paper's rule as written: every decision state joins the filter that won it"),
    GrowthRule("success_gated", "success", "an episode's decision states join their filters only if it reached "
               "the goal", batched=True),
    GrowthRule("success_capped", "success", f"success-gated, at most {SMALL_CAP} states per filter (a full filter "
               "takes no more)", cap=SMALL_CAP, batched=True),
    GrowthRule("success_forgetting", "success", f"success-gated, at most {SMALL_CAP} states per filter; a full "
               "filter forgets its oldest added state for the new one", cap=SMALL_CAP, forget=True, batched=True),
    GrowthRule("search_labelled", "labelled", "a state far from every filter state is answered by search in a "
               "larger lattice world; its decision states join with their targets", batched=True,
               labeller="rplan.plan.search_label:episode_labeller",
               preparer="rplan.plan.search_label:episode_searches"),
)}
#: Every rule's name, in the order of the lever table.
GROWTH_RULES: tuple[str, ...] = tuple(_RULES)


def growth_rule(name: str) -> GrowthRule:
    """The rule called ``name``."""
    if name not in _RULES:
        raise ValueError(f"unknown growth rule {name!r} (rules: {', '.join(GROWTH_RULES)})")
    return _RULES[name]


def target_rows(prototypes: pd.DataFrame, states: np.ndarray) -> np.ndarray:
    """Each filter state's target row: itself, or for an added state of a grown plan (its
    :data:`TARGET_COLUMNS` set) the row of the plan's own state it names (itself if none matches)."""
    rows = np.arange(len(states), dtype=np.int64)
    if TARGET_COLUMNS[0] not in prototypes:
        return rows
    tgt = prototypes[list(TARGET_COLUMNS)].to_numpy(float)
    added = ~np.isnan(tgt).any(axis=1)
    own = {tuple(s): i for i, s in zip(rows[~added], np.asarray(states)[~added])}
    for i in np.flatnonzero(added):
        rows[i] = own.get(tuple(tgt[i]), i)
    return rows

