"""Back-tracking transitions into a BM tree (the paper's section 3.3, Fig. 5).

The paper's "Same-Goal-Check" groups behaviour runs by how far they are from
the goal, counted in runs:

* ``Next_State`` starts as the goal states (box on the goal: quantised
  ``d_bg == 0``);
* every transition still in the queue whose *next* state matches one of
  ``Next_State`` joins SBM ``k`` and leaves the queue;
* ``Next_State`` becomes the set of the *start* states of the transitions that
  just joined SBM ``k``; ``k += 1``; repeat until the queue is empty or nothing
  more matches. What is still queued is reported as leftovers, with a reason.

"Matches" means equal after quantising each state column to a multiple of
``tolerance`` (:func:`quantise`); with the default 1e-6 lattice states (whose
features are rounded to 1e-9 by :mod:`rplan.lattice.cspace`) compare exactly. The
matching is a hash join on integer state ids (:func:`state_ids`), each level
one vectorised pass over the queue, so the 2.7M-row paper dataset back-tracks
in a few seconds.

A transition's SBM level is at most its ``segments_to_go`` (its own path's
next run is one level lower by induction) and smaller where the same 6-D state
occurs closer to the goal on another path; :meth:`BacktrackResult.level_vs_segments`
reports where the two differ.

Within an SBM there is one DBM per distinct (behaviour, quantised start state):
its perception filter holds that single state and its support is the number of
transitions it stands for (:meth:`BacktrackResult.dbms`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from rplan.lattice.cspace import STATE_COLUMNS, features
from rplan.lattice.world import BEHAVIOURS, HEADING_DEG, World
from rplan.plan.backtrack_levels import (
    LEFTOVER_REASONS,
    behaviour_codes,
    leftover_codes,
    level_loop,
    quantise,
    state_ids,
)
from rplan.plan.plan_params import BacktrackParams

__all__ = ["D_BG", "NEXT_STATE_COLUMNS", "BacktrackResult", "backtrack", "empty_interior", "replay_runs"]

NEXT_STATE_COLUMNS: tuple[str, ...] = tuple(f"next_{c}" for c in STATE_COLUMNS)
D_BG = STATE_COLUMNS.index("d_bg")


@dataclass
class BacktrackResult:
    """Outcome of :func:`backtrack`.

    ``transitions`` is the input (same row order) plus columns ``sbm``
    (int16, 1-based; 0 for leftovers), ``start_id`` and ``next_id`` (dense
    state ids of the quantised start / next states) and ``leftover_reason``
    (empty string unless a leftover).
    """

    transitions: pd.DataFrame
    n_levels: int
    level_sizes: list[int]
    params: BacktrackParams
    seconds: float
    n_states: int
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def leftovers(self) -> pd.DataFrame:
        return self.transitions[self.transitions.sbm == 0]

    def leftover_summary(self) -> pd.DataFrame:
        """``reason, count`` of unmatched transitions (empty frame if none)."""
        lo = self.leftovers
        if lo.empty:
            return pd.DataFrame({"reason": pd.Series([], dtype=str), "count": pd.Series([], dtype=np.int64)})
        s = lo.leftover_reason.value_counts()
        return pd.DataFrame({"reason": s.index.astype(str), "count": s.to_numpy(np.int64)})

    def level_vs_segments(self) -> pd.DataFrame:
        """Crosstab of SBM level (rows) against ``segments_to_go`` (columns)."""
        t = self.transitions
        if "segments_to_go" not in t:
            raise ValueError("transitions have no segments_to_go column")
        return pd.crosstab(t.sbm.rename("sbm"), t.segments_to_go.rename("segments_to_go"))

    def differences(self) -> pd.DataFrame:
        """Transitions whose SBM level differs from ``segments_to_go``, counted.

        Columns ``sbm, segments_to_go, count``; leftovers (sbm 0) are included.
        """
        t = self.transitions
        d = t[t.sbm.astype(np.int64) != t.segments_to_go.astype(np.int64)]
        if d.empty:
            return pd.DataFrame({"sbm": [], "segments_to_go": [], "count": []}, dtype=np.int64)
        g = d.groupby(["sbm", "segments_to_go"], observed=True).size().rename("count").reset_index()
        return g.astype(np.int64)

    def summary(self) -> dict:
        t = self.transitions
        n = len(t)
        diff = int((t.sbm.astype(np.int64) != t.segments_to_go.astype(np.int64)).sum()) if "segments_to_go" in t else None
        return {
            "transitions": n,
            "sbms": self.n_levels,
            "level_sizes": list(self.level_sizes),
            "leftovers": int((t.sbm == 0).sum()),
            "leftover_reasons": dict(zip(*self.leftover_summary().to_dict("list").values())) if n else {},
            "level_differs_from_segments_to_go": diff,
            "distinct_states": self.n_states,
            "seconds": round(self.seconds, 3),
        }

    def dbms(self) -> pd.DataFrame:
        """One row per DBM (distinct behaviour and start state within an SBM).

        Columns: ``sbm`` (1-based), ``dbm`` (1-based within the SBM, ordered by
        behaviour code then first appearance), ``behaviour`` (str),
        ``behaviour_code``, ``support`` (transitions it stands for),
        ``state_id`` and the six state columns (the state of the first such
        transition: all are equal within the tolerance).
        """
        t = self.transitions
        t = t[t.sbm > 0]
        codes = behaviour_codes(t.behaviour).astype(np.int64)
        sbm = t.sbm.to_numpy(np.int64)
        sid = t.start_id.to_numpy(np.int64)
        key = (sbm * len(BEHAVIOURS) + codes) * max(self.n_states, 1) + sid
        # np.unique sorts by key = (sbm, behaviour, state id); first index = first appearance.
        _, rows, support = np.unique(key, return_index=True, return_counts=True)
        out = pd.DataFrame({
            "sbm": sbm[rows],
            "behaviour_code": codes[rows].astype(np.int8),
            "support": support.astype(np.int64),
            "state_id": sid[rows],
            "_order": rows,
        })
        states = t[list(STATE_COLUMNS)].to_numpy(float)[rows]
        for i, c in enumerate(STATE_COLUMNS):
            out[c] = states[:, i]
        out = out.sort_values(["sbm", "behaviour_code", "_order"], kind="stable").drop(columns="_order")
        out.insert(1, "dbm", out.groupby("sbm").cumcount().to_numpy() + 1)
        out.insert(2, "behaviour", np.asarray(BEHAVIOURS, dtype=object)[out.behaviour_code.to_numpy()])
        return out.reset_index(drop=True)

    def interior_states(self, world: World) -> pd.DataFrame:
        """States inside each run (after 1 .. steps-1 steps), for the run's DBM.

        A run of behaviour ``b`` from start state ``s`` passes through states
        in which its DBM keeps executing ``b``; the transitions table keeps
        only the run's ends. The interior is replayed from the lattice poses
        (``robot_i, robot_j, heading, box_i, box_j, goal_i, goal_j, steps``)
        with :meth:`rplan.lattice.world.World.step`, vectorised. Returns one row per
        distinct (SBM, DBM, quantised state): ``sbm, dbm`` (the DBM of the
        run's start state, numbered as in :meth:`dbms`), ``behaviour_code``,
        ``support`` (runs passing through it) and the state columns; states
        equal to a DBM's own start state are left out.
        """

        t = self.transitions
        need = ["robot_i", "robot_j", "heading", "box_i", "box_j", "goal_i", "goal_j", "steps"]
        missing = [c for c in need if c not in t.columns]
        if missing:
            raise ValueError(f"transitions lack column(s) {', '.join(missing)} for interior states")
        t = t[(t.sbm > 0) & (t.steps.to_numpy() > 1)]
        cols = {c: t[c].to_numpy(np.int64) for c in need}
        codes = behaviour_codes(t.behaviour).astype(np.int64)
        sbm = t.sbm.to_numpy(np.int64)
        sid = t.start_id.to_numpy(np.int64)
        replayed = replay_runs(world, cols, codes)
        if replayed is None:
            return empty_interior()
        x, row, _ = replayed
        (ids,), n_ids = state_ids(quantise(x, self.params.tolerance))
        dt = self.dbms()
        dmap = pd.Series(dt.dbm.to_numpy(), index=pd.MultiIndex.from_arrays(
            [dt.sbm.to_numpy(np.int64), dt.behaviour_code.to_numpy(np.int64), dt.state_id.to_numpy(np.int64)]))
        dbm = dmap.reindex(pd.MultiIndex.from_arrays([sbm[row], codes[row], sid[row]])).to_numpy(np.int64)
        key = (sbm[row] * (int(dbm.max()) + 1) + dbm) * max(n_ids, 1) + ids
        _, first, cnt = np.unique(key, return_index=True, return_counts=True)
        out = pd.DataFrame({"sbm": sbm[row][first], "dbm": dbm[first], "behaviour_code": codes[row][first],
                            "support": cnt.astype(np.int64)})
        for i, c in enumerate(STATE_COLUMNS):
            out[c] = x[first, i]
        # drop interior states equal to their DBM's own start state
        own = dt.set_index(["sbm", "dbm"]).state_id
        (qi,), _ = state_ids(quantise(np.concatenate([x[first], dt[list(STATE_COLUMNS)].to_numpy(float)]), self.params.tolerance))
        same = qi[: len(first)] == pd.Series(qi[len(first):], index=own.index).reindex(
            pd.MultiIndex.from_arrays([out.sbm, out.dbm])).to_numpy()
        return out[~same].sort_values(["sbm", "dbm"], kind="stable").reset_index(drop=True)

    def conflicts(self) -> pd.DataFrame:
        """States that start transitions of more than one behaviour in one SBM.

        Columns ``sbm, state_id, behaviours`` (count), ``support``. These are the
        6-D aliases of different world states (near walls) that need different
        behaviours: no memoryless filter can serve both.
        """
        t = self.transitions
        t = t[t.sbm > 0]
        k = pd.DataFrame({"sbm": t.sbm.to_numpy(np.int64), "state_id": t.start_id.to_numpy(), "b": behaviour_codes(t.behaviour)})
        g = k.groupby(["sbm", "state_id"]).agg(behaviours=("b", "nunique"), support=("b", "size")).reset_index()
        return g[g.behaviours > 1].reset_index(drop=True)

    def dbm_counts(self) -> pd.Series:
        """DBMs per SBM (index ``sbm``)."""
        d = self.dbms()
        return d.groupby("sbm").size().rename("dbms")


def empty_interior() -> pd.DataFrame:
    """The :meth:`BacktrackResult.interior_states` frame of no runs."""
    return pd.DataFrame({**{c: np.zeros(0, np.int64) for c in ("sbm", "dbm", "behaviour_code", "support")},
                         **{c: np.zeros(0) for c in STATE_COLUMNS}})


def replay_runs(world: World, poses: dict[str, np.ndarray], codes: np.ndarray):
    """States inside runs, replayed from their start poses: ``(features, run index, step)``.

    ``poses`` holds int64 ``robot_i, robot_j, heading, box_i, box_j, goal_i, goal_j, steps`` per run;
    the output is in step-major order (all runs' first interior state, then the second...), each step
    in run order; ``None`` when no run has an interior.
    """
    ri, rj, k, bi, bj = (poses[c].copy() for c in ("robot_i", "robot_j", "heading", "box_i", "box_j"))
    out_x, out_row, out_j = [], [], []
    active = np.arange(len(codes))
    j = 0
    c = float(world.cell)
    while active.size:
        j += 1
        nri, nrj, nk, nbi, nbj, ok = world.step(ri[active], rj[active], k[active], bi[active], bj[active], codes[active])
        ri[active], rj[active], k[active], bi[active], bj[active] = nri, nrj, nk, nbi, nbj
        active = active[ok & (j < poses["steps"][active])]
        if not active.size:
            break
        f = features(np.stack([ri[active] * c, rj[active] * c], -1), k[active] * HEADING_DEG,
                     np.stack([bi[active] * c, bj[active] * c], -1),
                     np.stack([poses["goal_i"][active] * c, poses["goal_j"][active] * c], -1))
        out_x.append(f)
        out_row.append(active)
        out_j.append(np.full(active.size, j, np.int64))
    if not out_x:
        return None
    return np.concatenate(out_x), np.concatenate(out_row), np.concatenate(out_j)


def backtrack(transitions: pd.DataFrame, params: BacktrackParams = BacktrackParams()) -> BacktrackResult:
    """Assign every transition its SBM level by back-tracking from the goal.

    ``transitions`` needs the six state columns, the six ``next_`` state
    columns and ``behaviour``; ``segments_to_go`` is used for the comparison
    reports when present. The input frame is not modified.
    """
    t0 = time.perf_counter()
    missing = [c for c in (*STATE_COLUMNS, *NEXT_STATE_COLUMNS, "behaviour") if c not in transitions.columns]
    if missing:
        raise ValueError(f"transitions lack column(s) {', '.join(missing)}")
    tol = params.tolerance
    start = transitions[list(STATE_COLUMNS)].to_numpy(float)
    nxt = transitions[list(NEXT_STATE_COLUMNS)].to_numpy(float)
    valid = np.isfinite(start).all(axis=1) & np.isfinite(nxt).all(axis=1)
    qs, qn = quantise(start, tol), quantise(nxt, tol)
    t1 = time.perf_counter()
    (sid, nid), n_states = state_ids(qs, qn)
    t2 = time.perf_counter()
    gtol = tol / 2 if params.goal_tolerance is None else params.goal_tolerance
    is_goal = valid & (np.abs(nxt[:, D_BG]) <= gtol)

    level, sizes, queue, stopped_by_cap = level_loop(sid, nid, valid, is_goal, n_states, params.max_levels)
    t3 = time.perf_counter()
    reason = np.asarray(LEFTOVER_REASONS, dtype=object)[leftover_codes(sid, nid, valid, queue, stopped_by_cap, n_states)]
    out = transitions.copy(deep=False)
    out["sbm"] = level
    out["start_id"] = sid
    out["next_id"] = nid
    out["leftover_reason"] = reason
    t4 = time.perf_counter()
    return BacktrackResult(
        transitions=out, n_levels=len(sizes), level_sizes=sizes, params=params, seconds=t4 - t0,
        n_states=n_states,
        timings={"quantise": t1 - t0, "hash_join": t2 - t1, "levels": t3 - t2, "report": t4 - t3},
    )
