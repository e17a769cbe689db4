"""The Validation section's honesty panels: who made the decisions, and the ablation ladder.

Both read the run's ``summary.json`` through :class:`rplan.store.manifests.ValidationSummary`
(per variant and suite: ``provenance_counts`` and ``plan_decision_share``, which
:func:`rplan.physics.metrics.summarise` derives from ``metrics.parquet``'s ``decisions``
and ``prov_<provenance>`` columns; an ablation run's ``ablation`` and ``rungs``). A run
written before those keys existed shows "not in this run", never a guess.
"""

from __future__ import annotations

import pandas as pd

from rplan.physics.decisions import PROVENANCES

from .charts_validation import provenance_chart
from .common import order_variants
from .validation_runs import RunInfo, SuiteStat
from .tables import pct, tbl

NOT_IN_RUN = "not in this run"


def _share(s: SuiteStat, p: str) -> str:
    total = sum(s.provenance.values())
    k = s.provenance.get(p, 0)
    return f"{pct(k / total)} ({k:,})" if total else "–"


def provenance_context(stats: list[SuiteStat]) -> dict:
    """The provenance chart and table of every (variant, suite) with counts; ``in_run`` False when none has any."""
    rows = [s for s in stats if s.provenance is not None]
    if not rows:
        return {"in_run": False, "chart": None, "table": None}
    names = list(PROVENANCES) + sorted({p for s in rows for p in s.provenance} - set(PROVENANCES))
    df = pd.DataFrame([{"variant": s.variant, "suite": s.suite, "decisions": sum(s.provenance.values()),
                        **{("plan-made" if p == "plan" else p): _share(s, p) for p in names}} for s in rows],
                      dtype=object)
    return {"in_run": True, "chart": provenance_chart(rows), "table": tbl(df, left=["variant", "suite"])}


def _rung_order(run: RunInfo, stats: list[SuiteStat]) -> list[str]:
    listed = [str(r.get("name")) for r in (run.summary.rungs or []) if r.get("name")]
    return list(dict.fromkeys([*listed, *order_variants(s.variant for s in stats)]))


def ladder_context(run: RunInfo, stats: list[SuiteStat]) -> dict | None:
    """An ablation run's ladder (rung x suite: success, interval, median time, plan-decision share); else ``None``."""
    if not run.is_ablation:
        return None
    by_rung = {r: [s for s in stats if s.variant == r] for r in _rung_order(run, stats)}
    df = pd.DataFrame([{"rung": r, "suite": s.suite, "episodes": s.n, "success": f"{pct(s.rate)} ({s.k}/{s.n})",
                        "95% interval": f"{pct(s.lo)} – {pct(s.hi)}", "median time (s)": s.time_median,
                        "plan-decision share": NOT_IN_RUN if s.provenance is None else pct(s.plan_share)}
                       for r, rows in by_rung.items() for s in rows], dtype=object)
    measures = [(str(r.get("name")), str(r.get("measures") or "")) for r in (run.summary.rungs or [])]
    return {"table": tbl(df, left=["rung", "suite"]) if len(df) else None, "measures": measures}
