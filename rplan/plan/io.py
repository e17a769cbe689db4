"""A plan on disk: ``plan.json`` (schema ``rplan/plan/schemas/plan.schema.json``) and,
above ``inline_limit`` filter states, ``filters.parquet``.

:func:`load_plan` validates everything and raises a one-line ``ValueError``
naming the file and what is wrong (truncated or hostile documents included).
"""
from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS
from rplan.plan.model import (
    DBM_COLUMNS,
    PROTOTYPE_COLUMNS,
    SCHEMA_VERSION,
    Plan,
    filters_sha256,
    jsonable,
    normalise_prototypes,
    origin_columns,
    table1_records,
)
from rplan.store import artefact, jsonio
from rplan.store.catalog import Catalog

PLAN_FILE = "plan.json"
FILTERS_FILE = "filters.parquet"
INLINE_LIMIT = 2048
_NO_ROWS = np.empty(0, dtype=np.intp)
SCHEMA_PATH = Path(__file__).parent / "schemas" / "plan.schema.json"


# --- saving / loading --------------------------------------------------------
def plan_document(plan: Plan, inline_limit: int = INLINE_LIMIT, created_at: str | None = None) -> dict:
    # origin columns (a grown plan's) are kept in filters.parquet only
    inline = len(plan.prototypes) <= inline_limit and not origin_columns(plan.prototypes)
    protos = plan.prototypes
    # each DBM's rows of the filter table, in table order; states as floats with -0.0 written as 0.0
    groups = protos.groupby(["sbm", "dbm"], sort=False).indices if inline else {}
    states = protos[list(STATE_COLUMNS)].to_numpy(dtype=np.float64) + 0.0 if inline else None
    support = protos["support"].to_numpy(dtype=np.int64) if inline else None
    sbms = []
    for sbm, grp in plan.dbms.groupby("sbm", sort=True):
        dl = []
        for r in grp.itertuples(index=False):
            e = {"dbm": int(r.dbm), "behaviour": str(r.behaviour), "support": int(r.support), "members": int(r.members),
                 "n_prototypes": int(r.n_prototypes), "radius": float(r.radius), "diameter": float(r.diameter)}
            if inline:
                rows = groups.get((sbm, r.dbm), _NO_ROWS)
                e["filter"] = states[rows].tolist()
                e["filter_support"] = support[rows].tolist()
            dl.append(e)
        sbms.append({"sbm": int(sbm), "support": int(grp.support.sum()), "dbms": dl})
    doc = {
        "schema_version": SCHEMA_VERSION,
        "plan_id": plan.plan_id,
        "created_at": created_at or plan.created_at or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "params": jsonable(plan.params),
        "provenance": jsonable(plan.provenance),
        "summary": jsonable(plan.summary),
        "table1": table1_records(plan.table1),
        "stats": jsonable(plan.stats),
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
    (:func:`rplan.store.artefact.check`): its ``plan.json`` is then byte for byte the document
    :func:`plan_document` wrote, so the JSON-schema pass (0.65 s of a 19,590-state plan's 0.8 s
    load) is skipped. A bare :func:`save_plan` directory is checked against the schema and relies
    on the plan's own content hashes. A published plan proves its address too: the id its content
    gives is its directory's name. JSON nested too deeply for Python's
    recursion limit (e.g. a 200,000-deep list) is an error naming the file,
    not a ``RecursionError``.
    """
    d = Path(directory)
    path = d / PLAN_FILE
    published = (d / artefact.MANIFEST).exists()
    if published:
        artefact.check(d)
    try:
        plan = _load_plan(d, path, schema=not published)
    except RecursionError:
        raise ValueError(f"{path}: nested too deeply to be a plan (corrupt or hand-edited?)") from None
    if published and plan.plan_id != d.name:
        raise ValueError(f"{path}: plan {plan.plan_id[:12]}... is not the plan its directory names "
                         f"({d.name[:12]}...; copied in from another plan?)")
    return plan


def _read_document(path: Path, schema: bool = True) -> dict:
    """``plan.json`` parsed and (``schema``) checked against the schema."""
    if not path.is_file():
        raise ValueError(f"{path}: plan file not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read ({_one_line(e)})") from None
    try:
        doc = jsonio.loads(text, path)  # a document nested deeper than any plan is refused unparsed
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno} column {e.colno}; truncated or hand-edited?)") from None
    except RecursionError:
        raise ValueError(f"{path}: JSON nested too deeply to be a plan (corrupt or hand-edited?)") from None
    if isinstance(doc, dict) and doc.get("schema_version") not in (None, SCHEMA_VERSION) and isinstance(doc.get("schema_version"), int):
        raise ValueError(f"{path}: unsupported schema_version {doc['schema_version']} (this code reads {SCHEMA_VERSION})")
    err = _schema_error(doc, str(path)) if schema else None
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


def _load_plan(d: Path, path: Path, schema: bool = True) -> Plan:
    doc = _read_document(path, schema)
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
        protos = normalise_prototypes(protos)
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


def resolve_plan_dir(root: Path, ref: str) -> Path:
    """A plan directory from a path, a plan id or a unique prefix of one under ``root/plans``."""
    p = Path(ref)
    if p.is_dir() and not (p / PLAN_FILE).is_file():
        raise ValueError(f"{ref}: not a plan directory (no {PLAN_FILE})")
    if not p.is_dir() and ("/" in ref or "\\" in ref or ref.startswith(".")):
        raise ValueError(f"{ref}: no such plan directory")
    return Catalog(root).resolve("plan", ref)
