"""The plan artefact: a BM tree (SBM -> DBM -> behaviour + perception filter).

In memory a :class:`Plan` is two tables and some dicts:

* ``dbms``: one row per DBM: ``sbm, dbm`` (both 1-based), ``behaviour``,
  ``behaviour_code``, ``support`` (transitions it stands for), ``members``
  (back-tracked DBMs merged into it), ``n_prototypes``, ``radius`` (largest
  ``D`` from the medoid to a member) and ``diameter`` (largest ``D`` between
  members);
* ``prototypes``: the filter states, ``sbm, dbm, support`` and the six state
  columns, ordered by ``(sbm, dbm)`` then medoid-first;
* ``params`` (``angle_weight``, back-tracking and consolidation parameters),
  ``provenance`` (given by the caller: spec, spec hash, transitions dataset id,
  method and params, code version...), ``summary`` (deterministic facts:
  transitions, leftovers...), ``table1`` and ``stats`` (timings: not hashed).

On disk (:func:`save_plan`) a plan is a directory with ``plan.json`` (schema
``rplan/schemas/plan.schema.json``) and, when the filters have more than
``inline_limit`` states, ``filters.parquet``. ``plan_id`` is the SHA-256 of the
canonical content (sorted-key compact JSON of schema version, params,
provenance without volatile keys, summary, Table 1, the DBM table and the
filters' content hash): timestamps, timings and the filter storage mode do not
enter it, so the same dataset and parameters give the same ``plan_id``.
:func:`load_plan` validates everything and raises a one-line ``ValueError``
naming the file and what is wrong.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS

#: DBMs per SBM in the paper's Table 1 (8 SBMs, 50 DBMs).
PAPER_TABLE1: tuple[int, ...] = (3, 7, 5, 8, 10, 10, 5, 2)

SCHEMA_VERSION = 1
# provenance keys that never enter the plan_id (volatile by nature)
VOLATILE_PROVENANCE_KEYS = frozenset({"created_at", "timestamp", "timings", "seconds", "host", "hostname", "user",
                                      "code_version", "git_commit"})


@dataclass(frozen=True)
class PlanExecution:
    """How the plan's own behaviours reach their targets when the plan is in charge (the ``reactive``
    rung, :mod:`rplan.physics.targets`): part of the plan (``params["execution"]``, so of its id).

    ``box_weight``: the share of the box-goal distance mismatch that moves the target frame's goal
    point towards the box (0: the goal exact, 1: the box exact); ``min_turn_deg``: a turn ends at the
    target frame's first heading at least this far away; ``min_forward_px``: a forward whose target point
    lies less than this ahead of the robot goes one lattice step further. Chosen on tuning seeds
    (``bench/reactive_levers.py``).
    """

    box_weight: float = 0.5
    min_turn_deg: float = 10.0
    min_forward_px: float = 10.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.box_weight <= 1.0:
            raise ValueError(f"PlanExecution.box_weight must be in [0, 1], got {self.box_weight!r}")
        if not 0.0 <= self.min_turn_deg < 45.0:
            raise ValueError(f"PlanExecution.min_turn_deg must be in [0, 45), got {self.min_turn_deg!r}")
        if not 0.0 <= self.min_forward_px <= 100.0:
            raise ValueError(f"PlanExecution.min_forward_px must be in [0, 100], got {self.min_forward_px!r}")


DBM_COLUMNS = ("sbm", "dbm", "behaviour", "behaviour_code", "support", "members", "n_prototypes", "radius", "diameter")
PROTOTYPE_COLUMNS = ("sbm", "dbm", "support", *STATE_COLUMNS)


def jsonable(x):
    """Plain JSON types (numpy scalars / arrays, tuples, Paths, dataclasses)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [jsonable(v) for v in x.tolist()]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        x = float(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
        return x + 0.0
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "__dataclass_fields__"):
        return jsonable(asdict(x))
    return x


def canonical_json(obj) -> str:
    return json.dumps(jsonable(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def origin_columns(prototypes: pd.DataFrame) -> list[str]:
    """The filter table's columns beyond :data:`PROTOTYPE_COLUMNS`: where added states came from
    (:meth:`rplan.plan.filter_policy.FilterPolicy.to_plan`; null for states the plan was built with)."""
    return sorted(str(c) for c in prototypes.columns if c not in PROTOTYPE_COLUMNS)


def filters_sha256(prototypes: pd.DataFrame) -> str:
    """Content hash of the filter states (independent of the storage format). The origin columns
    (:func:`origin_columns`) say where states came from, not how the plan behaves: they do not enter
    it (an export that leaves them out still matches)."""
    h = hashlib.sha256()
    h.update(f"rows={len(prototypes)};".encode())
    for c in ("sbm", "dbm", "support"):
        h.update(np.ascontiguousarray(prototypes[c].to_numpy(np.int64)).astype("<i8").tobytes())
    s = np.ascontiguousarray(prototypes[list(STATE_COLUMNS)].to_numpy(np.float64) + 0.0).astype("<f8")
    h.update(s.tobytes())
    return h.hexdigest()


@dataclass
class Plan:
    """A BM-tree plan (see the module doc). Treat it as immutable."""

    dbms: pd.DataFrame
    prototypes: pd.DataFrame
    params: dict
    provenance: dict = field(default_factory=dict)
    table1: pd.DataFrame = field(default_factory=pd.DataFrame)
    summary: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    created_at: str | None = None

    def __post_init__(self) -> None:
        self.dbms = normalise_dbms(self.dbms)
        self.prototypes = normalise_prototypes(self.prototypes)
        if "angle_weight" not in self.params:
            raise ValueError("plan params need angle_weight")
        self._id: str | None = None

    # --- identity --------------------------------------------------------
    @property
    def angle_weight(self) -> float:
        return float(self.params["angle_weight"])

    @property
    def filters_sha256(self) -> str:
        return filters_sha256(self.prototypes)

    def canonical_content(self) -> dict:
        prov = {k: v for k, v in self.provenance.items() if k not in VOLATILE_PROVENANCE_KEYS}
        return {
            "schema_version": SCHEMA_VERSION,
            "params": self.params,
            "provenance": prov,
            "summary": self.summary,
            "table1": table1_records(self.table1),
            "dbms": [list(r) for r in self.dbms[list(DBM_COLUMNS)].itertuples(index=False, name=None)],
            "filters_sha256": self.filters_sha256,
        }

    @property
    def plan_id(self) -> str:
        if self._id is None:
            self._id = hashlib.sha256(canonical_json(self.canonical_content()).encode()).hexdigest()
        return self._id

    # --- views -----------------------------------------------------------
    @property
    def n_sbms(self) -> int:
        return int(self.dbms.sbm.nunique())

    def sbm_table(self) -> pd.DataFrame:
        """Per SBM: ``sbm, dbms, support, prototypes``."""
        g = self.dbms.groupby("sbm")
        return pd.DataFrame({"dbms": g.size(), "support": g.support.sum(), "prototypes": g.n_prototypes.sum()}).reset_index()

    def table1_frame(self) -> pd.DataFrame:
        """Table 1 in the paper's layout: rows before / after / paper, one column per SBM."""
        t = self.table1
        if t.empty:
            return pd.DataFrame()
        wide = t.set_index("sbm")[["dbms_before", "dbms_after", "paper"]].T
        wide.columns = [f"SBM {int(c)}" for c in wide.columns]
        wide.index = ["DBMs before consolidation", "DBMs after consolidation", "paper (Table 1)"]
        wide["total"] = wide.sum(axis=1)
        return wide

    def table1_markdown(self) -> str:
        return frame_markdown(self.table1_frame())

    def tree_text(self, max_dbms: int | None = 12, prototypes: int = 0) -> str:
        """Text tree for ``rplan plan show`` (``max_dbms`` per SBM, ``None``: all)."""
        p = self.params
        cons = p.get("consolidation", {}) or {}
        head = (f"plan {self.plan_id[:12]}  {self.n_sbms} SBMs, {len(self.dbms)} DBMs, "
                f"{len(self.prototypes)} filter states  (lambda={self.angle_weight:.4g} px/deg"
                + (f", {cons.get('method')} rho={cons.get('rho')} cap={cons.get('cap')}" if cons else "") + ")")
        lines = [head]
        protos = self.prototypes.groupby(["sbm", "dbm"]) if prototypes else None
        for sbm, grp in self.dbms.groupby("sbm", sort=True):
            lines.append(f"SBM {int(sbm)}  support {int(grp.support.sum())}, {len(grp)} DBMs")
            rows = grp.sort_values("dbm")
            shown = rows if max_dbms is None else rows.head(max_dbms)
            for r in shown.itertuples(index=False):
                lines.append(f"  DBM {int(r.dbm):<4d} {r.behaviour:<10s} support {int(r.support):>8d}  "
                             f"filter {int(r.n_prototypes):>4d} states  members {int(r.members):>5d}  "
                             f"radius {float(r.radius):7.2f}")
                if protos is not None:
                    ps = protos.get_group((sbm, r.dbm)).head(prototypes)
                    for s in ps[list(STATE_COLUMNS)].to_numpy():
                        lines.append("      (" + ", ".join(f"{v:.2f}" for v in s) + ")")
            if max_dbms is not None and len(rows) > max_dbms:
                lines.append(f"  ... {len(rows) - max_dbms} more DBMs")
        return "\n".join(lines)

def frame_markdown(df: pd.DataFrame, index: bool = True) -> str:
    """A small GitHub-markdown table (no extra dependency)."""
    if df.empty:
        return ""
    cols = ([df.index.name or ""] if index else []) + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join(["---"] * len(cols)) + "|"]
    for idx, row in df.iterrows():
        vals = ([str(idx)] if index else []) + [_fmt(v) for v in row.tolist()]
        lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def table1_records(t: pd.DataFrame) -> list:
    if t is None or t.empty:
        return []
    return [{"sbm": int(r.sbm), "dbms_before": int(r.dbms_before), "dbms_after": int(r.dbms_after), "paper": int(r.paper)}
            for r in t.itertuples(index=False)]


def normalise_dbms(d: pd.DataFrame) -> pd.DataFrame:
    d = d.copy()
    if "behaviour_code" not in d and "behaviour" in d:
        lut = {b: i for i, b in enumerate(BEHAVIOURS)}
        d["behaviour_code"] = d.behaviour.map(lut)
    if "behaviour" not in d:
        d["behaviour"] = np.asarray(BEHAVIOURS, dtype=object)[d.behaviour_code.to_numpy(np.int64)]
    for c, default in (("members", 1), ("radius", 0.0), ("diameter", 0.0)):
        if c not in d:
            d[c] = default
    missing = [c for c in DBM_COLUMNS if c not in d]
    if missing:
        raise ValueError(f"plan dbms lack column(s) {', '.join(missing)}")
    d = d[list(DBM_COLUMNS)].astype({"sbm": np.int64, "dbm": np.int64, "behaviour_code": np.int64, "support": np.int64,
                                     "members": np.int64, "n_prototypes": np.int64, "radius": float, "diameter": float})
    d["behaviour"] = d.behaviour.astype(str).astype(object)
    return d.sort_values(["sbm", "dbm"], kind="stable").reset_index(drop=True)


def normalise_prototypes(p: pd.DataFrame) -> pd.DataFrame:
    p = p.copy()
    if "support" not in p:
        p["support"] = 0
    missing = [c for c in PROTOTYPE_COLUMNS if c not in p]
    if missing:
        raise ValueError(f"plan prototypes lack column(s) {', '.join(missing)}")
    p = p[[*PROTOTYPE_COLUMNS, *origin_columns(p)]].astype({"sbm": np.int64, "dbm": np.int64, "support": np.int64,
                                           **{c: np.float64 for c in STATE_COLUMNS}})
    for c in STATE_COLUMNS:
        p[c] = p[c] + 0.0
    # keep the given order within a DBM (medoid first); order DBMs by (sbm, dbm)
    order = np.lexsort((np.arange(len(p)), p.dbm.to_numpy(), p.sbm.to_numpy()))
    return p.iloc[order].reset_index(drop=True)


def table1(before: pd.Series | pd.DataFrame, after: pd.Series | pd.DataFrame | None = None) -> pd.DataFrame:
    """Table 1: DBMs per SBM before / after consolidation beside the paper's.

    ``before`` / ``after`` are DBM tables (``sbm`` column) or counts per SBM.
    Returns one row per SBM: ``sbm, dbms_before, dbms_after, paper`` (paper
    is 0 beyond its 8 SBMs; ``dbms_after`` equals ``dbms_before`` if no
    ``after``).
    """
    def counts(x):
        if isinstance(x, pd.DataFrame):
            return x.groupby("sbm").size()
        return pd.Series(x)

    b = counts(before)
    a = counts(after) if after is not None else b
    n = int(max([0, *b.index.tolist(), *a.index.tolist(), len(PAPER_TABLE1)]))
    idx = pd.RangeIndex(1, n + 1, name="sbm")
    out = pd.DataFrame({
        "dbms_before": b.reindex(idx).fillna(0).astype(np.int64),
        "dbms_after": a.reindex(idx).fillna(0).astype(np.int64),
        "paper": pd.Series(PAPER_TABLE1, index=pd.RangeIndex(1, len(PAPER_TABLE1) + 1)).reindex(idx).fillna(0).astype(np.int64),
    })
    return out.reset_index()
