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

import copy
import datetime as _dt
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from . import artefact
from .cspace import STATE_COLUMNS
from .world import BEHAVIOURS

SCHEMA_VERSION = 1
PLAN_FILE = "plan.json"
FILTERS_FILE = "filters.parquet"
INLINE_LIMIT = 2048
SCHEMA_PATH = Path(__file__).parent / "schemas" / "plan.schema.json"
# provenance keys that never enter the plan_id (volatile by nature)
VOLATILE_PROVENANCE_KEYS = frozenset({"created_at", "timestamp", "timings", "seconds", "host", "hostname", "user",
                                      "code_version", "git_commit"})
DBM_COLUMNS = ("sbm", "dbm", "behaviour", "behaviour_code", "support", "members", "n_prototypes", "radius", "diameter")
PROTOTYPE_COLUMNS = ("sbm", "dbm", "support", *STATE_COLUMNS)


def _jsonable(x):
    """Plain JSON types (numpy scalars / arrays, tuples, Paths, dataclasses)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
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
        from dataclasses import asdict

        return _jsonable(asdict(x))
    return x


def canonical_json(obj) -> str:
    return json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def filters_sha256(prototypes: pd.DataFrame) -> str:
    """Content hash of the filter states (independent of the storage format)."""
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
        self.dbms = _normalise_dbms(self.dbms)
        self.prototypes = _normalise_prototypes(self.prototypes)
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
            "table1": _table1_records(self.table1),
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

    def with_provenance(self, **extra) -> "Plan":
        """A copy with provenance entries added (a new plan version)."""
        prov = dict(self.provenance)
        prov.update(extra)
        return Plan(self.dbms.copy(), self.prototypes.copy(), copy.deepcopy(self.params), prov, self.table1.copy(),
                    copy.deepcopy(self.summary), dict(self.stats))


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


def _table1_records(t: pd.DataFrame) -> list:
    if t is None or t.empty:
        return []
    return [{"sbm": int(r.sbm), "dbms_before": int(r.dbms_before), "dbms_after": int(r.dbms_after), "paper": int(r.paper)}
            for r in t.itertuples(index=False)]


def _normalise_dbms(d: pd.DataFrame) -> pd.DataFrame:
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


def _normalise_prototypes(p: pd.DataFrame) -> pd.DataFrame:
    p = p.copy()
    if "support" not in p:
        p["support"] = 0
    missing = [c for c in PROTOTYPE_COLUMNS if c not in p]
    if missing:
        raise ValueError(f"plan prototypes lack column(s) {', '.join(missing)}")
    p = p[list(PROTOTYPE_COLUMNS)].astype({"sbm": np.int64, "dbm": np.int64, "support": np.int64,
                                           **{c: np.float64 for c in STATE_COLUMNS}})
    for c in STATE_COLUMNS:
        p[c] = p[c] + 0.0
    # keep the given order within a DBM (medoid first); order DBMs by (sbm, dbm)
    order = np.lexsort((np.arange(len(p)), p.dbm.to_numpy(), p.sbm.to_numpy()))
    return p.iloc[order].reset_index(drop=True)


# --- building ----------------------------------------------------------------
def build_plan(backtracked, consolidated, provenance: dict | None = None, angle_weight: float | None = None,
               stats: dict | None = None) -> Plan:
    """A plan from a :class:`~rplan.backtrack.BacktrackResult` and a
    :class:`~rplan.consolidation.Consolidated` (the back-tracked DBMs,
    consolidated or not)."""
    from .consolidation import table1

    before = backtracked.dbms()
    cons = consolidated
    aw = cons.params.angle_weight if angle_weight is None else angle_weight
    bs = backtracked.summary()
    summary = {
        "transitions": int(bs["transitions"]),
        "sbms": int(bs["sbms"]),
        "level_sizes": [int(x) for x in bs["level_sizes"]],
        "leftovers": int(bs["leftovers"]),
        "leftover_reasons": {str(k): int(v) for k, v in bs["leftover_reasons"].items()},
        "level_differs_from_segments_to_go": bs["level_differs_from_segments_to_go"],
        "distinct_states": int(bs["distinct_states"]),
        "dbms_before": int(len(before)),
        "dbms_after": int(len(cons.dbms)),
        "prototypes": int(len(cons.prototypes)),
        "conflicting_states": int(len(backtracked.conflicts())),
    }
    params = {
        "angle_weight": float(aw),
        "backtrack": _jsonable(backtracked.params),
        "consolidation": _jsonable(cons.params),
    }
    st = {"backtrack_seconds": round(backtracked.seconds, 4), "consolidation_seconds": round(cons.seconds, 4)}
    st.update(stats or {})
    return Plan(cons.dbms, cons.prototypes, params, dict(provenance or {}), table1(before, cons.dbms), summary, st)


# --- saving / loading --------------------------------------------------------
def plan_document(plan: Plan, inline_limit: int = INLINE_LIMIT, created_at: str | None = None) -> dict:
    inline = len(plan.prototypes) <= inline_limit
    protos = plan.prototypes
    groups = {k: g for k, g in protos.groupby(["sbm", "dbm"], sort=False)} if inline else {}
    sbms = []
    for sbm, grp in plan.dbms.groupby("sbm", sort=True):
        dl = []
        for r in grp.itertuples(index=False):
            e = {"dbm": int(r.dbm), "behaviour": str(r.behaviour), "support": int(r.support), "members": int(r.members),
                 "n_prototypes": int(r.n_prototypes), "radius": float(r.radius), "diameter": float(r.diameter)}
            if inline:
                g = groups.get((sbm, r.dbm))
                e["filter"] = [] if g is None else [[float(v) + 0.0 for v in row] for row in g[list(STATE_COLUMNS)].to_numpy()]
                e["filter_support"] = [] if g is None else [int(v) for v in g.support.to_numpy()]
            dl.append(e)
        sbms.append({"sbm": int(sbm), "support": int(grp.support.sum()), "dbms": dl})
    doc = {
        "schema_version": SCHEMA_VERSION,
        "plan_id": plan.plan_id,
        "created_at": created_at or plan.created_at or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "params": _jsonable(plan.params),
        "provenance": _jsonable(plan.provenance),
        "summary": _jsonable(plan.summary),
        "table1": _table1_records(plan.table1),
        "stats": _jsonable(plan.stats),
        "state_columns": list(STATE_COLUMNS),
        "filters": {"storage": "inline" if inline else "parquet", "rows": int(len(protos)),
                    "sha256": plan.filters_sha256, **({} if inline else {"file": FILTERS_FILE})},
        "sbms": sbms,
    }
    return doc


def save_plan(plan: Plan, directory: str | Path, inline_limit: int = INLINE_LIMIT, created_at: str | None = None) -> Path:
    """Write ``plan.json`` (and ``filters.parquet`` when large) into ``directory``.

    The directory is created if needed; the caller handles atomicity
    (temp dir + rename). Returns the ``plan.json`` path.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    doc = plan_document(plan, inline_limit, created_at)
    if doc["filters"]["storage"] == "parquet":
        tbl = pa.Table.from_pandas(plan.prototypes.reset_index(drop=True), preserve_index=False)
        pq.write_table(tbl, d / FILTERS_FILE, compression="zstd")
    else:
        (d / FILTERS_FILE).unlink(missing_ok=True)
    path = d / PLAN_FILE
    path.write_text(json.dumps(doc, indent=1, sort_keys=False, allow_nan=False) + "\n")
    return path


_SCHEMA_CACHE: dict = {}


def plan_schema() -> dict:
    if "s" not in _SCHEMA_CACHE:
        _SCHEMA_CACHE["s"] = json.loads(SCHEMA_PATH.read_text())
    return _SCHEMA_CACHE["s"]


def _one_line(msg: str, limit: int = 300) -> str:
    msg = " ".join(str(msg).split())
    return msg if len(msg) <= limit else msg[: limit - 3] + "..."


def _schema_error(doc, where: str) -> str | None:
    import jsonschema

    v = jsonschema.Draft202012Validator(plan_schema())
    errs = list(v.iter_errors(doc))
    if not errs:
        return None
    e = jsonschema.exceptions.best_match(errs)
    loc = "/".join(str(p) for p in e.absolute_path) or "(top level)"
    return f"{where}: schema violation at {loc}: {_one_line(e.message, 200)}"


def load_plan(directory: str | Path) -> Plan:
    """Read and validate a saved plan; any defect raises a one-line ``ValueError``.

    A published plan (a directory with ``manifest.json``) first has every
    file's size and SHA-256 checked against its manifest
    (:func:`rplan.artefact.check`); a bare :func:`save_plan` directory relies on
    the plan's own content hashes. JSON nested too deeply for Python's
    recursion limit (e.g. a 200,000-deep list) is an error naming the file,
    not a ``RecursionError``.
    """
    d = Path(directory)
    path = d / PLAN_FILE
    if (d / artefact.MANIFEST).exists():
        artefact.check(d)
    try:
        return _load_plan(d, path)
    except RecursionError:
        raise ValueError(f"{path}: nested too deeply to be a plan (corrupt or hand-edited?)") from None


def _read_document(path: Path) -> dict:
    """``plan.json`` parsed and checked against the schema."""
    if not path.is_file():
        raise ValueError(f"{path}: plan file not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read ({_one_line(e)})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno} column {e.colno}; truncated or hand-edited?)") from None
    except RecursionError:
        raise ValueError(f"{path}: JSON nested too deeply to be a plan (corrupt or hand-edited?)") from None
    if isinstance(doc, dict) and doc.get("schema_version") not in (None, SCHEMA_VERSION) and isinstance(doc.get("schema_version"), int):
        raise ValueError(f"{path}: unsupported schema_version {doc['schema_version']} (this code reads {SCHEMA_VERSION})")
    err = _schema_error(doc, str(path))
    if err:
        raise ValueError(err)
    if list(doc["state_columns"]) != list(STATE_COLUMNS):
        raise ValueError(f"{path}: state_columns {doc['state_columns']} differ from {list(STATE_COLUMNS)}")
    return doc


def _parquet_filters(d: Path, path: Path, filt: dict) -> pd.DataFrame:
    """The filter states kept in ``filters.parquet``, checked for shape."""
    fpath = d / filt.get("file", FILTERS_FILE)
    if fpath.name != FILTERS_FILE or fpath.parent != d:
        raise ValueError(f"{path}: filters.file must be {FILTERS_FILE!r}, got {filt.get('file')!r}")
    if not fpath.is_file():
        raise ValueError(f"{fpath}: missing (plan.json expects {filt['rows']} filter states there)")
    try:
        import pyarrow.parquet as pq

        protos = pq.read_table(fpath).to_pandas()
    except Exception as e:  # noqa: BLE001 - any parse failure is a corrupt file
        raise ValueError(f"{fpath}: cannot read ({type(e).__name__}: {_one_line(e, 150)})") from None
    missing = [c for c in PROTOTYPE_COLUMNS if c not in protos.columns]
    if missing:
        raise ValueError(f"{fpath}: missing column(s) {', '.join(missing)}")
    if len(protos) != filt["rows"]:
        raise ValueError(f"{fpath}: has {len(protos)} rows, plan.json says {filt['rows']}")
    if protos[list(PROTOTYPE_COLUMNS)].isna().any().any():
        raise ValueError(f"{fpath}: missing values")
    return protos


def _load_plan(d: Path, path: Path) -> Plan:
    doc = _read_document(path)
    rows = []
    inline_protos = []
    for s in doc["sbms"]:
        for e in s["dbms"]:
            if e["behaviour"] not in BEHAVIOURS:
                raise ValueError(f"{path}: SBM {s['sbm']} DBM {e['dbm']}: unknown behaviour {e['behaviour']!r}")
            rows.append((s["sbm"], e["dbm"], e["behaviour"], BEHAVIOURS.index(e["behaviour"]), e["support"], e["members"],
                         e["n_prototypes"], float(e["radius"]), float(e["diameter"])))
            if doc["filters"]["storage"] == "inline":
                f = e.get("filter")
                fs = e.get("filter_support")
                if f is None or fs is None:
                    raise ValueError(f"{path}: SBM {s['sbm']} DBM {e['dbm']}: inline filter missing")
                if len(f) != e["n_prototypes"] or len(fs) != len(f):
                    raise ValueError(f"{path}: SBM {s['sbm']} DBM {e['dbm']}: filter has {len(f)} states, "
                                     f"n_prototypes says {e['n_prototypes']}")
                for st, sp in zip(f, fs):
                    inline_protos.append((s["sbm"], e["dbm"], sp, *st))
            if s["support"] < 0:
                raise ValueError(f"{path}: SBM {s['sbm']}: negative support")
    dbms = pd.DataFrame(rows, columns=list(DBM_COLUMNS))
    _check_tree(dbms, doc, path)

    filt = doc["filters"]
    if filt["storage"] == "inline":
        protos = pd.DataFrame(inline_protos, columns=list(PROTOTYPE_COLUMNS))
    else:
        protos = _parquet_filters(d, path, filt)
    if len(protos) != filt["rows"]:
        raise ValueError(f"{path}: filters hold {len(protos)} states, filters.rows says {filt['rows']}")
    try:
        protos = _normalise_prototypes(protos)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: bad filter states ({_one_line(e, 150)})") from None
    where = path if filt["storage"] == "inline" else d / FILTERS_FILE
    h = filters_sha256(protos)
    if h != filt["sha256"]:
        raise ValueError(f"{where}: filter content hash {h[:12]}... does not match plan.json's {filt['sha256'][:12]}... (hand-edited or corrupt)")
    if not np.isfinite(protos[list(STATE_COLUMNS)].to_numpy()).all():
        raise ValueError(f"{where}: non-finite filter state")
    cnt = protos.groupby(["sbm", "dbm"]).size()
    want = dbms.set_index(["sbm", "dbm"]).n_prototypes
    got = cnt.reindex(want.index).fillna(0).astype(np.int64)
    bad = want[got != want]
    if len(bad) or len(cnt) != len(want):
        if len(bad):
            (sb, db), n = bad.index[0], int(bad.iloc[0])
            raise ValueError(f"{where}: SBM {sb} DBM {db} has {int(got.loc[(sb, db)])} filter states, plan.json says {n}")
        raise ValueError(f"{where}: filter states for DBMs that plan.json does not list")

    t1 = pd.DataFrame(doc["table1"], columns=["sbm", "dbms_before", "dbms_after", "paper"])
    plan = Plan(dbms, protos, doc["params"], doc["provenance"], t1, doc["summary"], doc.get("stats", {}),
                created_at=doc.get("created_at"))
    if "angle_weight" not in plan.params:
        raise ValueError(f"{path}: params.angle_weight missing")
    if plan.plan_id != doc["plan_id"]:
        raise ValueError(f"{path}: plan_id {doc['plan_id'][:12]}... does not match its content ({plan.plan_id[:12]}...; hand-edited?)")
    return plan


def _check_tree(dbms: pd.DataFrame, doc: dict, path: Path) -> None:
    sbms = [s["sbm"] for s in doc["sbms"]]
    if sbms != list(range(1, len(sbms) + 1)):
        raise ValueError(f"{path}: SBMs must be numbered 1..{len(sbms)} in order, got {sbms[:10]}")
    for s in doc["sbms"]:
        ids = [e["dbm"] for e in s["dbms"]]
        if ids != list(range(1, len(ids) + 1)):
            raise ValueError(f"{path}: SBM {s['sbm']}: DBMs must be numbered 1..{len(ids)} in order")
        sup = sum(e["support"] for e in s["dbms"])
        if sup != s["support"]:
            raise ValueError(f"{path}: SBM {s['sbm']}: support {s['support']} is not the sum of its DBMs' ({sup})")


def make_plan(transitions: pd.DataFrame, world=None, backtrack_params=None, consolidation_params=None,
              provenance: dict | None = None, interior: bool = True) -> Plan:
    """Back-track, consolidate and assemble a plan in one call.

    ``interior`` (needs ``world``) adds the states inside each behaviour run
    to its DBM's candidate filter states (see
    :meth:`rplan.backtrack.BacktrackResult.interior_states`); the condensed
    prototype selection keeps those it needs. Without them a plan built from
    few configurations cannot follow its own runs (mid-run states are far
    from every run start).
    """
    import time

    from . import backtrack as bt
    from . import consolidation as cons

    bp = backtrack_params or bt.BacktrackParams()
    cp = consolidation_params or cons.ConsolidationParams()
    r = bt.backtrack(transitions, bp)
    t = time.perf_counter()
    inner = None
    if interior and cp.prototypes == "condensed":
        if world is None:
            raise ValueError("interior states need the world")
        inner = r.interior_states(world)
    ti = time.perf_counter() - t
    c = cons.consolidate(r.dbms(), cp, interior=inner)
    plan = build_plan(r, c, provenance, stats={"interior_seconds": round(ti, 4)})
    plan.params["interior_states"] = bool(inner is not None)
    plan.summary["interior_states"] = int(0 if inner is None else len(inner))
    plan.summary["condense"] = _jsonable(c.condense_info)
    plan._id = None
    return plan
