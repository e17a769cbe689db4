"""Back-tracking a transitions dataset partition by partition (issue 12).

:func:`backtrack_dataset` gives what :func:`rplan.plan.backtrack.backtrack`
gives on :func:`rplan.store.dataset.read_table` of the same dataset (equal
DBM tables, interior states, summary and conflicts; so equal plans and plan
ids) without ever holding the table: one pass reads, per goal partition,
only the twelve state columns, ``behaviour``, ``segments_to_go``,
``config_id`` and ``segment``, and keeps per row two int32 state ids (each
quantised state gets an exact int64 key, :class:`rplan.plan.backtrack_keys.StateKeys`,
and a provisional id in order of first sight), the behaviour code and
``segments_to_go``. The provisional ids are then renumbered as the in-memory
version's dense state ids (ranked by first appearance in ``(config_id,
segment)`` order, starts before next states), the level-by-level join runs on
them (:func:`rplan.plan.backtrack_levels.level_loop`), and the DBM table and the
interior states each re-read their columns partition by partition and reduce
them to one row per group before merging.

Resident: 13 bytes per transition during the scan, 10 after it (start id,
code, ``segments_to_go``, level, leftover reason) plus the level loop's int32
queue: about 3.6 GB at most for the 121 M transitions of ``map-240x160``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

import rplan.plan.backtrack as bt
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS, World
from rplan.plan.backtrack_interior import interior_states
from rplan.plan.backtrack_keys import Dictionary, StateKeys, first_by_key, first_rows
from rplan.plan.backtrack_levels import (
    LEFTOVER_REASONS,
    leftover_codes,
    level_loop,
    quantise,
)
from rplan.plan.partitions import (
    Partition,
    partition_files,
    positions,
    read_partition,
    state_matrix,
)
from rplan.plan.plan_params import BacktrackParams

SCAN_COLUMNS = ("config_id", "segment", "segments_to_go", "behaviour", *STATE_COLUMNS, *bt.NEXT_STATE_COLUMNS)
N_B = len(BEHAVIOURS)


NO_POS = np.iinfo(np.int64).max  # a state not seen as a start (or as a next state) yet


@dataclass
class _Scan:
    """Pass one's per-row arrays: provisional state ids (numbered as first seen) and row data."""

    parts: list[Partition]
    start_id: np.ndarray
    next_id: np.ndarray
    codes: np.ndarray
    segments_to_go: np.ndarray
    valid: np.ndarray
    goal: np.ndarray
    keys: StateKeys = field(default_factory=StateKeys)
    states: Dictionary = field(default_factory=lambda: Dictionary(2**31 - 1, "states"))
    first_pos: list[np.ndarray] = field(default_factory=lambda: [np.zeros(0, np.int64), np.zeros(0, np.int64)])

    def ids(self, q: np.ndarray, pos: np.ndarray, which: int) -> np.ndarray:
        """Provisional ids of quantised states; records each one's smallest row position."""
        ids = self.states.codes(self.keys.keys(q))
        fp = self.first_pos[which]
        if len(fp) < len(self.states):
            fp = self.first_pos[which] = np.concatenate([fp, np.full(len(self.states) - len(fp), NO_POS)])
        u, first, _ = first_rows(ids)  # rows are in position order: first row = smallest position
        fp[u] = np.minimum(fp[u], pos[first])
        return ids


def _scan(files, params: BacktrackParams) -> _Scan:
    sizes = [pq.ParquetFile(f).metadata.num_rows for f, _ in files]
    n = int(sum(sizes))
    s = _Scan([], np.empty(n, np.int32), np.empty(n, np.int32), np.empty(n, np.int8), np.empty(n, np.int16),
              np.empty(n, bool), np.empty(n, bool))
    gtol = params.tolerance / 2 if params.goal_tolerance is None else params.goal_tolerance
    o = 0
    for (f, g), m in zip(files, sizes):
        t = pq.read_table(f, columns=["config_id", "segment"])
        pos = positions(t.column("config_id").to_numpy(), t.column("segment").to_numpy())
        perm = None if np.all(pos[1:] > pos[:-1]) else np.argsort(pos, kind="stable")
        part = Partition(f, g, o, o + m, perm)
        s.parts.append(part)
        c = read_partition(part, SCAN_COLUMNS)
        pos = pos if perm is None else pos[perm]
        if perm is not None and np.any(pos[1:] == pos[:-1]):
            raise ValueError(f"{f}: duplicate (config_id, segment) rows")
        start, nxt = state_matrix(c, STATE_COLUMNS), state_matrix(c, bt.NEXT_STATE_COLUMNS)
        sl = slice(o, o + m)
        s.valid[sl] = np.isfinite(start).all(axis=1) & np.isfinite(nxt).all(axis=1)
        s.goal[sl] = s.valid[sl] & (np.abs(nxt[:, bt.D_BG]) <= gtol)
        s.start_id[sl] = s.ids(quantise(start, params.tolerance), pos, 0)
        s.next_id[sl] = s.ids(quantise(nxt, params.tolerance), pos, 1)
        s.codes[sl] = c["behaviour"]
        s.segments_to_go[sl] = c["segments_to_go"]
        o += m
    return s


def _dense_ids(s: _Scan) -> int:
    """Renumber the provisional ids (in place) as the in-memory version's dense ids; ``n_states``.

    :func:`rplan.plan.backtrack_levels.state_ids` numbers states by first appearance in
    ``concat(starts, nexts)``: states that start a transition by their first start row, then the
    states only ever reached, by their first next row.
    """
    n_states = len(s.states)
    fs, fn = (np.concatenate([f, np.full(n_states - len(f), NO_POS)]) for f in s.first_pos)
    starts = np.flatnonzero(fs < NO_POS)
    reached = np.flatnonzero(fs == NO_POS)  # every state is a start or a next state
    ranked = np.concatenate([starts[np.argsort(fs[starts], kind="stable")],
                             reached[np.argsort(fn[reached], kind="stable")]])
    new_id = np.empty(n_states, np.int32)
    new_id[ranked] = np.arange(n_states, dtype=np.int32)
    for ids in (s.start_id, s.next_id):
        for p in s.parts:
            ids[p.start:p.stop] = new_id[ids[p.start:p.stop]]
    return n_states


def backtrack_dataset(dataset_dir: str | Path, params: BacktrackParams | None = None) -> StreamBacktrackResult:
    """:func:`rplan.plan.backtrack.backtrack` of a dataset's transitions table, streamed by goal."""
    t0 = time.perf_counter()
    params = params or BacktrackParams()
    files = partition_files(dataset_dir)
    s = _scan(files, params)
    t1 = time.perf_counter()
    n_states = _dense_ids(s)
    sid, nid = s.start_id, s.next_id
    t2 = time.perf_counter()
    level, sizes, queue, capped = level_loop(sid, nid, s.valid, s.goal, n_states, params.max_levels)
    t3 = time.perf_counter()
    reason = leftover_codes(sid, nid, s.valid, queue, capped, n_states)
    del nid, queue
    t4 = time.perf_counter()
    return StreamBacktrackResult(
        parts=s.parts, keys=s.keys, start_id=sid, codes=s.codes, segments_to_go=s.segments_to_go, sbm=level,
        reason=reason, n_levels=len(sizes), level_sizes=sizes, params=params, seconds=t4 - t0,
        n_states=n_states, timings={"scan": t1 - t0, "ids": t2 - t1, "levels": t3 - t2, "report": t4 - t3})


@dataclass
class StreamBacktrackResult:
    """:class:`rplan.plan.backtrack.BacktrackResult` without the transitions frame: per-row arrays
    in partition order (``parts`` say which rows are whose), the same reports."""

    parts: list[Partition]
    keys: StateKeys
    start_id: np.ndarray
    codes: np.ndarray
    segments_to_go: np.ndarray
    sbm: np.ndarray
    reason: np.ndarray
    n_levels: int
    level_sizes: list[int]
    params: BacktrackParams
    seconds: float
    n_states: int
    timings: dict[str, float] = field(default_factory=dict)
    _dbms: pd.DataFrame | None = field(default=None, repr=False)

    def leftover_summary(self) -> pd.DataFrame:
        """``reason, count`` of unmatched transitions, most frequent first."""
        cnt = np.bincount(self.reason, minlength=len(LEFTOVER_REASONS))[1:]
        order = [i for i in np.argsort(-cnt, kind="stable") if cnt[i]]
        return pd.DataFrame({"reason": pd.Series([LEFTOVER_REASONS[i + 1] for i in order], dtype=str),
                             "count": pd.Series([int(cnt[i]) for i in order], dtype=np.int64)})

    def level_vs_segments(self) -> pd.DataFrame:
        """Crosstab of SBM level (rows) against ``segments_to_go`` (columns)."""
        return pd.crosstab(pd.Series(self.sbm, name="sbm"), pd.Series(self.segments_to_go, name="segments_to_go"))

    def differences(self) -> pd.DataFrame:
        """``sbm, segments_to_go, count`` of transitions whose level differs from ``segments_to_go``."""
        d = self.sbm.astype(np.int64) != self.segments_to_go.astype(np.int64)
        k = pd.DataFrame({"sbm": self.sbm[d].astype(np.int64), "segments_to_go": self.segments_to_go[d].astype(np.int64)})
        if k.empty:
            return pd.DataFrame({"sbm": [], "segments_to_go": [], "count": []}, dtype=np.int64)
        return k.groupby(["sbm", "segments_to_go"]).size().rename("count").reset_index().astype(np.int64)

    def summary(self) -> dict:
        n = len(self.sbm)
        lo = self.leftover_summary()
        return {
            "transitions": n, "sbms": self.n_levels, "level_sizes": list(self.level_sizes),
            "leftovers": int((self.sbm == 0).sum()),
            "leftover_reasons": dict(zip(lo.reason, lo["count"])) if n else {},
            "level_differs_from_segments_to_go": int((self.sbm.astype(np.int64) != self.segments_to_go).sum()),
            "distinct_states": self.n_states, "seconds": round(self.seconds, 3),
        }

    def dbms(self) -> pd.DataFrame:
        """:meth:`rplan.plan.backtrack.BacktrackResult.dbms`: one pass over the start-state columns."""
        if self._dbms is None:
            self._dbms = self._build_dbms()
        return self._dbms.copy()

    def _build_dbms(self) -> pd.DataFrame:
        gk, pos, cnt, states = [], [], [], []
        for p in self.parts:
            g = self.groups(p)
            keep = g >= 0
            c = read_partition(p, ("config_id", "segment", *STATE_COLUMNS))
            ps = positions(c["config_id"], c["segment"])[keep]
            u, first, n = first_rows(g[keep])  # rows are in position order
            gk.append(u), pos.append(ps[first]), cnt.append(n)
            states.append(state_matrix(c, STATE_COLUMNS)[np.flatnonzero(keep)[first]])
        u, first, support = first_by_key(np.concatenate(gk), np.concatenate(pos), np.concatenate(cnt))
        pos, states = np.concatenate(pos)[first], np.concatenate(states)[first]
        ns = max(self.n_states, 1)
        sbm, code, sid = u // (N_B * ns), (u // ns) % N_B, u % ns
        o = np.lexsort((pos, code, sbm))
        out = pd.DataFrame({"sbm": sbm[o], "behaviour_code": code[o].astype(np.int8), "support": support[o],
                            "state_id": sid[o]})
        for i, c in enumerate(STATE_COLUMNS):
            out[c] = states[o, i]
        out.insert(1, "dbm", out.groupby("sbm").cumcount().to_numpy() + 1)
        out.insert(2, "behaviour", np.asarray(BEHAVIOURS, dtype=object)[out.behaviour_code.to_numpy()])
        return out

    def groups(self, p: Partition) -> np.ndarray:
        """Per row of ``p``, its DBM's ``(sbm * 3 + behaviour code) * n_states + start id`` (-1: leftover)."""
        sl = slice(p.start, p.stop)
        g = (self.sbm[sl].astype(np.int64) * N_B + self.codes[sl]) * max(self.n_states, 1) + self.start_id[sl]
        return np.where(self.sbm[sl] > 0, g, -1)

    def interior_states(self, world: World) -> pd.DataFrame:
        """:meth:`rplan.plan.backtrack.BacktrackResult.interior_states`: one pass over the poses."""
        return interior_states(self, world)

    def conflicts(self) -> pd.DataFrame:
        """States starting transitions of more than one behaviour in one SBM (from the DBM table)."""
        d = self.dbms()
        g = d.groupby(["sbm", "state_id"]).agg(behaviours=("behaviour_code", "nunique"), support=("support", "sum"))
        g = g.reset_index()
        return g[g.behaviours > 1].reset_index(drop=True)

    def dbm_counts(self) -> pd.Series:
        """DBMs per SBM (index ``sbm``)."""
        return self.dbms().groupby("sbm").size().rename("dbms")
