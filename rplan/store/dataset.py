"""The transitions dataset on disk: Parquet tables, declared schemas, manifest.

Layout of ``<root>/transitions/<dataset_id>/``::

    manifest.json                         written last (spec, hashes, per-file bytes/SHA-256/rows, timings)
    configurations/goal_i=I/goal_j=J/part-0.parquet
    transitions/goal_i=I/goal_j=J/part-0.parquet
    paths/goal_i=I/goal_j=J/part-0.parquet   (optional per-step table)
    astar_audit.parquet                   (A* vs exact on a sample, when asked)

Hive partitioning by goal: ``pandas.read_parquet(dir)``,
``pyarrow.dataset.dataset(dir, partitioning="hive")`` and duckdb's
``read_parquet('dir/**/*.parquet', hive_partitioning=true)`` read the whole set
or one goal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.transitions import (
    NEXT_POSE_COLUMNS,
    POSE_COLUMNS,
)
from rplan.lattice.world import BEHAVIOURS
from rplan.store import artefact
from rplan.store.catalog import ASTAR_AUDIT
from rplan.store.cspace_stats import (CSPACE_SUMMARY, PAIRS, check_cspace_summary, cspace_counts, merge_cspace_counts,
                                      write_cspace_counts)

PARTITIONING = pa.schema([("goal_i", pa.int16()), ("goal_j", pa.int16())])
_BEHAVIOUR = pa.dictionary(pa.int8(), pa.string())


def _f(name: str, typ: pa.DataType, unit: str, doc: str) -> pa.Field:
    return pa.field(name, typ, nullable=False, metadata={"unit": unit, "doc": doc})


def _state_fields(prefix: str, when: str) -> list[pa.Field]:
    docs = {
        "d_rb": ("px", "distance robot to box"),
        "a_rb": ("deg", "bearing of the box relative to the robot heading, (-180, 180]"),
        "d_rg": ("px", "distance robot to goal"),
        "a_rg": ("deg", "bearing of the goal relative to the robot heading (0 when d_rg = 0)"),
        "d_bg": ("px", "distance box to goal"),
        "a_bg": ("deg", "wrap(a_rg - a_rb): angle between box and goal seen from the robot"),
    }
    return [_f(prefix + c, pa.float64(), docs[c][0], f"{docs[c][1]} ({when})") for c in STATE_COLUMNS]


def _pose_fields(names, when: str) -> list[pa.Field]:
    units = {"heading": ("k", "heading index k, theta = 45 deg * k CCW from +x")}
    out = []
    for n in names:
        base = n.removeprefix("next_")
        unit, doc = units.get(base, ("lattice", f"{base.replace('_', ' ')} in world-lattice units (map point (i, j) at (i*cell, j*cell) px)"))
        out.append(_f(n, pa.int16(), unit, f"{doc} ({when})"))
    return out


TRANSITIONS_SCHEMA = pa.schema(
    [
        _f("config_id", pa.int64(), "", "configuration index in the full enumeration order"),
        _f("segment", pa.int16(), "", "0-based index of this behaviour run from the path's start"),
        _f("segments_to_go", pa.int16(), "", "runs left including this one (1 = last run)"),
        _f("behaviour", _BEHAVIOUR, "", "forward | turn_left | turn_right"),
        *_state_fields("", "at the run's start"),
        *_state_fields("next_", "at the run's end"),
        _f("steps", pa.int16(), "steps", "lattice behaviour steps in the run"),
        _f("cost", pa.float64(), "px", "sum of step costs D(s_t, s_t+1) over the run"),
        *_pose_fields(POSE_COLUMNS, "start"),
        *_pose_fields(NEXT_POSE_COLUMNS, "end"),
    ],
    metadata={"table": "transitions"},
)

CONFIGURATIONS_SCHEMA = pa.schema(
    [
        _f("config_id", pa.int64(), "", "configuration index in the full enumeration order"),
        _f("robot_i", pa.int16(), "lattice", "robot map point i"),
        _f("robot_j", pa.int16(), "lattice", "robot map point j"),
        _f("heading", pa.int16(), "k", "heading index k, theta = 45 deg * k"),
        _f("box_i", pa.int16(), "lattice", "box map point i"),
        _f("box_j", pa.int16(), "lattice", "box map point j"),
        _f("status", pa.string(), "", "solved | no_solution | cutoff"),
        _f("cost", pa.float64(), "px", "optimal path cost (inf when unsolved)"),
        _f("steps", pa.int32(), "steps", "behaviour steps on the path"),
        _f("segments", pa.int32(), "", "behaviour runs (transitions) on the path"),
        _f("solver", pa.string(), "", "exact | astar"),
    ],
    metadata={"table": "configurations"},
)

PATHS_SCHEMA = pa.schema(
    [
        _f("config_id", pa.int64(), "", "configuration index"),
        _f("step", pa.int16(), "", "0-based step index"),
        _f("behaviour", _BEHAVIOUR, "", "behaviour taken at this step"),
        _f("cost", pa.float64(), "px", "step cost D(s_t, s_t+1)"),
        *_state_fields("", "before the step"),
        *_pose_fields(POSE_COLUMNS, "before the step"),
    ],
    metadata={"table": "paths"},
)

SCHEMAS = {"configurations": CONFIGURATIONS_SCHEMA, "transitions": TRANSITIONS_SCHEMA, "paths": PATHS_SCHEMA}


def conform(table: pa.Table, name: str) -> pa.Table:
    """Select and cast a table to its declared schema (drops partition columns)."""
    schema = SCHEMAS[name]
    cols = []
    for f in schema:
        col = table.column(f.name)
        if f.type == _BEHAVIOUR and not pa.types.is_dictionary(col.type):
            col = pa.array(pd.Categorical(col.to_pandas(), categories=list(BEHAVIOURS)))
        cols.append(col.cast(f.type) if col.type != f.type else col)
    return pa.Table.from_arrays(cols, schema=schema)


def partition_path(root: str | Path, name: str, goal_i: int, goal_j: int) -> Path:
    return Path(root) / name / f"goal_i={int(goal_i)}" / f"goal_j={int(goal_j)}" / "part-0.parquet"


def partition_files(dataset_dir: str | Path, name: str) -> list[Path]:
    """Every goal partition of one table of a dataset, in path order."""
    return sorted((Path(dataset_dir) / name).glob("goal_i=*/goal_j=*/part-0.parquet"))


#: Columns written plain (no dictionary) and zstd-compressed: ``config_id`` runs in order and the costs
#: are nearly all distinct, so a dictionary costs hashing and saves nothing; the segment counters
#: compress as well plain. Each goal's ``config_id`` range is also the one column with statistics.
PLAIN_COLUMNS = frozenset({"config_id", "cost", "segment", "segments_to_go", "step"})


def write_options(schema: pa.Schema) -> dict:
    """How a partition's columns are encoded (``pyarrow.parquet.write_table`` keywords), the cheapest
    to write per column within the owner's size bound (docs/benchmarks.md, "the dataset stage"):
    plain + zstd for :data:`PLAIN_COLUMNS`; dictionary + snappy for the other floats (the state
    features: a few thousand lattice values each); DELTA_BINARY_PACKED + zstd for the other
    integers (lattice points, headings, step counts); dictionary + zstd for strings and behaviours.
    Only standard Parquet encodings: pandas, pyarrow and duckdb read them."""
    compression, dictionary, encoding = {}, [], {}
    for f in schema:
        if f.name in PLAIN_COLUMNS:
            compression[f.name] = "zstd"
        elif pa.types.is_floating(f.type):
            compression[f.name] = "snappy"
            dictionary.append(f.name)
        elif pa.types.is_integer(f.type):
            compression[f.name], encoding[f.name] = "zstd", "DELTA_BINARY_PACKED"
        else:
            compression[f.name] = "zstd"
            dictionary.append(f.name)
    return {"compression": compression, "use_dictionary": dictionary, "column_encoding": encoding or None,
            "write_statistics": [c for c in ("config_id",) if c in schema.names]}


_WRITE_OPTIONS = {name: write_options(schema) for name, schema in SCHEMAS.items()}


def write_partition(table: pa.Table, root: str | Path, name: str, goal_i: int, goal_j: int) -> Path:
    """Write one goal's table (:func:`write_options`); deterministic bytes for the same rows."""
    p = partition_path(root, name, goal_i, goal_j)
    p.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(conform(table, name), p, row_group_size=1 << 20, **_WRITE_OPTIONS[name])
    return p


def read_table(dataset_dir: str | Path, name: str = "transitions", goal: tuple[int, int] | None = None,
               columns: list[str] | None = None) -> pd.DataFrame:
    """Read one table of a dataset (optionally one goal) into pandas.

    Raises a one-line ``ValueError`` naming the path when files are missing or
    unreadable.
    """
    dataset_dir = Path(dataset_dir)
    base = dataset_dir / name
    if goal is not None:
        base = partition_path(dataset_dir, name, *goal).parent.parent
    if not base.is_dir():
        raise ValueError(f"{base}: table {name!r} not found in dataset")
    try:
        ds = pads.dataset(base, format="parquet", partitioning=pads.partitioning(PARTITIONING if goal is None else pa.schema([PARTITIONING.field(1)]), flavor="hive"))
        tab = ds.to_table(columns=columns)
    except (pa.ArrowInvalid, OSError) as e:
        raise ValueError(f"{base}: unreadable Parquet ({str(e).splitlines()[0]})") from None
    df = tab.to_pandas()
    if goal is not None and (columns is None or "goal_i" in columns):
        df["goal_i"] = np.int16(goal[0])
    if "config_id" in df.columns:
        sort = ["config_id"] + (["segment"] if "segment" in df.columns else []) + (["step"] if "step" in df.columns else [])
        df = df.sort_values(sort, kind="stable").reset_index(drop=True)
    return df


def verify(dataset_dir: str | Path) -> dict:
    """Check a dataset before it is reused or read; return its manifest.

    Every file is checked against the manifest's sizes and SHA-256s
    (:func:`rplan.store.artefact.check`: missing, extra, truncated or altered files),
    then each partition's Parquet footer against its recorded row count, each table's
    ``rows`` against its partitions', and the figures the manifest derives from the tables
    (``summary``: :func:`summarise`; ``astar_audit``: :func:`audit_summary`, its timing aside)
    recomputed from them. Any defect is a one-line ``ValueError`` naming the file.
    """
    dataset_dir = Path(dataset_dir)
    m = artefact.check(dataset_dir)
    tables: dict[str, int] = {}
    for rel, rec in m["files"].items():
        if "rows" not in rec:
            continue
        p = dataset_dir / rel
        try:
            n = pq.ParquetFile(p).metadata.num_rows
        except Exception as e:  # noqa: BLE001
            raise ValueError(f"{p}: corrupt Parquet file ({type(e).__name__})") from None
        if n != rec["rows"]:
            raise ValueError(f"{p}: {n} rows, manifest says {rec['rows']}")
        tables[rel.split("/")[0]] = tables.get(rel.split("/")[0], 0) + n
    where = dataset_dir / artefact.MANIFEST
    artefact.check_derived(where, "rows", m.get("rows"), tables)
    artefact.check_derived(where, "summary", m.get("summary"), summarise(dataset_dir))
    audit = dataset_dir / ASTAR_AUDIT
    derived = audit_summary(pd.read_parquet(audit), 0.0) if audit.is_file() else {"n": 0}
    claimed = m.get("astar_audit")
    artefact.check_derived(where, "astar_audit", {k: v for k, v in claimed.items() if k != "seconds"} if isinstance(claimed, dict)
          else claimed, {k: v for k, v in derived.items() if k != "seconds"})
    if (dataset_dir / CSPACE_SUMMARY).is_file():
        check_cspace_summary(dataset_dir / CSPACE_SUMMARY, tables.get("transitions", 0))
    return m


#: The configurations' columns the manifest's ``summary`` is made of (:func:`summary_of`).
SUMMARY_COLUMNS = ("status", "cost", "steps", "segments")


def summarise(dataset_dir: str | Path) -> dict:
    """The manifest's ``summary`` of a dataset, from its files (:func:`summary_of`)."""
    cf = read_table(dataset_dir, "configurations", columns=list(SUMMARY_COLUMNS))
    return summary_of(cf, behaviour_counts(dataset_dir))


def summary_of(cf: pd.DataFrame, counts: np.ndarray) -> dict:
    """The ``summary`` of configurations ``cf`` (:data:`SUMMARY_COLUMNS`, its partitions' rows in path
    order, as :func:`read_table` gives them) and transitions per behaviour code ``counts``:
    configurations per status, the transitions and their behaviour mix, the solved paths' segments,
    steps and cost (:func:`column_stats`)."""
    counts = np.asarray(counts, np.int64)
    total = int(counts.sum())
    solved = cf[cf.status == "solved"]
    return {
        "configurations": int(len(cf)),
        "solved": int(len(solved)),
        "status": {k: int(v) for k, v in cf.status.value_counts().sort_index().items()},
        "transitions": total,
        "behaviour_mix": {k: round(float(c / total) if total else 0.0, 4) for k, c in zip(BEHAVIOURS, counts)},
        "segments_per_path": column_stats(solved.segments),
        "steps_per_path": column_stats(solved.steps),
        "cost": column_stats(solved.cost),
    }


def behaviour_counts(dataset_dir: str | Path) -> np.ndarray:
    """Transitions per behaviour code, one partition at a time (never the whole table)."""
    out = np.zeros(len(BEHAVIOURS), np.int64)
    for f in partition_files(dataset_dir, "transitions"):
        for chunk in pq.read_table(f, columns=["behaviour"]).column("behaviour").chunks:
            names = chunk.dictionary.to_pylist()
            codes = np.bincount(chunk.indices.to_numpy(zero_copy_only=False), minlength=len(names))
            for name, c in zip(names, codes):
                if name not in BEHAVIOURS:
                    raise ValueError(f"{f}: unknown behaviour {name!r}")
                out[BEHAVIOURS.index(name)] += int(c)
    return out


def column_stats(s: pd.Series) -> dict:
    """``mean, min, median, p95, max`` of a column, rounded to 4 places (empty when it is)."""
    if s.empty:
        return {}
    q = s.quantile([0.5, 0.95]).to_numpy()
    return {"mean": round(float(s.mean()), 4), "min": round(float(s.min()), 4), "median": round(float(q[0]), 4),
            "p95": round(float(q[1]), 4), "max": round(float(s.max()), 4)}


def audit_summary(df: pd.DataFrame, seconds: float) -> dict:
    """The manifest's ``astar_audit`` of the audit table (A* against the exact search, one row per
    audited configuration: ``excess``, ``expansions``) and the ``seconds`` it took."""
    subopt = df.excess > 1e-9
    return {
        "n": int(len(df)),
        "suboptimal": int(subopt.sum()),
        "suboptimal_rate": float(subopt.mean()),
        "max_excess": float(df.excess.max()),
        "mean_excess_when_suboptimal": float(df.excess[subopt].mean()) if subopt.any() else 0.0,
        "mean_expansions": float(df.expansions.mean()),
        "seconds": round(seconds, 3),
    }


def write_cspace_summary(dataset_dir: str | Path, out: str | Path) -> Path:
    """Compute :func:`cspace_summary` of a dataset's transitions and write it to ``out`` (atomically),
    one goal partition at a time."""
    base = Path(dataset_dir) / "transitions"
    cols = [c for p in PAIRS.values() for c in p]
    counts = []
    for f in partition_files(dataset_dir, "transitions"):
        t = pq.read_table(f, columns=["behaviour", *cols])
        codes = pd.Categorical(t.column("behaviour").to_pandas().astype(str), categories=list(BEHAVIOURS)).codes
        counts.append(cspace_counts(codes, {c: t.column(c).to_numpy() for c in cols}))
    if not counts:
        raise ValueError(f"{base}: table 'transitions' not found in dataset")
    return write_cspace_counts(merge_cspace_counts(counts), out)
