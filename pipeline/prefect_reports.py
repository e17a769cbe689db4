"""The build's reports on Prefect's UI (Prefect artifacts): stable keys per preset, one version per run.

Two words, on purpose: an *artifact* (American spelling, Prefect's) is a record in Prefect's
API shown on its UI's Artifacts page, made here; an *artefact* (ours) is a file tree in the
data dir (a dataset, a plan, a validation run: :mod:`rplan.store.artefact`, laid out by
:mod:`rplan.store.catalog`). The artifacts only summarise artefacts and point at them.

Each function publishes one artifact (or two) under a key made from the
preset name, e.g. ``paper-transitions-summary``; every flow run adds a new
version under the same key, so ``prefect artifact inspect paper-transitions-summary``
(or the UI's Artifacts page) shows the history of every run.

========================================  ========  ==========================================
key                                       type      function
========================================  ========  ==========================================
``<preset>-transitions-summary``          table     :func:`publish_transitions_summary`
``<preset>-table-1``                      markdown  :func:`publish_table1`
``<preset>-variants``                     table     :func:`publish_variants`
``<preset>-validation-metrics``           table     :func:`publish_validation`
``<preset>-validation-report``            markdown  :func:`publish_validation`
``<preset>-dashboard``                    link      :func:`publish_dashboard_link`
========================================  ========  ==========================================

They are called from inside a flow or task. Outside any run (plain Python,
the CLI's ``transitions summary``) they do nothing and return ``None``: Prefect
itself would still create a run-less artifact there (and warn that this is
deprecated), starting an ephemeral API server if none is configured. They never
fail the run: a missing input or an API error is logged as a warning and the
function returns ``None``. On success they return the artifact ids.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Callable, TypeVar
from uuid import UUID

from prefect.artifacts import create_link_artifact, create_markdown_artifact, create_table_artifact
from prefect.context import FlowRunContext, TaskRunContext
from prefect.logging import get_logger, get_run_logger

from rplan.store import artefact

KEY_RE = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")  # Prefect: lowercase letters, numbers and dashes
TABLE1_COLUMNS = ("sbm", "dbms_before", "dbms_after", "paper")
F = TypeVar("F", bound=Callable[..., Any])


def preset_slug(preset: str) -> str:
    """``paper_sample`` / ``Paper Sample`` / ``paper.v2`` -> ``paper-sample`` / ``paper-v2``."""
    s = re.sub(r"[^a-z0-9]+", "-", str(preset).lower()).strip("-")
    return s or "spec"


def artifact_key(preset: str, what: str) -> str:
    key = f"{preset_slug(preset)}-{preset_slug(what)}"
    assert KEY_RE.match(key), key
    return key


def in_run() -> bool:
    """True inside a flow or task run (where an artifact belongs to that run)."""
    return FlowRunContext.get() is not None or TaskRunContext.get() is not None


def _log():
    try:
        return get_run_logger()
    except Exception:  # noqa: BLE001 - no run context
        return get_logger("rplan.artifacts")


def _never_fails(fn: F) -> F:
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if not in_run():
            return None
        try:
            return fn(*args, **kwargs)
        except Exception as e:  # noqa: BLE001 - artifacts are reports; the run's result does not depend on them
            msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
            _log().warning("artifact %s not published: %s: %s", fn.__name__.removeprefix("publish_"),
                           type(e).__name__, msg)
            return None

    return wrapper  # type: ignore[return-value]


# --- formatting -----------------------------------------------------------
def _clean(v: Any) -> Any:
    """JSON-safe scalar (numpy -> Python, NaN/inf -> None, containers -> compact JSON)."""
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        try:
            v = v.item()
        except (ValueError, AttributeError):
            pass
    if isinstance(v, float):
        return None if not math.isfinite(v) else round(v, 6)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v, default=str, sort_keys=True)
    if v is None or isinstance(v, (bool, int, str)):
        return v
    return str(v)


def _flatten(d: Mapping, prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.extend(_flatten(v, name + "."))
        else:
            out.append((name, v))
    return out


def _records(df) -> list[dict[str, Any]]:
    return [{str(k): _clean(v) for k, v in row.items()} for row in df.to_dict(orient="records")]


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–"
        return f"{v:,.0f}" if v.is_integer() and abs(v) >= 1000 else (f"{v:.4g}" if abs(v) < 1000 else f"{v:,.1f}")
    if isinstance(v, int) and not isinstance(v, bool):
        return f"{v:,}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: list[dict[str, Any]], columns: list[str] | None = None) -> str:
    """A GitHub-flavoured Markdown table (no third-party dependency)."""
    if not rows:
        return "_(no rows)_\n"
    cols = columns or list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---:" if _numeric(rows, c) else "---" for c in cols) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def _numeric(rows, col) -> bool:
    vals = [r.get(col) for r in rows if r.get(col) is not None]
    return bool(vals) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)


def _manifest(dataset: str | Path | Mapping) -> tuple[dict, str]:
    if isinstance(dataset, Mapping):
        return dict(dataset), str(dataset.get("dataset_id", "?"))
    return artefact.read_manifest(dataset), str(Path(dataset))


# --- the artifacts ----------------------------------------------------------
@_never_fails
def publish_transitions_summary(preset: str, dataset: str | Path | Mapping) -> UUID | None:
    """Table ``<preset>-transitions-summary`` from a dataset's manifest (``summary``, ``astar_audit``).

    ``dataset``: the dataset directory (its manifest is read) or the manifest dict.
    """
    m, where = _manifest(dataset)
    rows: list[dict[str, Any]] = [
        {"section": "dataset", "metric": "dataset_id", "value": m.get("dataset_id")},
        {"section": "dataset", "metric": "spec_hash", "value": m.get("spec_hash")},
        {"section": "dataset", "metric": "code_version", "value": m.get("code_version")},
        {"section": "dataset", "metric": "created", "value": m.get("created")},
    ]
    for name, v in _flatten(m.get("summary") or {}):
        rows.append({"section": "summary", "metric": name, "value": _clean(v)})
    for name, v in _flatten(m.get("astar_audit") or {}):
        rows.append({"section": "astar_audit", "metric": name, "value": _clean(v)})
    for name, v in _flatten(m.get("timings_s") or {}):
        rows.append({"section": "timings_s", "metric": name, "value": _clean(v)})
    s = m.get("summary") or {}
    desc = (f"Transitions dataset {m.get('dataset_id')} of spec {preset!r}: {_fmt(s.get('configurations'))} "
            f"configurations, {_fmt(s.get('transitions'))} transitions ({where})")
    return create_table_artifact(table=rows, key=artifact_key(preset, "transitions-summary"), description=desc)


@_never_fails
def publish_table1(preset: str, table1, note: str = "") -> UUID | None:
    """Markdown ``<preset>-table-1``: our Table 1 (SBMs and DBMS before / after) beside the paper's.

    ``table1``: a DataFrame with columns ``sbm, dbms_before, dbms_after, paper``
    (further columns are shown after them).
    """
    missing = [c for c in TABLE1_COLUMNS if c not in table1.columns]
    if missing:
        raise ValueError(f"table1 lacks column(s) {', '.join(missing)} (has {', '.join(map(str, table1.columns))})")
    rows = _records(table1)
    for r in rows:
        a, p = r.get("dbms_after"), r.get("paper")
        if isinstance(a, (int, float)) and isinstance(p, (int, float)) and not isinstance(p, bool):
            r["after - paper"] = _clean(a - p)
    cols = list(TABLE1_COLUMNS) + [c for c in rows[0] if c not in TABLE1_COLUMNS] if rows else list(TABLE1_COLUMNS)
    md = f"# Table 1 ({preset})\n\nOurs (DBMS before and after merging) beside the paper's figures.\n\n"
    md += markdown_table(rows, cols)
    if note:
        md += f"\n{note}\n"
    return create_markdown_artifact(markdown=md, key=artifact_key(preset, "table-1"),
                                    description=f"Table 1 of {preset!r} beside the paper")


@_never_fails
def publish_variants(preset: str, variants, description: str = "") -> UUID | None:
    """Table ``<preset>-variants``: one row per variant (a DataFrame, columns as given)."""
    return create_table_artifact(table=_records(variants), key=artifact_key(preset, "variants"),
                                 description=description or f"Variant comparison of {preset!r}")


VALIDATION_COLUMNS = ("suite", "n", "successes", "success_rate", "ci95_low", "ci95_high", "time_median_s",
                      "time_p95_s", "robot_path_median_px", "box_path_median_px", "final_distance_median_px",
                      "switches_median", "failures")


def _validation_rows(summary: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for suite, s in summary.items():
        ci = s.get("success_ci95") or [None, None]
        r = {"suite": suite, **{k: _clean(v) for k, v in s.items() if k not in ("success_ci95", "failures")}}
        r["ci95_low"], r["ci95_high"] = _clean(ci[0]), _clean(ci[1])
        fails = s.get("failures") or {}
        r["failures"] = ", ".join(f"{k} {v}" for k, v in sorted(fails.items(), key=lambda kv: -kv[1])) or "none"
        rows.append({c: r.get(c) for c in VALIDATION_COLUMNS} | {k: v for k, v in r.items() if k not in VALIDATION_COLUMNS})
    return rows


@_never_fails
def publish_validation(preset: str, summary: Mapping[str, Mapping[str, Any]]) -> list[UUID] | None:
    """Table ``<preset>-validation-metrics`` and markdown ``<preset>-validation-report``.

    ``summary``: per suite, the dict of :func:`rplan.physics.metrics.summarise`
    (``n``, ``successes``, ``success_rate``, ``success_ci95``, ``failures``, ...).
    """
    rows = _validation_rows(summary)
    t = create_table_artifact(table=rows, key=artifact_key(preset, "validation-metrics"),
                              description=f"Validation metrics of {preset!r}, per suite")
    md = [f"# Validation of {preset}\n"]
    for r in rows:
        rate = r.get("success_rate")
        lo, hi = r.get("ci95_low"), r.get("ci95_high")
        pct = f"{rate:.1%}" if isinstance(rate, (int, float)) else "–"
        ci = f" (95% CI {lo:.1%}–{hi:.1%})" if isinstance(lo, (int, float)) and isinstance(hi, (int, float)) else ""
        md.append(f"- **{r['suite']}**: {r.get('successes', '–')} of {r.get('n', '–')} succeeded, {pct}{ci}; "
                  f"median time {_fmt(r.get('time_median_s'))} s; failures: {r['failures']}")
    cols = [c for c in VALIDATION_COLUMNS if c != "failures" and any(r.get(c) is not None for r in rows)]
    md.append("\n" + markdown_table(rows, cols))
    m = create_markdown_artifact(markdown="\n".join(md), key=artifact_key(preset, "validation-report"),
                                 description=f"Validation report of {preset!r}")
    return [t, m]


@_never_fails
def publish_dashboard_link(preset: str, path: str | Path, text: str | None = None) -> UUID | None:
    """Link ``<preset>-dashboard`` to the dashboard (a local path becomes a ``file://`` URI; URLs are kept)."""
    p = str(path)
    link = p if re.match(r"^[a-z][a-z0-9+.-]*://", p) else Path(p).expanduser().resolve().as_uri()
    # the path is in the text too: browsers may refuse to open file:// links from the Prefect UI's page
    return create_link_artifact(link=link, link_text=text or f"{preset} dashboard: {p}",
                                key=artifact_key(preset, "dashboard"), description=f"Dashboard of {preset!r} ({link})")
