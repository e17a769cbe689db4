"""Validation runs: typed manifests and summaries for listings and history, metrics for the page's run.

A run (``validation/<plan_id>/<run_id>/``) is read through
:class:`rplan.store.manifests.ValidationManifest` and :class:`rplan.store.manifests.ValidationSummary`
(``summary.json``: per variant and suite, episodes, successes, Wilson interval,
times, failures). Only the run a page shows has its ``metrics.parquet`` read
(one row per episode, in the columns :func:`pipeline.validation_steps.publish`
writes), for the heat map, the time chart and picking episodes to draw.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import pandas as pd

from rplan.physics.params import PhysicsParams
from rplan.store.catalog import METRICS, Catalog, Entry
from rplan.store.manifests import ValidationManifest, ValidationSummary

from .common import is_baseline, order_variants, parse_time, suite_rank, wilson

METRIC_COLUMNS = ("variant", "config_index", "suite", "subset", "success", "failure", "time_s", "robot_x", "robot_y",
                  "heading_deg", "box_x", "box_y", "goal_x", "goal_y")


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
    #: executed behaviours by provenance (``None``: the run predates provenance counts)
    provenance: dict[str, int] | None = None
    plan_share: float | None = None


@dataclass
class RunInfo:
    dir: Path
    run_id: str
    plan_id: str
    preset: str | None
    started: datetime | None
    finished: datetime | None
    manifest: ValidationManifest
    summary: ValidationSummary | None
    error: str | None = None

    @property
    def code_version(self) -> str | None:
        return self.manifest.code_version

    @property
    def physics(self) -> PhysicsParams:
        return PhysicsParams(**(self.manifest.validation_spec.get("physics") or {}))

    def stats(self) -> list[SuiteStat]:
        """Per (variant, suite) numbers of ``summary.json``, plan variants first."""
        if self.summary is None:
            return []
        out = []
        for var in order_variants(self.summary.variants):
            for s, v in sorted(self.summary.variants[var].suites.items(), key=lambda kv: (suite_rank(kv[0]), kv[0])):
                lo, hi = v.success_ci95 or wilson(v.successes, v.n)
                out.append(SuiteStat(var, s, v.n, v.successes, v.successes / v.n if v.n else float("nan"), lo, hi,
                                     v.time_median_s, v.time_p95_s, dict(v.failures), v.provenance_counts,
                                     v.plan_decision_share))
        return out

    @property
    def is_ablation(self) -> bool:
        """Whether this is an ablation run (``rplan validate --ablation``: its variants are the ladder's rungs)."""
        return self.summary is not None and bool(self.summary.ablation)

    def overall(self) -> str | None:
        """``"97.0% of 200 (radius)"``: the first plan variant over every suite."""
        st = self.stats()
        names = order_variants({s.variant for s in st})
        if not names:
            return None
        v = next((n for n in names if not is_baseline(n)), names[0])
        n, k = sum(s.n for s in st if s.variant == v), sum(s.k for s in st if s.variant == v)
        return f"{k / n:.1%} of {n} ({v})" if n else None


def run_info(cat: Catalog, e: Entry[ValidationManifest]) -> RunInfo:
    m = e.manifest
    summary, err = None, None
    try:
        summary = cat.run_summary(e.path)
    except ValueError as x:
        err = str(x)
    return RunInfo(e.path, m.run_id, m.plan_id, m.preset, parse_time(m.started), parse_time(m.finished), m, summary,
                   err)


def load_metrics(run: RunInfo) -> tuple[pd.DataFrame | None, str | None]:
    """The run's per-episode metrics (:data:`METRIC_COLUMNS`), or ``(None, why not)``."""
    p = run.dir / METRICS
    try:
        m = pd.read_parquet(p, columns=list(METRIC_COLUMNS))
    except Exception as e:  # noqa: BLE001 - a damaged run is shown as such
        return None, f"{p.name}: unreadable ({str(e).splitlines()[0] if str(e) else type(e).__name__})"
    m = m.astype({"variant": str, "suite": str, "subset": str, "success": bool})
    m["failure"] = m.failure.fillna("").astype(str)
    return m, None


@dataclass
class HistoryPoint:
    run_id: str
    plan_id: str
    started: datetime | None
    stats: list[SuiteStat]


def load_history(runs: list[RunInfo]) -> list[HistoryPoint]:
    """Every run's per-suite numbers, from its ``summary.json`` (no metrics read)."""
    return [HistoryPoint(r.run_id, r.plan_id, r.started, st) for r in runs if (st := r.stats())]
