"""Growth rule (c), search-labelled: where the plan holds no state near, the search answers and the plan grows.

A perceived 6-D state whose nearest filter state is farther than the plan's **covering radius**
(:func:`covering_radius`) is one the plan has no answer for. :func:`label_by_search` answers it
with the search the dataset was built by: the state's nearest lattice configuration, in a lattice
world built around robot, box and goal (:mod:`rplan.lattice.local_search`: the relative space
needs no map bounds), solved exactly; the decision states of that optimal path (where the
behaviour changes, as the dataset's transitions) are the new filter states, each its own target
(a lattice state, so :func:`rplan.physics.targets.lattice_configuration` lays it on the scene).

Interface (for a growth registry; the policy is not modified)::

    radius = covering_radius(policy, params)            # once per plan, from its own filter states
    labels = label_by_search(policy, states, params, radius)
    policy.partial_fit(labels.states, labels.dbm_index, labels.target_index)

``labels.states`` ``(n, 6)``, ``labels.dbm_index`` ``(n,)`` (rows of ``policy.dbm_sbm_``),
``labels.target_index`` ``(n,)`` all -1 (each state its own target), ``labels.source`` ``(n,)`` the
input row each answers, ``labels.info`` one row per input state (:data:`INFO_COLUMNS`). In the
growth registry (:mod:`rplan.plan.growth`), importing this module registers
:func:`episode_labeller` as rule ``search_labelled``'s labeller: one episode's
:class:`~rplan.plan.growth.EpisodeDecisions` in, the decisions to add out.

**Covering radius.** For each of the plan's filter states, the distance ``D`` to its nearest other
filter state; the radius is the ``radius_quantile`` quantile of these (1.0: the largest, so a state
is searched only when it is farther from the plan than any of the plan's states is from its
neighbour).

**Which DBM a new state joins.** Back-tracking puts a transition ``segments_to_go`` runs from the
goal into SBM level ``segments_to_go`` (lower only where the same state occurs nearer the goal on
another path). A new decision state of behaviour ``b`` with ``n`` runs to go joins, among the DBMs
of behaviour ``b`` in SBM ``min(n, top SBM)``, the one whose filter holds the state nearest to it;
if that SBM has no DBM of behaviour ``b``, the nearest DBM of behaviour ``b`` in any SBM. The
behaviour is what execution uses; the SBM keeps the BM tree's level bookkeeping.

New states within ``dedupe_tolerance`` of a filter state or of an earlier new state are dropped;
an input state within ``radius`` of a state already labelled in the same call is not searched again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from rplan.lattice import cspace
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.local_search import search_runs
from rplan.lattice.nearest_kernel import nearest_other
from rplan.lattice.search.graph import SOLVED
from rplan.lattice.world import BEHAVIOURS, PAPER_CELL_PX
from rplan.plan.growth import EpisodeDecisions

#: Columns of :attr:`SearchLabels.info`, one row per input state.
INFO_COLUMNS = ("row", "distance", "searched", "status", "snap_error", "added")


@dataclass(frozen=True)
class SearchLabelParams:
    """Rule (c)'s parameters: the covering radius's quantile, the local world and the solver."""

    radius_quantile: float = 1.0
    cell: int = PAPER_CELL_PX
    margin_cells: int = 2
    #: Largest local world searched, in lattice points (its graph holds ``8 * max_cells**2`` states).
    max_cells: int = 400
    solver: str = "exact"
    tie_tolerance: float = 1e-7
    dedupe_tolerance: float = 1e-6

    def __post_init__(self) -> None:
        if not 0.0 <= self.radius_quantile <= 1.0:
            raise ValueError("SearchLabelParams: radius_quantile must be in [0, 1]")
        if self.cell <= 0 or self.margin_cells < 0 or self.max_cells <= 0:
            raise ValueError("SearchLabelParams: cell and max_cells must be > 0, margin_cells >= 0")
        if self.solver not in ("exact", "astar"):
            raise ValueError(f"SearchLabelParams: unknown solver {self.solver!r} (expected 'exact' or 'astar')")


@dataclass(frozen=True)
class SearchLabels:
    """What :func:`label_by_search` adds: filter states, their DBMs and targets, and per-input provenance."""

    states: np.ndarray
    dbm_index: np.ndarray
    target_index: np.ndarray
    info: pd.DataFrame
    #: ``(n,)`` the input row whose search labelled each new state.
    source: np.ndarray

    def __len__(self) -> int:
        return len(self.states)


def nearest_neighbour_distances(states: np.ndarray, angle_weight: float) -> np.ndarray:
    """Each state's distance ``D`` to its nearest other state (inf for a lone state); compiled
    (:func:`rplan.lattice.nearest_kernel.nearest_other`: numpy's distances to the bit)."""
    return nearest_other(np.ascontiguousarray(states, dtype=float).reshape(-1, len(STATE_COLUMNS)),
                         float(angle_weight))


def _finite(nn: np.ndarray) -> np.ndarray:
    nn = nn[np.isfinite(nn)]
    if not len(nn):
        raise ValueError("covering_radius: the plan needs at least two filter states")
    return nn


def covering_radius(policy, params: SearchLabelParams = SearchLabelParams()) -> float:
    """The ``radius_quantile`` quantile of the nearest-neighbour distances among the filter states of
    ``policy``'s plan (:func:`plan_states`: not those added since)."""
    return float(np.quantile(_finite(nearest_neighbour_distances(plan_states(policy), policy.angle_weight_)),
                             params.radius_quantile))


def assign_dbm(policy, state: np.ndarray, behaviour: int, segments_to_go: int) -> int:
    """The DBM a new decision state joins (module docstring); -1 if the plan has none of its behaviour."""
    beh = policy.dbm_behaviour_
    level = min(int(segments_to_go), int(policy.dbm_sbm_.max()))
    cands = np.flatnonzero((beh == behaviour) & (policy.dbm_sbm_ == level))
    if not len(cands):
        cands = np.flatnonzero(beh == behaviour)
    if not len(cands):
        return -1
    members = np.isin(policy.prototype_dbm_, cands)
    d = cspace.distance(policy.prototypes_[members], state, policy.angle_weight_)
    return int(policy.prototype_dbm_[members][np.argmin(d)])


def _new_rows(policy, runs: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Decision states of one searched path and the DBMs they join (states with no DBM dropped)."""
    codes = {b: i for i, b in enumerate(BEHAVIOURS)}
    states = runs[list(STATE_COLUMNS)].to_numpy(float)
    dbm = np.array([assign_dbm(policy, s, codes[str(b)], int(n))
                    for s, b, n in zip(states, runs.behaviour, runs.segments_to_go)], dtype=np.int64)
    return states[dbm >= 0], dbm[dbm >= 0]


def _is_new(s: np.ndarray, known: list[np.ndarray], aw: float, tol: float) -> bool:
    return all(cspace.distance(k, s, aw).min() > tol for k in known if len(k))


def _search(state: np.ndarray, params: SearchLabelParams, aw: float) -> tuple:
    """:func:`rplan.lattice.local_search.search_runs` of one state under ``params``."""
    return search_runs(state, params.cell, aw, params.margin_cells, params.max_cells, params.solver,
                       params.tie_tolerance)


def label_by_search(policy, states, params: SearchLabelParams = SearchLabelParams(),
                    radius: float | None = None, searched: Mapping[bytes, tuple] | None = None) -> SearchLabels:
    """Rule (c) on ``states`` ``(m, 6)`` for a fitted :class:`~rplan.plan.filter_policy.FilterPolicy`
    (module docstring); ``radius`` defaults to :func:`covering_radius` of ``policy``. ``searched``: searches
    already done (:func:`episode_searches`), by the state's bytes; a state not in it is searched here."""
    s = np.asarray(states, dtype=float).reshape(-1, len(STATE_COLUMNS))
    aw = float(policy.angle_weight_)
    radius = covering_radius(policy, params) if radius is None else float(radius)
    dist = policy.select_many(s)["distance"] if len(s) else np.zeros(0)
    new_s, new_d, src, info = [], [], [], []
    for i, (state, d) in enumerate(zip(s, dist)):
        row = {"row": i, "distance": float(d), "searched": False, "status": "", "snap_error": np.nan, "added": 0}
        near_new = min((float(cspace.distance(x, state, aw).min()) for x in new_s), default=np.inf)
        if d > radius and near_new > radius:
            done = None if searched is None else searched.get(state.tobytes())
            status, snapped, runs = done if done is not None else _search(state, params, aw)
            row.update(searched=True, status=status, snap_error=np.nan if snapped is None else snapped.error)
            if status == SOLVED:
                for x, g in zip(*_new_rows(policy, runs)):
                    if _is_new(x, [policy.prototypes_, *new_s], aw, params.dedupe_tolerance):
                        new_s.append(x[None, :])
                        new_d.append(g)
                        src.append(i)
                        row["added"] += 1
        info.append(row)
    out = np.concatenate(new_s) if new_s else np.zeros((0, len(STATE_COLUMNS)))
    return SearchLabels(out, np.asarray(new_d, dtype=np.int64), np.full(len(out), -1, dtype=np.int64),
                        pd.DataFrame(info, columns=list(INFO_COLUMNS)), np.asarray(src, dtype=np.int64))


def plan_states(policy) -> np.ndarray:
    """The filter states ``policy`` was fitted with (its plan's own, without any it added since)."""
    return policy.prototypes_[:getattr(policy, "n_fitted_", len(policy.prototypes_))]


#: Covering radius per (plan id, quantile): a growing policy's radius stays its parent plan's.
_RADII: dict[tuple, float] = {}


def _plan_radius(policy, params: SearchLabelParams) -> float:
    """The covering radius of ``policy``'s parent plan (cached per plan id)."""
    key = (getattr(policy, "plan_id_", None), params.radius_quantile)
    if key[0] is None or key not in _RADII:
        _RADII[key] = float(np.quantile(_finite(nearest_neighbour_distances(plan_states(policy), policy.angle_weight_)),
                                        params.radius_quantile))
    return _RADII[key]


def episode_searches(policy, ep: EpisodeDecisions, params: SearchLabelParams = SearchLabelParams()) -> dict:
    """Rule (c)'s :data:`rplan.plan.growth.Preparer`: the search of each decision state of ``ep``
    farther than the covering radius from ``policy``, the frozen snapshot the episode ran on (its
    ``ep.distance``), by the state's bytes. A growing policy only gains states, so every state
    :func:`label_by_search` searches later is among these; run in the episode's worker, a batch's
    searches are spread over the workers."""
    radius, aw = _plan_radius(policy, params), float(policy.angle_weight_)
    states = np.asarray(ep.states, dtype=float)
    return {states[i].tobytes(): _search(states[i], params, aw)
            for i in np.flatnonzero(np.asarray(ep.distance) > radius)}


def episode_labeller(policy, ep: EpisodeDecisions, rng: np.random.Generator,
                     params: SearchLabelParams = SearchLabelParams()) -> EpisodeDecisions | None:
    """Rule (c) in :mod:`rplan.plan.growth`'s registry (:data:`rplan.plan.growth.Labeller`): the states
    :func:`label_by_search` labels from one episode's decision states, each with the tick of the
    decision it answers and that decision's distance; the covering radius is the parent plan's (cached
    per plan id). ``rng`` is unused: the rule is deterministic."""
    labels = label_by_search(policy, ep.states, params, _plan_radius(policy, params), ep.prepared)
    if not len(labels):
        return None
    return EpisodeDecisions(ep.episode, ep.success, np.asarray(ep.ticks)[labels.source], labels.states,
                            labels.dbm_index, labels.target_index, np.asarray(ep.distance)[labels.source])

