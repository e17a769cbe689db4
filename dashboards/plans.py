"""The Plan section's data: plan manifests for listings, :func:`rplan.plan.load_plan` for the page's plan.

A plan directory is read two ways, both typed: its ``manifest.json``
(:class:`rplan.store.manifests.PlanManifest`: id, variant, preset, dataset, row counts)
for every listing, and the whole plan (:func:`rplan.plan.load_plan`, which checks
the files against the manifest) only for the plan a page shows. The variants
comparison is the plan set's ``comparison`` (what ``comparison.parquet`` holds).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

from rplan.plan import Plan, load_plan
from rplan.store.catalog import Entry
from rplan.store.manifests import PlanManifest, PlanSet

from .common import parse_time


@dataclass
class PlanInfo:
    dir: Path
    plan_id: str
    manifest: PlanManifest
    preset: str | None
    created: datetime | None
    dataset_id: str | None
    variant: str | None
    plan: Plan | None = None  # loaded: the page's plan only
    error: str | None = None
    comparison: pd.DataFrame | None = None

    def matches(self, ref: str) -> bool:
        """Whether a plan reference (full id or a prefix of it) names this plan."""
        return bool(ref) and self.plan_id.startswith(str(ref))

    @property
    def dbms(self) -> pd.DataFrame:
        """``sbm, dbm, behaviour, support, n_prototypes, ...`` (:data:`rplan.plan.model.DBM_COLUMNS`)."""
        return self.plan.dbms if self.plan is not None else pd.DataFrame(
            {c: pd.Series([], dtype=np.int64) for c in ("sbm", "dbm", "support", "n_prototypes")}
        ).assign(behaviour=pd.Series([], dtype=object))

    @property
    def table1(self) -> pd.DataFrame:
        """``sbm, dbms, dbms_before``: this plan's DBMs per SBM after and before consolidation
        (rplan's Table 1 without the padding to the paper's 8 SBMs)."""
        t = self.plan.table1 if self.plan is not None else pd.DataFrame(columns=["sbm", "dbms_before", "dbms_after"])
        t = pd.DataFrame({"sbm": t.sbm.astype(np.int64), "dbms": t.dbms_after.astype(np.int64),
                          "dbms_before": t.dbms_before.astype(np.int64)})
        keep = ((t.dbms > 0) | (t.dbms_before > 0)).to_numpy()
        last = int(np.flatnonzero(keep)[-1]) + 1 if keep.any() else 0
        return t.iloc[:last].reset_index(drop=True)

    @property
    def n_sbms(self) -> int | None:
        return self.plan.n_sbms if self.plan is not None else None

    @property
    def n_dbms(self) -> int | None:
        return int(len(self.plan.dbms)) if self.plan is not None else self.manifest.rows.get("dbms")

    @property
    def n_filter_states(self) -> int | None:
        return int(len(self.plan.prototypes)) if self.plan is not None else self.manifest.rows.get("filter_states")

    @property
    def code_version(self) -> str | None:
        return self.manifest.code_version

    @property
    def provenance(self) -> dict:
        return self.plan.provenance if self.plan is not None else {}

    @property
    def params(self) -> dict:
        return self.plan.params if self.plan is not None else {}

    @property
    def summary(self) -> dict:
        return self.plan.summary if self.plan is not None else {}

    @property
    def stats(self) -> dict:
        return self.plan.stats if self.plan is not None else {}


def plan_info(e: Entry[PlanManifest]) -> PlanInfo:
    m = e.manifest
    return PlanInfo(e.path, m.plan_id, m, m.preset, parse_time(m.created), m.dataset_id, m.variant)


def with_plan(p: PlanInfo, plan_set: PlanSet | None) -> PlanInfo:
    """``p`` with its plan loaded (or the one-line reason it could not be) and its set's comparison."""
    try:
        p.plan = load_plan(p.dir)
    except Exception as e:  # noqa: BLE001 - the page says why
        p.error = f"plan {p.plan_id}: {str(e).splitlines()[0] if str(e) else type(e).__name__}"
    if plan_set is not None and plan_set.default == p.plan_id and plan_set.comparison:
        p.comparison = pd.DataFrame(plan_set.comparison)
    return p
