"""The one check of an artefact directory, for every reader that must trust one: ``rplan verify``,
``rplan build`` (its up-to-date check and its reuse of a dataset, a plan or a validation run),
``rplan plan list``, ``rplan plan show`` (:func:`checked_plan`) and the dashboard (through
:class:`rplan.store.catalog.Catalog`'s listings).

First the store's check (:func:`rplan.store.artefact.check`: the manifest sealed and at its
address, every file's size and SHA-256, nothing unlisted). A seal is a checksum, so an edit that
also rewrites the manifest's sizes, digests and ``self_sha256`` passes it; what such an edit cannot
keep is the agreement between the manifest and the tables, so then, per kind, everything the
manifest says of the content is recomputed from the content:

- a dataset (:func:`rplan.store.dataset.verify`): each partition's rows from its Parquet footer,
  each table's rows, ``summary`` and ``astar_audit`` recomputed from the tables;
- a plan (:func:`plan_check`): the plan loaded in full (:func:`rplan.plan.io.load_plan`: its id
  recomputed from its content is its directory's name, each SBM's support the sum of its DBMs', the
  filters' hash, JSON no deeper than :data:`rplan.store.jsonio.MAX_JSON_DEPTH`), then the
  manifest's ``rows`` and the provenance it copies equal to the plan's, and a default plan's
  ``comparison.parquet`` equal to its plan set's ``comparison`` (:func:`comparison_check`; without
  the set file, its own rows' figures the plan's);
- a validation run (:func:`run_check`): ``metrics`` and ``suites`` rows from their footers,
  ``episodes_run`` the metrics' rows, the ``traces`` list the trace files there, each trace's rows
  its episode's ``ticks``, and ``summary.json``'s per-variant figures recomputed from the metrics.

It sits in the physics layer because a validation run's figures are physics' (:mod:`rplan.physics.metrics`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import pandas as pd
import pyarrow.parquet as pq

from rplan.physics.metrics import summarise_by_variant
from rplan.plan.io import load_plan
from rplan.plan.model import Plan
from rplan.store import artefact, dataset, jsonio
from rplan.store.artefact import MANIFEST
from rplan.store.catalog import COMPARISON, METRICS, SUITES, SUMMARY, TRACES, Catalog
from rplan.store.set_files import read_plan_set

#: The manifest fields a plan's manifest copies from its ``plan.json`` provenance.
PLAN_PROVENANCE = ("preset", "dataset_id", "plan_set", "variant")


def check(directory: str | Path) -> dict:
    """The manifest of a sound artefact (any kind); a one-line ``ValueError`` naming the first problem."""
    d = Path(directory)
    try:
        kind = artefact.read_manifest(d).get("kind")
    except ValueError:
        artefact.check(d)  # the store's one-line error, naming what to do
        raise
    deep: Callable[[Path], dict] | None = {"transitions-dataset": dataset.verify, "plan": plan_check,
                                           "validation-run": run_check}.get(kind)  # type: ignore[arg-type]
    if deep is None:
        raise ValueError(f"{d / MANIFEST}: unknown artefact kind {kind!r}")
    return deep(d)


def problems(directory: str | Path) -> list[str]:
    """Every problem of an artefact, one line each (empty when sound): every file off its manifest
    (:func:`rplan.store.artefact.verify`), else the first thing the content does not give (:func:`check`)."""
    found = artefact.verify(directory)
    if found:
        return found
    try:
        check(directory)
    except ValueError as e:
        return [str(e)]
    return []


def plan_check(directory: Path) -> dict:
    """A published plan loaded in full (every file checked first) and its manifest's figures recomputed
    from it; its manifest."""
    return _plan_manifest(directory, load_plan(directory))


def checked_plan(directory: str | Path) -> Plan:
    """The plan of ``directory``, loaded once: a published one only if it passes :func:`plan_check`
    (a bare :func:`rplan.plan.io.save_plan` directory has no manifest to hold to its content)."""
    d = Path(directory)
    plan = load_plan(d)
    if (d / MANIFEST).is_file():
        _plan_manifest(d, plan)
    return plan


def _plan_manifest(directory: Path, plan: Plan) -> dict:
    """The manifest of the published ``plan`` (loaded from ``directory``), each figure it copies checked."""
    m = artefact.read_manifest(directory)
    where = directory / MANIFEST
    artefact.check_derived(where, "plan_id", m.get("plan_id"), plan.plan_id)
    rows = {"dbms": int(len(plan.dbms)), "filter_states": int(len(plan.prototypes))}
    if "episode" in plan.prototypes.columns:  # a grown plan: its added states carry their training episode
        rows["added_states"] = int(plan.prototypes.episode.notna().sum())
    artefact.check_derived(where, "rows", m.get("rows"), rows)
    # a grown plan keeps its parent's plan set and variant in its provenance; its manifest names its own
    own = ("plan_set", "variant") if plan.provenance.get("parent_plan_id") else ()
    for key in PLAN_PROVENANCE:
        if key in plan.provenance and key not in own:
            artefact.check_derived(where, key, m.get(key), plan.provenance[key])
    comparison_check(directory, plan, m)
    return m


def comparison_check(directory: Path, plan: Plan, m: dict) -> None:
    """A default plan's ``comparison.parquet`` (the variants side by side) is what its plan set recorded of
    them; without the set file (a plan copied alone), each row that names the plan has its counts."""
    f = directory / COMPARISON
    if not f.is_file():
        return
    try:
        table = pd.read_parquet(f)
    except Exception as e:  # noqa: BLE001 - any parse failure is a corrupt file
        raise ValueError(f"{f}: corrupt Parquet file ({type(e).__name__})") from None
    rows = json.loads(jsonio.canonical_json(jsonio.json_safe(table.to_dict(orient="records"))))
    set_file = Catalog(directory.parent.parent).set_file(str(m.get("plan_set")))
    recorded = None
    if m.get("plan_set") and set_file.is_file():
        try:
            recorded = read_plan_set(set_file).get("comparison")
        except ValueError:  # the set's own problem, reported as the set's: this plan is checked as if alone
            recorded = None
    if recorded is not None and len(rows) != len(recorded):
        raise ValueError(f"{f}: {len(rows)} rows, its plan set {set_file.name} records {len(recorded)} "
                         "(edited since it was written?)")
    for i, row in enumerate(rows):
        if recorded is not None and row != recorded[i]:
            raise ValueError(f"{f}: row {i} ({row.get('variant')}) is not what its plan set {set_file.name} records "
                             "(edited since it was written?)")
        if row.get("plan_id") == plan.plan_id:
            artefact.check_derived(f, f"{row.get('variant')}", {k: row.get(k) for k in ("dbms", "filter_states")},
                                   {"dbms": int(len(plan.dbms)), "filter_states": int(len(plan.prototypes))})


def _rows(p: Path) -> int:
    try:
        return int(pq.ParquetFile(p).metadata.num_rows)
    except Exception as e:  # noqa: BLE001 - any parse failure is a corrupt file
        raise ValueError(f"{p}: corrupt Parquet file ({type(e).__name__})") from None


def run_check(directory: Path) -> dict:
    """A validation run's tables' rows and its summary's figures recomputed; its manifest."""
    m = artefact.check(directory)
    where = directory / MANIFEST
    n_metrics = _rows(directory / METRICS)
    artefact.check_derived(where, "rows", m.get("rows"), {"metrics": n_metrics, "suites": _rows(directory / SUITES)})
    if "episodes_run" in m:
        artefact.check_derived(where, "episodes_run", m["episodes_run"], n_metrics)
    try:
        metrics = pd.read_parquet(directory / METRICS)
        derived = summarise_by_variant(metrics)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{directory / METRICS}: unreadable metrics ({type(e).__name__}: {e})") from None
    _traces_check(directory, m, metrics)
    summary = directory / SUMMARY
    try:
        claimed = jsonio.loads(summary.read_text(), summary)
    except (OSError, ValueError) as e:
        raise ValueError(f"{summary}: unreadable ({str(e).splitlines()[0] if str(e) else type(e).__name__})") from None
    if not isinstance(claimed, dict):
        raise ValueError(f"{summary}: not a JSON object")
    artefact.check_derived(summary, "variants", claimed.get("variants"), derived)
    return m


def _traces_check(directory: Path, m: dict, metrics: pd.DataFrame) -> None:
    """The manifest's ``traces`` are the trace files there, each ``traces/<variant>/<config_index>.parquet``
    one row per tick of its episode (the metrics' ``ticks``)."""
    there = sorted(str(p.relative_to(directory)) for p in (directory / TRACES).rglob("*.parquet"))
    if "traces" in m:
        artefact.check_derived(directory / MANIFEST, "traces", m["traces"], there)
    if not there or "ticks" not in metrics.columns:
        return
    ticks = {(str(v), int(c)): int(t) for v, c, t in zip(metrics.variant, metrics.config_index, metrics.ticks)}
    for rel in there:
        p = directory / rel
        want = ticks.get((p.parent.name, int(p.stem))) if p.stem.isdigit() else None
        if want is None:
            raise ValueError(f"{p}: a trace of no episode of the metrics")
        if (n := _rows(p)) != want:
            raise ValueError(f"{p}: {n} rows, its episode's metrics say {want} ticks (edited since it was written?)")
