"""Every read of a pipeline artefact the dashboard makes lives here.

Rendering (:mod:`dashboards.charts`, :mod:`dashboards.html`) only sees the
plain, already aggregated objects this module returns, so adapting the
dashboard to a changed on-disk format is a change in this one file.

Artefacts read (``root`` = the data dir):

* ``transitions/<dataset_id>/`` -- ``manifest.json`` (kind, spec, summary,
  astar_audit, ...), the hive-partitioned ``configurations`` / ``transitions``
  tables (through :func:`rplan.dataset.read_table`) and the optional
  ``astar_audit.parquet``;
* ``plans/sets/<set_id>.json`` -- which plans one build made (through
  :func:`rplan.catalog.latest_set`): the page's plan is the default variant of
  the preset's newest set, the plan ``rplan plan show latest`` shows; the
  set's other variants are shown as variants;
* ``plans/<plan_id>/`` -- through :func:`rplan.plan.load_plan`, else (when it
  fails) the raw files: ``plan.json`` / ``manifest.json`` (dbms, table1,
  params, provenance, stats) and ``filters.parquet``; the manifest's
  ``preset``, ``variant``, ``dataset_id`` and ``created``; an optional variants
  comparison ``comparison.{parquet,json,csv}``;
* ``validation/<plan_id>/<run_id>/`` -- ``metrics.parquet`` (one row per
  episode), ``summary.json`` and/or ``manifest.json`` (provenance, times), and
  ``traces/`` (one table per traced episode, Parquet / CSV / JSON).

Everything is defensive: a missing or unreadable artefact becomes ``None`` or
an ``error`` string that the page shows, never an exception out of
:func:`collect`. Sampling uses fixed seeds so pages are deterministic.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass, field, is_dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from rplan import catalog
from rplan.dataset import read_table
from rplan.plan import load_plan as rplan_load_plan
from rplan.validation import wilson_interval

BEHAVIOURS = ("forward", "turn_left", "turn_right")
STATE_COLUMNS = ("d_rb", "a_rb", "d_rg", "a_rg", "d_bg", "a_bg")
#: The paper's Table 1: DBMs in each of its 8 SBMs.
PAPER_TABLE1 = (3, 7, 5, 8, 10, 10, 5, 2)
#: The paper's 120 x 80 px map (xmin, ymin, xmax, ymax) and the planner's searched world.
MAP_BOUNDS = (0.0, 0.0, 120.0, 80.0)
DEFAULT_ARENA = (-40.0, -40.0, 160.0, 120.0)
SEED = 0

#: Limits that keep a page small however large the data (aggregation happens here).
MAX_SCATTER_POINTS = 5000
MAX_FAILURE_EPISODES = 36
MAX_SAMPLE_EPISODES = 8
MAX_TRACE_FRAMES = 600
MAX_PATH_POINTS = 160
HEAT_CELL_PX = 20.0

TMP_PREFIX = ".tmp-"
_BASELINE_WORDS = ("open_loop", "open-loop", "openloop", "baseline")
_VARIANT_ORDER = ("radius", "radius_rule", "leader", "plan", "filter", "context", "single", "kmeans", "agglomerative",
                  "dbscan")


# --------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------


def _read_json(p: Path) -> dict | None:
    try:
        obj = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return obj if isinstance(obj, dict) else {"value": obj}


def _parse_time(v: Any) -> datetime | None:
    if v is None:
        return None
    if isinstance(v, (int, float)) and math.isfinite(v):
        try:
            return datetime.fromtimestamp(float(v), tz=timezone.utc)
        except (OverflowError, OSError, ValueError):
            return None
    if isinstance(v, str):
        s = v.strip().replace("Z", "+00:00")
        try:
            t = datetime.fromisoformat(s)
        except ValueError:
            return None
        return t if t.tzinfo else t.replace(tzinfo=timezone.utc)
    return None


def _first(d: dict | None, *keys: str) -> Any:
    """First present, non-empty value among dotted ``keys`` of ``d``."""
    if not d:
        return None
    for k in keys:
        cur: Any = d
        for part in k.split("."):
            if isinstance(cur, dict) and part in cur:
                cur = cur[part]
            else:
                cur = None
                break
        if cur not in (None, "", {}, []):
            return cur
    return None


def _time_of(*dicts: dict | None, keys=("created", "created_at")) -> datetime | None:
    """The first timestamp under ``keys``: ``created`` in artefact manifests, ``created_at`` in ``plan.json``."""
    for d in dicts:
        t = _parse_time(_first(d, *keys))
        if t is not None:
            return t
    return None


def _mtime(p: Path) -> datetime:
    try:
        return datetime.fromtimestamp(p.stat().st_mtime, tz=timezone.utc)
    except OSError:
        return datetime.fromtimestamp(0, tz=timezone.utc)


def short_id(x: Any, n: int = 16) -> str:
    """Ids as shown: content hashes cut to ``n`` characters (the full id is in the provenance blocks)."""
    s = "" if x is None else str(x)
    return s[:n] if len(s) > n + 4 and re.fullmatch(r"[0-9a-fA-F]+", s) else s


def fmt_time(t: datetime | None) -> str:
    return t.astimezone(timezone.utc).strftime("%Y-%m-%d %H:%M UTC") if t else "unknown"


def _dirs(parent: Path) -> list[Path]:
    if not parent.is_dir():
        return []
    return sorted(d for d in parent.iterdir() if d.is_dir() and not d.name.startswith((TMP_PREFIX, ".")))


def _preset_of(*dicts: dict | None) -> str | None:
    for d in dicts:
        # plan and run manifests and plan provenance: "preset"; dataset manifests and run summaries: the spec's name
        p = _first(d, "preset", "spec.name", "provenance.preset")
        if isinstance(p, str) and p:
            return p
    return None


def is_baseline(variant: str) -> bool:
    v = str(variant).lower()
    return any(w in v for w in _BASELINE_WORDS)


def order_variants(names: Iterable[str]) -> list[str]:
    """Plan variants first (radius rule, then the clustering ones), baselines last."""
    def key(n: str):
        low = str(n).lower()
        rank = next((i for i, w in enumerate(_VARIANT_ORDER) if low.startswith(w)), len(_VARIANT_ORDER))
        return (is_baseline(low), rank, low)
    return sorted({str(n) for n in names}, key=key)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval (:func:`rplan.validation.wilson_interval`; (0, 1) when n <= 0)."""
    return wilson_interval(int(k), int(n), z) if n > 0 else (0.0, 1.0)


# --------------------------------------------------------------------------
# datasets
# --------------------------------------------------------------------------


@dataclass
class DatasetInfo:
    dir: Path
    dataset_id: str
    manifest: dict
    preset: str | None
    created: datetime | None

    @property
    def rows(self) -> dict:
        return self.manifest.get("rows", {}) or {}


def find_datasets(root: Path) -> list[DatasetInfo]:
    out = []
    for d in _dirs(root / "transitions"):
        m = _read_json(d / "manifest.json")
        if m is None:
            continue
        out.append(DatasetInfo(d, str(m.get("dataset_id", d.name)), m, _preset_of(m), _time_of(m) or _mtime(d)))
    return out


@dataclass
class TransitionsView:
    """Aggregates of one dataset for the Transitions section."""

    info: DatasetInfo
    behaviour_mix: dict[str, float]
    segments: pd.Series | None  # configurations per number of segments (index: segments)
    cost_hist: tuple[np.ndarray, np.ndarray] | None  # (counts, edges), px
    n_solved: int
    summary: dict
    cspace: dict[str, dict]  # "rb"/"rg"/"bg" -> {x, y, behaviour, count, n_rows, n_distinct, sampled}
    audit: dict
    audit_excess: np.ndarray | None  # relative excess of A* over the optimum, per audited configuration
    errors: list[str] = field(default_factory=list)


def _read_table(d: Path, name: str, columns: list[str]) -> pd.DataFrame:
    return read_table(d, name, columns=columns)


def load_transitions(info: DatasetInfo, max_points: int = MAX_SCATTER_POINTS, seed: int = SEED) -> TransitionsView:
    errors: list[str] = []
    m = info.manifest
    summary = m.get("summary", {}) or {}
    segments = None
    cost_hist = None
    n_solved = int(summary.get("solved", 0) or 0)
    try:
        cf = _read_table(info.dir, "configurations", ["status", "cost", "segments"])
        solved = cf[cf.status == "solved"]
        n_solved = len(solved)
        segments = solved.segments.astype(np.int64).value_counts().sort_index()
        cost = solved.cost.to_numpy(float)
        cost = cost[np.isfinite(cost)]
        if len(cost):
            lo, hi = float(cost.min()), float(cost.max())
            cost_hist = np.histogram(cost, bins=40, range=(lo, hi if hi > lo else lo + 1.0))
    except Exception as e:  # noqa: BLE001 - the page says what failed
        errors.append(f"configurations table: {e}")

    mix = {k: float(v) for k, v in (summary.get("behaviour_mix") or {}).items()}
    cs: dict[str, dict] = {}
    try:
        tr = _read_table(info.dir, "transitions", ["behaviour", *STATE_COLUMNS])
        beh = tr.behaviour.astype(str)
        if not mix:
            mix = {k: float(v) for k, v in beh.value_counts(normalize=True).reindex(BEHAVIOURS).fillna(0).items()}
        rng = np.random.default_rng(seed)
        for key, (dc, ac) in {"rb": ("d_rb", "a_rb"), "rg": ("d_rg", "a_rg"), "bg": ("d_bg", "a_bg")}.items():
            g = (pd.DataFrame({"x": tr[ac].round(3), "y": tr[dc].round(3), "b": beh})
                 .groupby(["x", "y", "b"], sort=True).size().rename("count").reset_index())
            # one dot per distinct state: its total count, coloured by its most frequent behaviour
            tot = g.groupby(["x", "y"], sort=True)["count"].transform("sum")
            g = g.assign(total=tot, share=g["count"] / tot)
            g = (g.sort_values(["x", "y", "count", "b"], ascending=[True, True, False, True], kind="stable")
                 .drop_duplicates(["x", "y"]).reset_index(drop=True))
            n_distinct = len(g)
            sampled = n_distinct > max_points
            if sampled:
                g = g.iloc[np.sort(rng.choice(n_distinct, size=max_points, replace=False))]
            cs[key] = {"x": g.x.to_numpy(float), "y": g.y.to_numpy(float), "behaviour": g.b.to_numpy(str),
                       "count": g["total"].to_numpy(np.int64), "share": g["share"].to_numpy(float),
                       "mixed": float((g["share"] < 1).mean()) if n_distinct else 0.0,
                       "n_rows": int(len(tr)), "n_distinct": n_distinct,
                       "sampled": sampled, "x_col": ac, "y_col": dc}
        del tr
    except Exception as e:  # noqa: BLE001
        errors.append(f"transitions table: {e}")

    audit = m.get("astar_audit", {}) or {}
    excess = None
    p = info.dir / "astar_audit.parquet"
    if p.is_file():
        try:
            a = pd.read_parquet(p)
            if {"astar_cost", "optimal_cost"} <= set(a.columns):
                opt = a.optimal_cost.to_numpy(float)
                excess = np.where(opt > 0, (a.astar_cost.to_numpy(float) - opt) / np.where(opt > 0, opt, 1), 0.0)
            elif "excess" in a.columns:
                excess = a.excess.to_numpy(float)
        except Exception as e:  # noqa: BLE001
            errors.append(f"astar_audit.parquet: {e}")
    return TransitionsView(info, mix, segments, cost_hist, n_solved, summary, cs, audit, excess, errors)


# --------------------------------------------------------------------------
# plans
# --------------------------------------------------------------------------


@dataclass
class PlanInfo:
    dir: Path
    plan_id: str
    preset: str | None
    created: datetime | None
    dataset_id: str | None
    dbms: pd.DataFrame  # sbm, dbm, behaviour, support, n_prototypes
    table1: pd.DataFrame  # sbm, dbms
    provenance: dict
    params: dict
    stats: dict
    manifest: dict
    comparison: pd.DataFrame | None = None
    loaded_with: str = "files"
    error: str | None = None
    summary: dict = field(default_factory=dict)
    variant: str | None = None  # the manifest's variant name (radius, kmeans, ...); None for a plan of no set

    def matches(self, ref: str) -> bool:
        """Whether a plan reference (full id, short id or directory name) names this plan."""
        ref = str(ref)
        return bool(ref) and (ref in (self.plan_id, self.dir.name) or self.plan_id.startswith(ref)
                              or ref.startswith(self.dir.name) or self.dir.name.startswith(ref))

    @property
    def n_sbms(self) -> int:
        return int(len(self.table1))

    @property
    def n_dbms(self) -> int:
        return int(self.table1.dbms.sum()) if len(self.table1) else 0

    @property
    def code_version(self) -> str | None:
        return _first(self.manifest, "code_version") or _first(self.provenance, "code_version")


def _as_frame(obj: Any) -> pd.DataFrame | None:
    if obj is None:
        return None
    if isinstance(obj, pd.DataFrame):
        return obj.copy()
    if isinstance(obj, pd.Series):
        return obj.rename("dbms").rename_axis("sbm").reset_index()
    if isinstance(obj, list):
        if not obj:
            return pd.DataFrame()
        if all(isinstance(x, dict) for x in obj):
            return pd.DataFrame(obj)
        if all(isinstance(x, (int, float)) for x in obj):
            return pd.DataFrame({"sbm": np.arange(1, len(obj) + 1), "dbms": obj})
        return None
    if isinstance(obj, dict):
        if all(isinstance(v, list) for v in obj.values()) and len({len(v) for v in obj.values()}) == 1:
            return pd.DataFrame(obj)
        if all(isinstance(v, (int, float)) for v in obj.values()):
            return pd.DataFrame({"sbm": [int(re.sub(r"\D", "", str(k)) or i + 1) for i, k in enumerate(obj)],
                                 "dbms": list(obj.values())})
        if "rows" in obj:
            return _as_frame(obj["rows"])
    return None


def _norm_behaviour(col: pd.Series) -> pd.Series:
    if pd.api.types.is_numeric_dtype(col):
        lut = dict(enumerate(BEHAVIOURS))
        return col.astype("Int64").map(lambda v: lut.get(int(v), str(v)) if pd.notna(v) else "unknown").astype(str)
    return col.astype(str)


def _norm_dbms(df: pd.DataFrame | None) -> pd.DataFrame:
    cols = ["sbm", "dbm", "behaviour", "support", "n_prototypes"]
    if df is None or df.empty or "sbm" not in df.columns:
        return pd.DataFrame({c: pd.Series([], dtype=object if c == "behaviour" else np.int64) for c in cols})
    out = pd.DataFrame({"sbm": pd.to_numeric(df["sbm"], errors="coerce").fillna(0).astype(np.int64)})
    out["dbm"] = (pd.to_numeric(df["dbm"], errors="coerce").fillna(0).astype(np.int64) if "dbm" in df
                  else out.groupby("sbm").cumcount().to_numpy() + 1)
    if "behaviour" in df:
        out["behaviour"] = _norm_behaviour(df["behaviour"]).to_numpy()
    elif "behaviour_code" in df:
        out["behaviour"] = _norm_behaviour(df["behaviour_code"]).to_numpy()
    else:
        out["behaviour"] = "unknown"
    sup = next((c for c in ("support", "n_transitions", "transitions", "count") if c in df), None)
    out["support"] = pd.to_numeric(df[sup], errors="coerce").fillna(0).astype(np.int64).to_numpy() if sup else 1
    npc = next((c for c in ("n_prototypes", "filter_size", "n_states", "prototypes") if c in df), None)
    out["n_prototypes"] = pd.to_numeric(df[npc], errors="coerce").fillna(1).astype(np.int64).to_numpy() if npc else 1
    return out.sort_values(["sbm", "dbm"], kind="stable").reset_index(drop=True)


def _norm_table1(t: pd.DataFrame | None, dbms: pd.DataFrame) -> pd.DataFrame:
    """``sbm, dbms`` (this plan's DBMs per SBM, after consolidation) and ``dbms_before`` when known.

    Accepts :func:`rplan.consolidation.table1` (``sbm, dbms_before, dbms_after,
    paper``) and simpler ``sbm, dbms`` tables; trailing SBMs with no DBM (the
    padding to the paper's 8) are dropped.
    """
    out = None
    if t is not None and not t.empty:
        t = t.copy()
        t.columns = [str(c) for c in t.columns]
        low = {c.lower(): c for c in t.columns}
        sc = next((low[c] for c in ("sbm", "level", "sbm_level") if c in low), None)
        dc = next((low[c] for c in ("dbms_after", "dbms", "n_dbms", "dbm_count", "dbm", "count", "after")
                   if c in low), None)
        if dc is None and len(t.columns) == 1:
            dc = t.columns[0]
        if dc is not None:
            sbm = (pd.to_numeric(t[sc], errors="coerce") if sc else pd.Series(np.arange(1, len(t) + 1), index=t.index))
            out = pd.DataFrame({"sbm": sbm.fillna(0).astype(np.int64).to_numpy(),
                                "dbms": pd.to_numeric(t[dc], errors="coerce").fillna(0).astype(np.int64).to_numpy()})
            bc = next((low[c] for c in ("dbms_before", "before") if c in low), None)
            if bc is not None:
                out["dbms_before"] = pd.to_numeric(t[bc], errors="coerce").fillna(0).astype(np.int64).to_numpy()
            out = out.sort_values("sbm").reset_index(drop=True)
            keep = (out.dbms > 0) | (out.get("dbms_before", out.dbms) > 0)
            last = int(np.flatnonzero(keep.to_numpy())[-1]) + 1 if keep.any() else 0
            out = out.iloc[:last].reset_index(drop=True)
    if out is None or out.empty:
        if dbms.empty:
            return pd.DataFrame({"sbm": pd.Series([], dtype=np.int64), "dbms": pd.Series([], dtype=np.int64)})
        g = dbms.groupby("sbm").size()
        out = pd.DataFrame({"sbm": g.index.to_numpy(np.int64), "dbms": g.to_numpy(np.int64)})
    return out


def _dbms_from_doc(pj: dict) -> pd.DataFrame | None:
    """DBM rows of a ``plan.json``: flat ``dbms`` (table or records) or nested ``sbms[].dbms[]``."""
    flat = _first(pj, "dbms", "plan.dbms")
    if flat is not None:
        return _as_frame(flat)
    sbms = _first(pj, "sbms")
    if isinstance(sbms, list):
        rows = []
        for sb in sbms:
            if isinstance(sb, dict):
                for dm in sb.get("dbms", []) or []:
                    if isinstance(dm, dict):
                        rows.append({"sbm": sb.get("sbm"), **{k: v for k, v in dm.items()
                                                              if k not in ("filter", "filter_support")}})
        return pd.DataFrame(rows) if rows else None
    return None


def _read_any_table(d: Path, stems: Iterable[str]) -> pd.DataFrame | None:
    for stem in stems:
        for ext in (".parquet", ".json", ".csv"):
            p = d / f"{stem}{ext}"
            if not p.is_file():
                continue
            try:
                if ext == ".parquet":
                    return pd.read_parquet(p)
                if ext == ".csv":
                    return pd.read_csv(p)
                obj = json.loads(p.read_text())
                f = _as_frame(obj)
                if f is None and isinstance(obj, dict):
                    f = pd.DataFrame.from_dict(obj, orient="index").rename_axis("variant").reset_index()
                return f
            except Exception:  # noqa: BLE001
                continue
    return None


def load_plan(d: Path, datasets: dict[str, DatasetInfo] | None = None) -> PlanInfo | None:
    """A plan directory as a :class:`PlanInfo` (``None`` if it is no plan)."""
    manifest = _read_json(d / "manifest.json") or {}
    pj = _read_json(d / "plan.json") or {}
    if not manifest and not pj:
        if not any((d / n).exists() for n in ("plan.json", "manifest.json", "filters.parquet")):
            return None
        empty = _norm_dbms(None)
        return PlanInfo(d, d.name, None, _mtime(d), None, empty, _norm_table1(None, empty), {}, {}, {}, {},
                        error=f"plan {d.name}: unreadable plan.json / manifest.json")
    dbms_raw = table1_raw = None
    prov: dict = {}
    params: dict = {}
    stats: dict = {}
    plan_id = str(_first(manifest, "plan_id") or _first(pj, "plan_id") or d.name)
    loaded_with = "files"
    error = None
    try:  # the plan module's own loader
        plan = rplan_load_plan(d)
        dbms_raw = getattr(plan, "dbms", None)
        table1_raw = getattr(plan, "table1", None)
        prov = dict(getattr(plan, "provenance", None) or {})
        params = _jsonable(getattr(plan, "params", None))
        stats = dict(getattr(plan, "stats", None) or {})
        plan_id = str(getattr(plan, "plan_id", None) or plan_id)
        loaded_with = "rplan.plan.load_plan"
    except Exception as e:  # noqa: BLE001 - fall back to the raw files, say so
        error = f"rplan.plan.load_plan failed ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); read raw files"
    if dbms_raw is None:
        dbms_raw = _dbms_from_doc(pj)
        if dbms_raw is None:
            dbms_raw = _read_any_table(d, ("dbms",))
        if dbms_raw is None and (d / "filters.parquet").is_file():
            try:
                f = pd.read_parquet(d / "filters.parquet")
                if {"sbm", "dbm"} <= set(f.columns):
                    agg = {"n_prototypes": ("sbm", "size")}
                    if "behaviour" in f:
                        agg["behaviour"] = ("behaviour", "first")
                    elif "behaviour_code" in f:
                        agg["behaviour"] = ("behaviour_code", "first")
                    if "support" in f:
                        agg["support"] = ("support", "sum")
                    dbms_raw = f.groupby(["sbm", "dbm"]).agg(**agg).reset_index()
            except Exception as e:  # noqa: BLE001
                error = f"filters.parquet: {e}"
    if table1_raw is None:
        table1_raw = _first(pj, "table1") or _first(manifest, "table1", "summary.table1", "stats.table1")
    prov = prov or dict(_first(pj, "provenance") or _first(manifest, "provenance") or {})
    params = params or _jsonable(_first(pj, "params") or _first(manifest, "params") or {})
    stats = stats or dict(_first(pj, "stats") or _first(manifest, "stats") or {})
    summary = dict(getattr(plan, "summary", None) or {}) if loaded_with != "files" else {}
    summary = summary or dict(_first(pj, "summary") or _first(manifest, "summary") or {})
    dbms = _norm_dbms(_as_frame(dbms_raw) if not isinstance(dbms_raw, pd.DataFrame) else dbms_raw)
    table1 = _norm_table1(_as_frame(table1_raw), dbms)
    dataset_id = _first(manifest, "dataset_id") or _first(prov, "dataset_id")
    variant = _first(manifest, "variant") or _first(prov, "variant")
    preset = _preset_of(manifest, pj, {"provenance": prov})
    if preset is None and dataset_id and datasets and str(dataset_id) in datasets:
        preset = datasets[str(dataset_id)].preset
    comparison = _read_any_table(d, ("comparison", "variants", "consolidation"))
    return PlanInfo(d, plan_id, preset, _time_of(manifest, pj, prov) or _mtime(d),
                    str(dataset_id) if dataset_id else None, dbms, table1, prov, params, stats, manifest,
                    comparison, loaded_with, error, summary, str(variant) if variant else None)


def _jsonable(obj: Any) -> dict:
    if obj is None:
        return {}
    if isinstance(obj, dict):
        return obj
    if hasattr(obj, "to_dict"):
        try:
            return dict(obj.to_dict())
        except Exception:  # noqa: BLE001
            pass
    if is_dataclass(obj):
        try:
            return asdict(obj)
        except Exception:  # noqa: BLE001
            pass
    return {"value": str(obj)}


def find_plans(root: Path, datasets: dict[str, DatasetInfo]) -> list[PlanInfo]:
    out = []
    for d in _dirs(root / "plans"):
        try:
            p = load_plan(d, datasets)
        except Exception as e:  # noqa: BLE001 - one bad plan must not hide the others
            p = PlanInfo(d, d.name, None, _mtime(d), None, _norm_dbms(None), _norm_table1(None, _norm_dbms(None)),
                         {}, {}, {}, {}, error=f"unreadable plan: {e}")
        if p is not None:
            out.append(p)
    return out


# --------------------------------------------------------------------------
# validation runs
# --------------------------------------------------------------------------


@dataclass
class RunInfo:
    dir: Path
    run_id: str
    plan_id: str
    preset: str | None
    started: datetime | None
    finished: datetime | None
    summary: dict
    manifest: dict

    @property
    def code_version(self) -> str | None:
        return _first(self.summary, "code_version", "provenance.code_version") or _first(self.manifest, "code_version")

    @property
    def seeds(self) -> Any:
        return _first(self.summary, "seeds", "seed", "spec.seed") or _first(self.manifest, "seeds", "seed")


def find_plan(plans: Iterable[PlanInfo], *refs: str) -> PlanInfo | None:
    for ref in refs:
        hit = [p for p in plans if p.matches(ref)]
        if len(hit) == 1:
            return hit[0]
    return None


def find_runs(root: Path, plans: list[PlanInfo]) -> list[RunInfo]:
    out = []
    for pd_ in _dirs(root / "validation"):
        for d in _dirs(pd_):
            summary = _read_json(d / "summary.json") or {}
            manifest = _read_json(d / "manifest.json") or {}
            if not summary and not manifest and not (d / "metrics.parquet").is_file():
                continue
            plan_id = str(_first(manifest, "plan_id") or _first(summary, "plan_id") or pd_.name)
            preset = _preset_of(summary, manifest)
            if preset is None:
                p = find_plan(plans, plan_id, pd_.name)
                preset = p.preset if p else None
            started = _time_of(summary, manifest, keys=("started",)) or _mtime(d)
            finished = _time_of(summary, manifest, keys=("finished",))
            out.append(RunInfo(d, str(_first(summary, "run_id") or _first(manifest, "run_id") or d.name), plan_id,
                               preset, started, finished, summary, manifest))
    return sorted(out, key=lambda r: (r.started or _mtime(r.dir), r.run_id))


_ALIASES = {
    "variant": ("variant", "policy", "plan_variant", "method"),
    "robot_x": ("robot_x", "robot_x0", "start_robot_x", "x0"),
    "robot_y": ("robot_y", "robot_y0", "start_robot_y", "y0"),
}


def _episode_key(variant: str, suite: str, ci: Any) -> str:
    return f"{variant}:{suite}:{ci}"


def load_metrics(run: RunInfo, default_variant: str = "plan") -> tuple[pd.DataFrame | None, str | None]:
    """Normalised per-episode metrics of a run: ``variant, suite, success, failure, time_s, ...``."""
    p = run.dir / "metrics.parquet"
    if not p.is_file():
        alt = next((run.dir / n for n in ("metrics.csv", "episodes.parquet") if (run.dir / n).is_file()), None)
        if alt is None:
            return None, "no metrics.parquet"
        p = alt
    try:
        m = pd.read_csv(p) if p.suffix == ".csv" else pd.read_parquet(p)
    except Exception as e:  # noqa: BLE001
        return None, f"{p.name}: unreadable ({e})"
    for canon, names in _ALIASES.items():
        if canon not in m:
            src = next((n for n in names if n in m), None)
            if src is not None:
                m[canon] = m[src]
    if "variant" not in m:
        m["variant"] = str(_first(run.summary, "variant", "policy") or default_variant)
    m["variant"] = m["variant"].astype(str)
    if "suite" not in m:
        m["suite"] = "all"
    m["suite"] = m["suite"].astype(str)
    if "success" not in m:
        return None, f"{p.name}: no success column"
    m["success"] = m["success"].astype(bool)
    m["failure"] = (m["failure"].fillna("").astype(str) if "failure" in m else "")
    m.loc[m.success, "failure"] = ""
    m.loc[~m.success & (m.failure == ""), "failure"] = "unknown"
    if "config_index" not in m:
        m["config_index"] = np.arange(len(m))
    # start positions: from a configs table of the run when the metrics do not carry them
    if "robot_x" not in m or "goal_x" not in m:
        cfg = next((pd.read_parquet(run.dir / n) for n in ("suites.parquet", "configs.parquet", "suite.parquet",
                                                            "episodes_config.parquet") if (run.dir / n).is_file()), None)
        if cfg is not None and "config_index" in cfg:
            keep = [c for c in cfg.columns if c not in m.columns or c in ("config_index", "suite")]
            on = ["config_index"] + (["suite"] if "suite" in cfg.columns and "suite" in keep else [])
            try:
                m = m.merge(cfg[keep].drop_duplicates(on), on=on, how="left")
            except Exception:  # noqa: BLE001
                pass
    return m, None


@dataclass
class SuiteStat:
    variant: str
    suite: str
    n: int
    k: int
    rate: float
    lo: float
    hi: float
    time_median: float | None
    time_p95: float | None
    failures: dict[str, int]


SUITE_ORDER = ("lattice", "unseen", "outside_map", "robustness")


def suite_rank(s: str) -> int:
    return SUITE_ORDER.index(s) if s in SUITE_ORDER else len(SUITE_ORDER)


def suite_stats(m: pd.DataFrame) -> list[SuiteStat]:
    out = []
    for (v, s), g in m.groupby(["variant", "suite"], sort=False):
        n, k = len(g), int(g.success.sum())
        lo, hi = wilson(k, n)
        t = g.loc[g.success, "time_s"].to_numpy(float) if "time_s" in g else np.zeros(0)
        t = t[np.isfinite(t)]
        fails = g.loc[~g.success, "failure"].value_counts()
        out.append(SuiteStat(str(v), str(s), n, k, k / n if n else float("nan"), lo, hi,
                             float(np.median(t)) if len(t) else None, float(np.percentile(t, 95)) if len(t) else None,
                             {str(a): int(b) for a, b in fails.items()}))
    return out


@dataclass
class Episode:
    key: str
    variant: str
    config_index: int
    suite: str
    subset: str
    success: bool
    failure: str
    time_s: float | None
    goal: tuple[float, float] | None
    arena: tuple[float, float, float, float]
    trace: pd.DataFrame  # t, robot_x, robot_y, heading_deg, box_x, box_y, behaviour, sbm, dbm, distance
    frames_total: int


_TRACE_ALIASES = {
    "t": ("t", "time", "time_s"),
    "heading_deg": ("heading_deg", "heading", "robot_heading", "robot_heading_deg"),
    "robot_x": ("robot_x", "rx", "x"),
    "robot_y": ("robot_y", "ry", "y"),
    "box_x": ("box_x", "bx"),
    "box_y": ("box_y", "by"),
    "distance": ("distance", "filter_distance"),
}


def _trace_files(run: RunInfo) -> list[Path]:
    d = run.dir / "traces"
    files = []
    if d.is_dir():
        files = sorted(p for p in d.rglob("*") if p.is_file() and p.suffix in (".parquet", ".csv", ".json")
                       and not p.name.startswith(TMP_PREFIX))
    single = run.dir / "traces.parquet"
    if single.is_file():
        files.append(single)
    return files


def _read_trace_file(p: Path) -> pd.DataFrame:
    if p.suffix == ".parquet":
        return pd.read_parquet(p)
    if p.suffix == ".csv":
        return pd.read_csv(p)
    obj = json.loads(p.read_text())
    if isinstance(obj, dict) and "trace" in obj:
        obj = obj["trace"]
    return pd.DataFrame(obj)


def trace_index(run: RunInfo, variants: list[str], suites: list[str] = ()) -> dict[tuple, Any]:
    """``{(variant | "*", suite | "*", config_index): source}`` for every traced episode (traces unread).

    Layouts understood: ``traces/[<variant>/][<suite>/]<n>.parquet`` (or ``.csv`` /
    ``.json``; a file stem like ``radius-12`` or ``episode_12`` also works) and
    one table ``traces.parquet`` / ``traces/*.parquet`` with a ``config_index``
    column (and optionally ``variant`` / ``policy`` and ``suite``).
    """
    out: dict[tuple, Any] = {}
    vset, sset = set(variants), set(suites)
    for p in _trace_files(run):
        rel = p.relative_to(run.dir)
        nums = re.findall(r"\d+", p.stem)
        parts = list(rel.parts[1:-1]) if rel.parts[0] == "traces" else []
        prefix = re.sub(r"[-_]?(config|episode|ep)?[-_]?\d+$", "", p.stem)
        v = next((x for x in parts if x in vset), None) or (prefix if prefix in vset else None)
        su = next((x for x in parts if x in sset), None) or (prefix if prefix in sset else None)
        cols: list[str] = []
        try:
            if p.suffix == ".parquet":
                cols = pq.ParquetFile(p).schema_arrow.names
        except Exception:  # noqa: BLE001
            continue
        if "config_index" not in cols and nums and p.name != "traces.parquet":
            out[(v or "*", su or "*", int(nums[-1]))] = p
            continue
        try:  # one table holding one or several episodes
            t = (pd.read_parquet(p, columns=[c for c in ("config_index", "variant", "policy", "suite") if c in cols])
                 if p.suffix == ".parquet" else _read_trace_file(p))
            if "config_index" not in t:
                continue
            vc = "variant" if "variant" in t else ("policy" if "policy" in t else None)
            sc = "suite" if "suite" in t else None
            keys = t[[c for c in ("config_index", vc, sc) if c]].drop_duplicates()
            for _, r in keys.iterrows():
                vv = str(r[vc]) if vc else (v or "*")
                ss = str(r[sc]) if sc else (su or "*")
                out[(vv, ss, int(r["config_index"]))] = (p, int(r["config_index"]), r[vc] if vc else None,
                                                        r[sc] if sc else None)
        except Exception:  # noqa: BLE001
            continue
    return out


def _normalise_trace(t: pd.DataFrame) -> pd.DataFrame:
    t = t.copy()
    for canon, names in _TRACE_ALIASES.items():
        if canon not in t:
            src = next((n for n in names if n in t), None)
            if src is not None:
                t[canon] = t[src]
    if "t" not in t:
        t["t"] = np.arange(len(t)) * 0.1
    for c in ("robot_x", "robot_y", "box_x", "box_y"):
        if c not in t:
            raise ValueError(f"trace has no {c} column")
    if "heading_deg" not in t:
        t["heading_deg"] = 0.0
    if "behaviour" in t:
        b = t["behaviour"]
        if not pd.api.types.is_numeric_dtype(b):
            lut = {n: i for i, n in enumerate(BEHAVIOURS)}
            lut.update({"stop": -1})
            b = b.astype(str).map(lambda s: lut.get(s, -1))
        t["behaviour"] = pd.to_numeric(b, errors="coerce").fillna(-1).astype(np.int64)
    else:
        t["behaviour"] = -1
    for c in ("sbm", "dbm"):
        t[c] = pd.to_numeric(t[c], errors="coerce").fillna(-1).astype(np.int64) if c in t else -1
    t["distance"] = pd.to_numeric(t["distance"], errors="coerce") if "distance" in t else np.nan
    keep = ["t", "robot_x", "robot_y", "heading_deg", "box_x", "box_y", "behaviour", "sbm", "dbm", "distance"]
    extra = [c for c in STATE_COLUMNS if c in t]
    return t[keep + extra].reset_index(drop=True)


def _goal_from_trace(t: pd.DataFrame) -> tuple[float, float] | None:
    if not {"d_rg", "a_rg"} <= set(t.columns) or t.empty:
        return None
    r = t.iloc[0]
    a = math.radians(float(r.heading_deg) + float(r.a_rg))
    return (float(r.robot_x) + float(r.d_rg) * math.cos(a), float(r.robot_y) + float(r.d_rg) * math.sin(a))


def load_episode(key: str, src: Any, row: pd.Series | None, variant: str) -> Episode:
    if isinstance(src, tuple):
        p, ci, vv, ss = src
        t = _read_trace_file(p)
        sel = t["config_index"] == ci
        vc = "variant" if "variant" in t else ("policy" if "policy" in t else None)
        if vc and vv is not None:
            sel &= t[vc].astype(str) == str(vv)
        if "suite" in t and ss is not None:
            sel &= t["suite"].astype(str) == str(ss)
        t = t[sel]
    else:
        t = _read_trace_file(src)
    t = _normalise_trace(t)
    get = (lambda c, d=None: row[c] if (row is not None and c in row.index and pd.notna(row[c])) else d)
    goal = None
    if get("goal_x") is not None and get("goal_y") is not None:
        goal = (float(get("goal_x")), float(get("goal_y")))
    else:
        goal = _goal_from_trace(t)
    arena = DEFAULT_ARENA
    if all(get(c) is not None for c in ("arena_xmin", "arena_ymin", "arena_xmax", "arena_ymax")):
        arena = tuple(float(get(c)) for c in ("arena_xmin", "arena_ymin", "arena_xmax", "arena_ymax"))
    else:
        xs = np.concatenate([t.robot_x, t.box_x, [goal[0]] if goal else []])
        ys = np.concatenate([t.robot_y, t.box_y, [goal[1]] if goal else []])
        if len(xs) and (xs.min() < arena[0] or xs.max() > arena[2] or ys.min() < arena[1] or ys.max() > arena[3]):
            arena = (min(arena[0], xs.min() - 20), min(arena[1], ys.min() - 20),
                     max(arena[2], xs.max() + 20), max(arena[3], ys.max() + 20))
    ci = int(get("config_index", re.findall(r"\d+", key)[-1] if re.findall(r"\d+", key) else -1))
    success = bool(get("success", False))
    return Episode(key, variant, ci, str(get("suite", "")), str(get("subset", "")), success,
                   str(get("failure", "") or ""), float(get("time_s")) if get("time_s") is not None else None,
                   goal, arena, t, len(t))


@dataclass
class ValidationView:
    run: RunInfo
    metrics: pd.DataFrame
    variants: list[str]
    primary: str
    stats: list[SuiteStat]
    heat: dict | None
    episodes: list[Episode]
    failures_total: int
    failures_traced: int
    failures_shown: int
    untraced_failures: pd.DataFrame  # variant, config_index, suite, failure of failures without an embedded trace
    errors: list[str] = field(default_factory=list)


def _heat(m: pd.DataFrame, cell: float = HEAT_CELL_PX) -> dict | None:
    if not {"robot_x", "robot_y"} <= set(m.columns):
        return None
    x = pd.to_numeric(m.robot_x, errors="coerce").to_numpy(float)
    y = pd.to_numeric(m.robot_y, errors="coerce").to_numpy(float)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return None
    x, y, s = x[ok], y[ok], m.success.to_numpy(bool)[ok]
    # bins centred on lattice points: a lattice start (multiples of the cell) sits in its bin's middle
    x0 = math.floor(min(x.min(), MAP_BOUNDS[0]) / cell - 0.5) * cell + cell / 2
    y0 = math.floor(min(y.min(), MAP_BOUNDS[1]) / cell - 0.5) * cell + cell / 2
    x1 = math.ceil(max(x.max(), MAP_BOUNDS[2]) / cell + 0.5) * cell - cell / 2
    y1 = math.ceil(max(y.max(), MAP_BOUNDS[3]) / cell + 0.5) * cell - cell / 2
    xe = np.arange(x0, x1 + cell / 2, cell)
    ye = np.arange(y0, y1 + cell / 2, cell)
    n, _, _ = np.histogram2d(x, y, bins=[xe, ye])
    k, _, _ = np.histogram2d(x, y, bins=[xe, ye], weights=s.astype(float))
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(n > 0, k / n, np.nan)
    return {"x_edges": xe, "y_edges": ye, "n": n.T, "rate": rate.T, "episodes": int(ok.sum())}


def load_validation(run: RunInfo, plan_variant: str = "plan", max_failures: int = MAX_FAILURE_EPISODES,
                    max_samples: int = MAX_SAMPLE_EPISODES, seed: int = SEED) -> tuple[ValidationView | None, str | None]:
    m, err = load_metrics(run, plan_variant)
    if m is None:
        return None, err
    errors: list[str] = []
    variants = order_variants(m.variant.unique())
    primary = next((v for v in variants if not is_baseline(v)), variants[0])
    stats = suite_stats(m)
    order = {v: i for i, v in enumerate(variants)}
    stats.sort(key=lambda s: (order.get(s.variant, 99), suite_rank(s.suite), s.suite))
    heat = _heat(m[m.variant == primary])

    idx = trace_index(run, variants, list(m.suite.unique()))
    # config_index unique across suites (as rplan.validation numbers them) or only within a suite
    unique_ci = not m.duplicated(["variant", "config_index"]).any()

    def src_for(v: str, su: str, ci: int):
        anyv = v == primary or len(variants) == 1
        for key in ((v, su, ci), (v, "*", ci) if unique_ci else None, ("*", su, ci) if anyv else None,
                    ("*", "*", ci) if anyv and unique_ci else None):
            if key is not None and key in idx:
                return idx[key]
        return None

    fails = m[~m.success]
    traced_fail, untraced = [], []
    for _, r in fails.iterrows():
        s = src_for(r.variant, r.suite, int(r.config_index))
        (traced_fail if s is not None else untraced).append((r, s))
    traced_fail.sort(key=lambda rs: (order.get(rs[0].variant, 99), suite_rank(str(rs[0].suite)), str(rs[0].suite),
                                     int(rs[0].config_index)))
    # over the panel limit, take failures round-robin over (variant, suite) so each one shows
    groups: dict[tuple, list] = {}
    for rs in traced_fail:
        groups.setdefault((rs[0].variant, rs[0].suite), []).append(rs)
    picked: list = []
    queues = [list(g) for g in groups.values()]
    while len(picked) < max_failures and any(queues):
        for q in queues:
            if q and len(picked) < max_failures:
                picked.append(q.pop(0))
    keep = {id(rs) for rs in picked}
    shown_fail = [rs for rs in traced_fail if id(rs) in keep]
    over = [rs for rs in traced_fail if id(rs) not in keep]
    succ = [(r, src_for(r.variant, r.suite, int(r.config_index))) for _, r in m[m.success].iterrows()]
    succ = [(r, s) for r, s in succ if s is not None]
    rng = np.random.default_rng(seed)
    if len(succ) > max_samples:
        succ = [succ[i] for i in sorted(rng.choice(len(succ), size=max_samples, replace=False))]
    episodes = []
    for r, s in [*succ, *shown_fail]:
        try:
            episodes.append(load_episode(_episode_key(r.variant, r.suite, int(r.config_index)), s, r, r.variant))
        except Exception as e:  # noqa: BLE001
            errors.append(f"trace of episode {r.variant}/{int(r.config_index)}: {e}")
    un = pd.DataFrame([{"variant": r.variant, "config_index": int(r.config_index), "suite": r.suite,
                        "failure": r.failure, "traced": s is not None}
                       for r, s in [*untraced, *over]],
                      columns=["variant", "config_index", "suite", "failure", "traced"])
    return ValidationView(run, m, variants, primary, stats, heat, episodes, int(len(fails)), len(traced_fail),
                          len(shown_fail), un, errors), None


@dataclass
class HistoryPoint:
    run_id: str
    plan_id: str
    started: datetime | None
    stats: list[SuiteStat]


def _stats_from_summary(summary: dict, default_variant: str) -> list[SuiteStat]:
    """Per (variant, suite) numbers of a ``summary.json``: ``{variant: {"suites": {...}}}``,
    ``{"variants": {...}}`` or a flat ``{"suites": {suite: {...}}}``."""
    per_variant = _first(summary, "variants")
    if not isinstance(per_variant, dict):
        per_variant = {k: v for k, v in summary.items() if isinstance(v, dict) and isinstance(v.get("suites"), dict)}
    if not per_variant:
        flat = _first(summary, "suites", "per_suite")
        per_variant = {default_variant: {"suites": flat}} if isinstance(flat, dict) else {}
    out = []
    for var, block in per_variant.items():
        suites = block.get("suites", block) if isinstance(block, dict) else {}
        for s, v in (suites or {}).items():
            if isinstance(v, dict) and "n" in v:
                n = int(v.get("n") or 0)
                k = int(v.get("successes", round((v.get("success_rate") or 0) * n)))
                lo, hi = (v.get("success_ci95") or wilson(k, n))[:2]
                out.append(SuiteStat(str(var), str(s), n, k, k / n if n else float("nan"), float(lo), float(hi),
                                     v.get("time_median_s"), v.get("time_p95_s"), v.get("failures") or {}))
    return out


def load_history(runs: list[RunInfo], plan_variant: str = "plan") -> list[HistoryPoint]:
    out = []
    for r in runs:
        m, _ = load_metrics(r, plan_variant)
        if m is not None:
            st = suite_stats(m)
        else:  # fall back on the summary's per-suite numbers
            st = _stats_from_summary(r.summary, plan_variant)
        if st:
            out.append(HistoryPoint(r.run_id, r.plan_id, r.started, st))
    return out


# --------------------------------------------------------------------------
# everything, per preset
# --------------------------------------------------------------------------


@dataclass
class PresetView:
    name: str
    dataset: DatasetInfo | None
    transitions: TransitionsView | None
    plan: PlanInfo | None
    validation: ValidationView | None
    validation_error: str | None
    run: RunInfo | None
    history: list[HistoryPoint]
    runs: list[RunInfo]
    plans: list[PlanInfo]
    datasets: list[DatasetInfo]
    #: the preset's newest plan set (:func:`rplan.catalog.latest_set`), whose default variant is ``plan``
    plan_set: dict | None = None
    #: the set's other variants, by variant name (``None``: listed in the set, not readable on disk)
    variants: dict[str, PlanInfo | None] = field(default_factory=dict)
    #: why ``plan`` is what it is when it is not a plan set's default (or why there is none)
    plan_note: str | None = None

    @property
    def slug(self) -> str:
        return slug(self.name)


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-.") or "preset"


def _latest(items, key):
    items = list(items)
    return max(items, key=key) if items else None


@dataclass
class Catalogue:
    root: Path
    datasets: list[DatasetInfo]
    plans: list[PlanInfo]
    runs: list[RunInfo]

    def presets(self) -> list[str]:
        names = {x.preset for x in [*self.datasets, *self.plans, *self.runs] if x.preset}
        try:
            from pipeline.spec import preset_names
            names |= set(preset_names())
        except Exception:  # noqa: BLE001 - the dashboard works without the pipeline package
            pass
        return sorted(names, key=lambda n: (n != "paper", n != "paper-sample", n))


def catalogue(root: Path) -> Catalogue:
    root = Path(root)
    ds = find_datasets(root)
    by_id = {d.dataset_id: d for d in ds}
    plans = find_plans(root, by_id)
    runs = find_runs(root, plans)
    return Catalogue(root, ds, plans, runs)


def _plan_variant_label(plan: PlanInfo | None) -> str:
    if plan is None:
        return "plan"
    v = plan.variant or _first(plan.params, "consolidation.method", "method")
    return str(v) if isinstance(v, str) and v else "plan"


def _t_key(x) -> datetime:
    return x.created or datetime.fromtimestamp(0, tz=timezone.utc)


def _plan_by_id(cat: Catalogue, plan_id: str) -> PlanInfo | None:
    return next((p for p in cat.plans if plan_id in (p.plan_id, p.dir.name)), None)


def choose_plan(cat: Catalogue, preset: str) -> tuple[PlanInfo | None, dict | None, dict, str | None]:
    """``(plan, plan_set, variants, note)``: the plan ``rplan plan show latest --preset P`` shows.

    That is the default variant of the preset's newest plan set
    (:func:`rplan.catalog.latest_set`); the set's other variants come back by
    name in ``variants``. A preset with plans but no plan set (plans written
    outside the plan stage) shows its newest plan, and ``note`` says so.
    """
    s = catalog.latest_set(cat.root, preset)
    if s is None:
        plan = _latest([p for p in cat.plans if p.preset == preset], _t_key)
        note = (f"No plan set of preset {preset} under plans/sets/: showing the newest plan of the preset."
                if plan is not None else None)
        return plan, None, {}, note
    pid = catalog.default_plan_id(s)
    plan = _plan_by_id(cat, pid)
    variants = {name: _plan_by_id(cat, v) for name, v in sorted((s.get("variants") or {}).items()) if v != pid}
    note = None if plan is not None else (f"Plan set {s.get('set_id')} names default plan {pid}, "
                                          "which is not readable under plans/.")
    return plan, s, variants, note


def _plan_run(plan: PlanInfo | None, runs: list[RunInfo]) -> RunInfo | None:
    """The latest validation run of ``plan`` (runs are sorted by start time); never another plan's run."""
    own = [r for r in runs if plan is not None and (plan.matches(r.plan_id) or plan.matches(r.dir.parent.name))]
    return own[-1] if own else None


def preset_view(cat: Catalogue, preset: str, heavy: bool = True) -> PresetView:
    """The plan ``rplan plan show latest`` shows for ``preset``, its dataset and validation, with aggregates.

    ``heavy=False`` skips reading tables (for the index page).
    """
    dsets = [d for d in cat.datasets if d.preset == preset]
    plans = [p for p in cat.plans if p.preset == preset]
    runs = [r for r in cat.runs if r.preset == preset]
    plan, plan_set, variants, note = choose_plan(cat, preset)
    run = _plan_run(plan, runs)
    dataset = None
    ds_id = plan.dataset_id if plan is not None else (plan_set or {}).get("dataset_id")
    if ds_id:
        dataset = next((d for d in cat.datasets if d.dataset_id == ds_id), None)
    dataset = dataset or _latest(dsets, _t_key)
    tv = vv = verr = None
    hist: list[HistoryPoint] = []
    if heavy:
        if dataset is not None:
            tv = load_transitions(dataset)
        label = _plan_variant_label(plan)
        if run is not None:
            vv, verr = load_validation(run, label)
        hist = load_history(runs, label)
    return PresetView(preset, dataset, tv, plan, vv, verr, run, hist, runs, plans, dsets, plan_set, variants, note)
