"""Prefect flows: ``build-plan`` (every stage) and, later, ``validate-plan``.

Tasks are thin adapters over :mod:`pipeline.stages`. Caching is by artefact
id, not by Prefect's input hashing (``cache_policy=NO_CACHE``): a stage whose
content-addressed output already exists is skipped and the run says so.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Literal

from prefect import flow, get_run_logger, task
from prefect.cache_policies import NO_CACHE
from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner

from rplan import artefact

from . import artifacts, stages
from .paths import data_root, transitions_dir
from .spec import Spec, load_spec

RunnerKind = Literal["threads", "processes", "dask"]


def _task(name: str, **kw):
    return task(name=name, cache_policy=NO_CACHE, persist_result=False, **kw)


@_task("enumerate")
def t_enumerate(spec: Spec, staging: str) -> list:
    return stages.stage_enumerate(spec, Path(staging))


@_task("search")
def t_search(spec: Spec, staging: str, goals: list) -> dict:
    return stages.stage_search(spec, Path(staging), [tuple(g) for g in goals])


@_task("extract")
def t_extract(spec: Spec, staging: str, goals: list, _searched: dict) -> dict:
    return stages.stage_extract(spec, Path(staging), [tuple(g) for g in goals])


@_task("astar-audit")
def t_audit(spec: Spec, staging: str) -> dict:
    return stages.stage_audit(spec, Path(staging))


@_task("publish-dataset")
def t_publish(spec: Spec, staging: str, final: str, extracted: list, searched: list, audit: dict, started: float) -> str:
    return str(stages.stage_publish(spec, Path(staging), Path(final), extracted, searched, audit, started))


def share_api_url() -> None:
    """Point process / Dask workers at this run's API server (else each starts a temporary one)."""
    if os.environ.get("PREFECT_API_URL"):
        return
    from prefect.context import FlowRunContext

    ctx = FlowRunContext.get()
    url = getattr(getattr(ctx, "client", None), "api_url", None)
    if url:
        os.environ["PREFECT_API_URL"] = str(url).rstrip("/")


def task_runner(kind: RunnerKind, workers: int = 2, address: str | None = None):
    if kind != "threads":
        share_api_url()
    if kind == "threads":
        return ThreadPoolTaskRunner(max_workers=workers)
    if kind == "processes":
        return ProcessPoolTaskRunner(max_workers=workers)
    if kind == "dask":
        from prefect_dask import DaskTaskRunner

        if address:
            return DaskTaskRunner(address=address)
        return DaskTaskRunner(cluster_kwargs={"n_workers": workers, "threads_per_worker": 1, "processes": True,
                                              "dashboard_address": None})
    raise ValueError(f"unknown task runner {kind!r}")


def _dataset_stages(spec: Spec, root: str) -> str:
    """Enumerate, search (chunked by goal), extract, audit, publish."""
    log = get_run_logger()
    root_p = Path(root)
    final = transitions_dir(root_p, spec.dataset_id())
    if artefact.is_complete(final):
        stages.open_dataset(final)
        log.info("transitions %s: reused (inputs unchanged)", final.name)
        return str(final)
    artefact.clean_stale(final.parent)
    started = time.perf_counter()
    with artefact.building(final) as staging:
        chunks = t_enumerate(spec, str(staging))
        log.info("enumerate: %d goal chunks", len(chunks))
        audit_f = t_audit.submit(spec, str(staging))
        searched_f = [t_search.submit(spec, str(staging), c) for c in chunks]
        extracted_f = [t_extract.submit(spec, str(staging), c, s) for c, s in zip(chunks, searched_f)]
        extracted, searched = [], []
        for n, (s, e) in enumerate(zip(searched_f, extracted_f), 1):
            searched.append(s.result())
            extracted.append(e.result())
            log.info("search+extract: chunk %d/%d done (%d configurations)", n, len(chunks), searched[-1]["configs"])
        out = t_publish(spec, str(staging), str(final), extracted, searched, audit_f.result(), started)
    log.info("transitions %s: written (%.1f s)", Path(out).name, time.perf_counter() - started)
    return out


@flow(name="build-stages", log_prints=True)
def build_stages(spec: Spec, root: str) -> dict[str, Any]:
    result: dict[str, Any] = {"spec": spec.name, "spec_hash": spec.spec_hash()}
    result["transitions"] = _dataset_stages(spec, root)
    return result


@flow(name="build-plan", log_prints=True)
def build_plan(
    spec: str = "paper",
    overrides: dict[str, Any] | None = None,
    data_dir: str | None = None,
    runner: RunnerKind | None = None,
    dask_address: str | None = None,
) -> dict[str, Any]:
    """Build the transitions dataset, the plan and its validation for a spec.

    ``spec`` is a preset name or a TOML path; ``overrides`` maps dotted spec
    keys to values (``{"search.solver": "astar"}``), validated like the file.
    """
    s = load_spec(spec, overrides or {})
    kind = runner or s.runner.kind
    inner = build_stages.with_options(task_runner=task_runner(kind, s.runner.workers, dask_address or s.runner.address))
    result = inner(s, str(data_root(data_dir)))
    artifacts.publish_transitions_summary(s.name, result["transitions"])
    return result
