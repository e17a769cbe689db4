"""Interior states of a streamed back-tracking result, one partition at a time.

Equal to :meth:`rplan.plan.backtrack.BacktrackResult.interior_states` on the
whole table: there the replayed states are concatenated step-major (every
run's first interior state, then the second...), each step in row order, and
grouped by (SBM, DBM, quantised state) with the first occurrence's features
and the group ordered by the state's first appearance. Here each partition
reduces its replay to one row per group with the smallest ``(step, row
position)`` and a count; the merge keeps the smallest again and sums.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

import rplan.plan.backtrack as bt
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS, World
from rplan.plan.backtrack_keys import first_by_key
from rplan.plan.backtrack_levels import quantise
from rplan.plan.partitions import positions, read_partition

POSES = ("robot_i", "robot_j", "heading", "box_i", "box_j", "steps")
_POS_BITS = 47  # positions(): config_id < 2**31, segment < 2**16; steps are int16 (< 2**15)


def _partition_groups(r, p, world: World, dbm_keys: np.ndarray, dbm_rows: np.ndarray):
    """One partition's replay reduced to ``(DBM row, state key, first order, count, features)``."""
    sl = slice(p.start, p.stop)
    c = read_partition(p, (*POSES, "config_id", "segment"))
    idx = np.flatnonzero((r.sbm[sl] > 0) & (c["steps"] > 1))
    poses = {k: c[k][idx].astype(np.int64) for k in POSES}
    poses["goal_i"] = np.full(idx.size, p.goal[0], np.int64)
    poses["goal_j"] = np.full(idx.size, p.goal[1], np.int64)
    replayed = bt.replay_runs(world, poses, r.codes[sl][idx].astype(np.int64))
    if replayed is None:
        return None
    x, row, j = replayed
    g = r.groups(p)[idx][row]
    drow = dbm_rows[np.searchsorted(dbm_keys, g)]
    kx = r.keys.keys(quantise(x, r.params.tolerance))
    order = (j << np.int64(_POS_BITS)) | positions(c["config_id"], c["segment"])[idx][row]
    (d_u, k_u), first, cnt = first_by_key((drow, kx), order)
    return d_u, k_u, order[first], cnt, x[first]


def interior_states(r, world: World) -> pd.DataFrame:
    """:meth:`rplan.plan.backtrack.BacktrackResult.interior_states` of a
    :class:`rplan.plan.backtrack_stream.StreamBacktrackResult`."""
    dt = r.dbms()
    ns = max(r.n_states, 1)
    dkey = (dt.sbm.to_numpy(np.int64) * len(BEHAVIOURS) + dt.behaviour_code.to_numpy(np.int64)) * ns \
        + dt.state_id.to_numpy(np.int64)
    dbm_rows = np.argsort(dkey, kind="stable")
    parts = [g for p in r.parts if (g := _partition_groups(r, p, world, dkey[dbm_rows], dbm_rows)) is not None]
    if not parts:
        return bt.empty_interior()
    cat = [np.concatenate([g[i] for g in parts]) for i in range(5)]
    (drow, kx), first, support = first_by_key((cat[0], cat[1]), cat[2], cat[3])
    order, x = cat[2][first], cat[4][first]
    # a state's id in the in-memory version: rank of its first appearance over all groups
    ku, kfirst, _ = first_by_key(kx, order)
    rank = np.empty(len(ku), np.int64)
    rank[np.argsort(order[kfirst], kind="stable")] = np.arange(len(ku))
    state_rank = rank[np.searchsorted(ku, kx)]
    o = np.lexsort((state_rank, drow))
    drow, support, x = drow[o], support[o], x[o]
    own = dt[list(STATE_COLUMNS)].to_numpy(float)[drow]
    tol = r.params.tolerance
    keep = ~(quantise(x, tol) == quantise(own, tol)).all(axis=1)
    out = pd.DataFrame({"sbm": dt.sbm.to_numpy(np.int64)[drow], "dbm": dt.dbm.to_numpy(np.int64)[drow],
                        "behaviour_code": dt.behaviour_code.to_numpy(np.int64)[drow], "support": support})
    for i, c in enumerate(STATE_COLUMNS):
        out[c] = x[:, i]
    return out[keep].reset_index(drop=True)
