"""The Transitions section's data: the dataset manifest's summary and small tables only.

Read per dataset (``transitions/<dataset_id>/``, through :class:`rplan.store.catalog.Catalog`):

* ``manifest.json`` (:class:`rplan.store.manifests.DatasetManifest`): rows, behaviour mix,
  segment and cost statistics, the A* audit numbers;
* the ``configurations`` table, three columns (``status, cost, segments``: one row
  per configuration, about a tenth of the transitions) for the two histograms;
* ``astar_audit.parquet`` (``excess``; a few hundred rows at most);
* ``cspace_summary.parquet`` (:data:`rplan.store.cspace_stats.CSPACE_SUMMARY`, written by the dataset stage with
  :func:`write_cspace_summary`) for the configuration-space chart. A dataset
  published without one gets it computed once from the transitions table into
  the dashboard's cache (``dashboard/cache/``, keyed by the content-addressed
  dataset id), so only the first build of such a dataset reads the transitions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

from rplan.store.catalog import ASTAR_AUDIT, Catalog, Entry
from rplan.store.cspace_stats import CSPACE_SUMMARY, PAIRS
from rplan.store.dataset import read_table, write_cspace_summary
from rplan.store.manifests import DatasetManifest

from .common import MAX_SCATTER_POINTS, SEED, parse_time


@dataclass
class DatasetInfo:
    dir: Path
    dataset_id: str
    manifest: DatasetManifest
    preset: str | None
    created: datetime | None

    @property
    def rows(self) -> dict[str, int]:
        return self.manifest.rows


def dataset_info(e: Entry[DatasetManifest]) -> DatasetInfo:
    m = e.manifest
    return DatasetInfo(e.path, m.dataset_id, m, m.preset, parse_time(m.created))


@dataclass
class TransitionsView:
    """Aggregates of one dataset for the Transitions section."""

    info: DatasetInfo
    behaviour_mix: dict[str, float]
    segments: pd.Series | None  # configurations per number of segments (index: segments)
    cost_hist: tuple[np.ndarray, np.ndarray] | None  # (counts, edges), px
    n_solved: int
    cspace: dict[str, dict]  # "rb"/"rg"/"bg" -> {x, y, behaviour, count, share, n_rows, n_distinct, sampled, ...}
    audit_excess: np.ndarray | None  # relative excess of A* over the optimum, per audited configuration
    cspace_source: str = ""
    errors: list[str] = field(default_factory=list)

    @property
    def summary(self):
        return self.info.manifest.summary

    @property
    def audit(self):
        return self.info.manifest.astar_audit


def _cspace_table(cat: Catalog, info: DatasetInfo) -> tuple[pd.DataFrame, str]:
    own = info.dir / CSPACE_SUMMARY
    if own.is_file():
        return pd.read_parquet(own), f"{CSPACE_SUMMARY} of the dataset"
    cached = cat.dashboard_cache / f"cspace-{info.dataset_id}.parquet"
    if not cached.is_file():
        write_cspace_summary(info.dir, cached)
    return pd.read_parquet(cached), "computed once from the transitions table (the dataset has no summary)"


def _panels(s: pd.DataFrame, n_rows: int, max_points: int, seed: int) -> dict[str, dict]:
    rng = np.random.default_rng(seed)
    out = {}
    for key, (dc, ac) in PAIRS.items():
        g = s[s.pair == key].reset_index(drop=True)
        n_distinct = len(g)
        sampled = n_distinct > max_points
        if sampled:
            g = g.iloc[np.sort(rng.choice(n_distinct, size=max_points, replace=False))]
        out[key] = {"x": g.a.to_numpy(float), "y": g.d.to_numpy(float), "behaviour": g.behaviour.to_numpy(str),
                    "count": g["count"].to_numpy(np.int64), "share": g["share"].to_numpy(float),
                    "mixed": float((g["share"] < 1).mean()) if n_distinct else 0.0, "n_rows": n_rows,
                    "n_distinct": n_distinct, "sampled": sampled, "x_col": ac, "y_col": dc}
    return out


def _histograms(d: Path) -> tuple[pd.Series, tuple[np.ndarray, np.ndarray] | None, int]:
    cf = read_table(d, "configurations", columns=["status", "cost", "segments"])
    solved = cf[cf.status == "solved"]
    segments = solved.segments.astype(np.int64).value_counts().sort_index()
    cost = solved.cost.to_numpy(float)
    cost = cost[np.isfinite(cost)]
    hist = None
    if len(cost):
        lo, hi = float(cost.min()), float(cost.max())
        hist = np.histogram(cost, bins=40, range=(lo, hi if hi > lo else lo + 1.0))
    return segments, hist, int(len(solved))


def load_transitions(cat: Catalog, info: DatasetInfo, max_points: int = MAX_SCATTER_POINTS,
                     seed: int = SEED) -> TransitionsView:
    errors: list[str] = []
    m = info.manifest
    segments, cost_hist, n_solved = None, None, m.summary.solved
    try:
        segments, cost_hist, n_solved = _histograms(info.dir)
    except Exception as e:  # noqa: BLE001 - the page says what failed
        errors.append(f"configurations table: {e}")
    cs: dict[str, dict] = {}
    source = ""
    try:
        table, source = _cspace_table(cat, info)
        cs = _panels(table, int(m.rows.get("transitions", m.summary.transitions)), max_points, seed)
    except Exception as e:  # noqa: BLE001
        errors.append(f"configuration-space summary: {e}")
    excess = None
    p = info.dir / ASTAR_AUDIT
    if m.astar_audit.n and p.is_file():
        try:
            excess = pd.read_parquet(p, columns=["excess"]).excess.to_numpy(float)
        except Exception as e:  # noqa: BLE001
            errors.append(f"{ASTAR_AUDIT}: {e}")
    mix = {k: float(v) for k, v in m.summary.behaviour_mix.items()}
    return TransitionsView(info, mix, segments, cost_hist, n_solved, cs, excess, source, errors)
