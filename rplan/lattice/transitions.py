"""Transition extraction (the paper's section 3.2, last paragraph).

Along each optimal path every maximal run of one behaviour becomes one
transition row: the 6-D state at the run's start, the behaviour, and the 6-D
state at its end (where the behaviour changes, or the goal is reached).
``segment`` counts runs from the start (0-based); ``segments_to_go`` counts the
runs left including this one, so the last run of every path has
``segments_to_go == 1`` (which is what SBM level 1 of the back-tracking holds).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import pyarrow as pa

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS

if TYPE_CHECKING:  # annotations only: reading a dataset (rplan.store.dataset) needs no search code (scipy)
    from rplan.lattice.search import Paths

NEXT_STATE_COLUMNS = tuple(f"next_{c}" for c in STATE_COLUMNS)
POSE_COLUMNS = ("robot_i", "robot_j", "heading", "box_i", "box_j")
NEXT_POSE_COLUMNS = tuple(f"next_{c}" for c in POSE_COLUMNS)


def runs(paths: Paths) -> dict[str, np.ndarray]:
    """Maximal behaviour runs of every path, as flat arrays (vectorised)."""
    n = len(paths.config_ids)
    ao = paths.action_offsets
    so = paths.state_offsets
    pid = np.repeat(np.arange(n), paths.steps)
    acts = paths.actions
    change = np.ones(len(acts), dtype=bool)
    if len(acts) > 1:
        change[1:] = (acts[1:] != acts[:-1]) | (pid[1:] != pid[:-1])
    start = np.flatnonzero(change)
    end = np.append(start[1:], len(acts))  # every path's first action starts a run
    rp = pid[start]
    t0 = start - ao[rp]
    t1 = end - ao[rp]
    run_cost = np.add.reduceat(paths.step_costs, start) if len(start) else np.zeros(0)
    nseg = np.bincount(rp, minlength=n)
    first_run = np.concatenate([[0], np.cumsum(nseg)])[:-1]
    segment = np.arange(len(start)) - first_run[rp]
    return {
        "path": rp,
        "segment": segment,
        "segments_to_go": nseg[rp] - segment,
        "behaviour": acts[start].astype(np.int8),
        "steps": (t1 - t0),
        "cost": run_cost,
        "start_state": so[rp] + t0,
        "end_state": so[rp] + t1,
        "n_segments": nseg,
    }


def segments_per_path(paths: Paths) -> np.ndarray:
    """Behaviour runs per path (``runs(paths)["n_segments"]`` without the rest)."""
    n = len(paths.config_ids)
    acts = paths.actions
    if not len(acts):
        return np.zeros(n, np.int64)
    pid = np.repeat(np.arange(n), paths.steps)
    change = np.ones(len(acts), dtype=bool)
    change[1:] = (acts[1:] != acts[:-1]) | (pid[1:] != pid[:-1])
    return np.bincount(pid[change], minlength=n)


def _behaviour_array(codes: np.ndarray) -> pa.DictionaryArray:
    return pa.DictionaryArray.from_arrays(pa.array(codes.astype(np.int8)), pa.array(list(BEHAVIOURS)))


def _rows_at(table: np.ndarray, s: np.ndarray) -> list[np.ndarray]:
    """``table[:, s]`` row by row (a gather per row is faster than one along the second axis)."""
    return [row[s] for row in table]


def transitions_table(paths: Paths, r: dict[str, np.ndarray] | None = None) -> pa.Table:
    """One row per behaviour run (schema: :data:`rplan.store.dataset.TRANSITIONS_SCHEMA`); ``r``: the
    paths' :func:`runs`, when the caller has them already."""
    r = runs(paths) if r is None else r
    w = paths.world
    poses = w.pose_table
    s0 = paths.states[r["start_state"]]
    s1 = paths.states[r["end_state"]]
    f0 = paths.feature_columns(r["start_state"])
    f1 = paths.feature_columns(r["end_state"])
    cols: dict[str, np.ndarray] = {
        "config_id": paths.config_ids[r["path"]].astype(np.int64),
        "goal_i": paths.goal_i[r["path"]].astype(np.int16),
        "goal_j": paths.goal_j[r["path"]].astype(np.int16),
        "segment": r["segment"].astype(np.int16),
        "segments_to_go": r["segments_to_go"].astype(np.int16),
        "behaviour": _behaviour_array(r["behaviour"]),
    }
    cols.update(zip(STATE_COLUMNS, f0))
    cols.update(zip(NEXT_STATE_COLUMNS, f1))
    cols["steps"] = r["steps"].astype(np.int16)
    cols["cost"] = r["cost"]
    for names, s in ((POSE_COLUMNS, s0), (NEXT_POSE_COLUMNS, s1)):
        cols.update(zip(names, _rows_at(poses, s)))
    return pa.table(cols)


def configurations_table(configs: pd.DataFrame, paths: Paths, solver: str) -> pa.Table:
    """The configurations with their search outcome (``status, cost, steps, segments, solver``), in
    ``config_id`` order (schema: :data:`rplan.store.dataset.CONFIGURATIONS_SCHEMA`, before conforming)."""
    ids = configs.config_id.to_numpy()
    if not np.array_equal(ids, paths.config_ids):  # the solvers keep the input order
        raise ValueError("configurations_table: the paths are not those of these configurations, in order")
    at = slice(None) if len(ids) < 2 or (ids[1:] > ids[:-1]).all() else np.argsort(ids, kind="stable")
    cols = {c: pa.array(configs[c].to_numpy()[at]) for c in configs.columns}
    cols["status"] = pa.array(paths.status[at], pa.string())
    cols["cost"] = pa.array(paths.cost[at])
    cols["steps"] = pa.array(paths.steps[at].astype(np.int32))
    cols["segments"] = pa.array(segments_per_path(paths)[at].astype(np.int32))
    cols["solver"] = pa.array([solver] * len(ids), pa.string())
    return pa.table(cols)


def path_steps_table(paths: Paths) -> pa.Table:
    """Optional per-step path table: one row per behaviour step."""
    n = len(paths.config_ids)
    pid = np.repeat(np.arange(n), paths.steps)
    ao = paths.action_offsets
    so = paths.state_offsets
    t = np.arange(len(paths.actions)) - ao[pid]
    pre = so[pid] + t
    cols: dict[str, np.ndarray] = {
        "config_id": paths.config_ids[pid],
        "goal_i": paths.goal_i[pid].astype(np.int16),
        "goal_j": paths.goal_j[pid].astype(np.int16),
        "step": t.astype(np.int16),
        "behaviour": _behaviour_array(paths.actions),
        "cost": paths.step_costs,
    }
    cols.update(zip(STATE_COLUMNS, paths.feature_columns(pre)))
    cols.update(zip(POSE_COLUMNS, _rows_at(paths.world.pose_table, paths.states[pre])))
    return pa.table(cols)
