"""Prefect flows: ``build-plan`` (every stage) and ``validate-plan``, for deployments and a server.

The stages, their order and their reuse rules are :mod:`pipeline.build_steps`'s; here each stage call is
a Prefect task (:class:`PrefectEngine`), so a server shows every flow run, task run, artifact and
log line. :mod:`pipeline.local` runs the same stages with no server. Tasks are thin adapters;
caching is by artefact id (``cache_policy=NO_CACHE``), never Prefect's input hashing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Literal

import pandas as pd
from prefect import flow, get_run_logger, task
from prefect.cache_policies import NO_CACHE
from prefect.context import FlowRunContext
from prefect.futures import as_completed
from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner
from prefect_dask import DaskTaskRunner

from rplan import plan as planmod
from rplan.physics.ablation import Variant
from rplan.store.catalog import SUMMARY, Catalog
from rplan.store.set_files import DEFAULT_VARIANT

from . import build_steps, children, chunks, grow_steps, plan_steps, prefect_reports, validation_steps
from .engines import RunnerKind
from .data_dir import data_root
from .presets import DEFAULT_PRESET
from .progress import progress
from .spec import Spec, load_spec


def _task(name: str, **kw):
    return task(name=name, cache_policy=NO_CACHE, persist_result=False, **kw)


@_task("search-extract")
def t_search_extract(spec: Spec, staging: str) -> list:
    return build_steps.search_extract(spec, staging, get_run_logger().info)


@_task("search-extract-chunk")
def t_chunk(job: chunks.Job) -> dict:
    return chunks.run(job)


@_task("publish-dataset")
def t_publish(spec: Spec, staging: str, final: str, results: list, started: float) -> str:
    return build_steps.publish_dataset(spec, staging, final, results, started)


@_task("back-track-and-consolidate")
def t_plan(spec: Spec, dataset_dir: str, root: str) -> dict:
    return plan_steps.build_plan_set(spec, dataset_dir, root, get_run_logger().info)


@_task("prepare-validation")
def t_prepare_validation(staging: str, suites_file: str | None, spec: Spec, suite: str | None) -> int:
    return validation_steps.prepare_validation(staging, suites_file, spec, suite)


@_task("validate-episodes")
def t_validate_chunk(staging: str, variant: Variant, indices: list, vspec, traces: list) -> dict:
    return validation_steps.stage_validate_chunk(staging, variant, indices, vspec, traces)


@_task("grow-plan")
def t_grow(spec: Spec, parent_id: str, parent_preset: str, root: str) -> dict:
    return grow_steps.grow(spec, parent_id, parent_preset, root, get_run_logger().info)


@_task("dashboard")
def t_dashboard(root: str, preset: str) -> str:
    return build_steps.dashboard(root, preset)


def share_api_url() -> None:
    """Point process / Dask workers at this run's API server (else each starts a temporary one)."""
    if os.environ.get("PREFECT_API_URL"):
        return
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
        return ProcessPoolTaskRunner(max_workers=workers, initializer=children.die_with_parent)  # no orphans
    if kind == "dask":
        if address:
            return DaskTaskRunner(address=address)
        return DaskTaskRunner(cluster_kwargs={"n_workers": workers, "threads_per_worker": 1, "processes": True,
                                              "dashboard_address": None})
    raise ValueError(f"unknown task runner {kind!r}")


@flow(name="validate-episodes", log_prints=True)
def validate_episodes(staging: str, tasks: list, vspec, traces: list) -> list:
    futures = [t_validate_chunk.submit(staging, v, idx, vspec, traces) for v, idx in tasks]
    position = {id(f): i for i, f in enumerate(futures)}
    out: list = [None] * len(futures)
    total = sum(len(idx) for _, idx in tasks)
    with progress(total, "validation", unit="episodes", log=get_run_logger().info) as advance:
        for f in as_completed(futures):
            out[position[id(f)]] = r = f.result()
            advance(r["episodes"])
    return out  # in task order


class PrefectEngine:
    """:class:`pipeline.engines.Engine` as Prefect tasks of the running flow (and a subflow per validation)."""

    name = "prefect"

    def info(self, msg: str, *args: Any) -> None:
        get_run_logger().info(msg, *args)

    def search_extract(self, spec: Spec, staging: str) -> list:
        return t_search_extract(spec, staging)

    def search_chunks(self, jobs: list[chunks.Job]) -> list:
        with progress(len(jobs), "search + extract", unit="chunks", log=self.info) as advance:
            futures = [t_chunk.submit(j) for j in jobs]
            results = []
            for f in futures:
                results.append(f.result())
                advance()
        return results

    def publish_dataset(self, spec: Spec, staging: str, final: str, results: list, started: float) -> str:
        return t_publish(spec, staging, final, results, started)

    def plan(self, spec: Spec, dataset_dir: str, root: str) -> dict:
        return t_plan(spec, dataset_dir, root)

    def prepare_validation(self, staging: str, suites_file: str | None, spec: Spec, suite: str | None) -> int:
        return t_prepare_validation(staging, suites_file, spec, suite)

    def validate_episodes(self, kind: str, workers: int, address: str | None, staging: str, tasks: list,
                          vspec: Any, traces: list) -> list:
        runner = task_runner(kind, workers, address)  # type: ignore[arg-type]
        return validate_episodes.with_options(task_runner=runner)(staging, tasks, vspec, traces)

    def dashboard(self, root: str, preset: str) -> str:
        return t_dashboard(root, preset)

    def grow(self, spec: Spec, parent_id: str, parent_preset: str, root: str) -> dict:
        return t_grow(spec, parent_id, parent_preset, root)


def _publish_reports(spec: Spec, result: dict) -> None:
    if "plans" in result:
        s = result["plans"]
        p = planmod.load_plan(Catalog(result["root"]).plan_dir(s["default"]))
        prefect_reports.publish_table1(spec.name, p.table1)
        prefect_reports.publish_variants(spec.name, pd.DataFrame(s["comparison"]))
    if "validation" in result:
        summ = json.loads((Path(result["validation"]["run_dir"]) / SUMMARY).read_text())
        main = summ["variants"].get(DEFAULT_VARIANT, {}).get("suites", {})
        prefect_reports.publish_validation(spec.name, main)
    if "dashboard" in result:
        prefect_reports.publish_dashboard_link(spec.name, result["dashboard"])


@flow(name="build-stages", log_prints=True)
def build_stages(spec: Spec, root: str, runner_kind: str = "threads", dask_address: str | None = None) -> dict[str, Any]:
    return build_steps.build_stages(PrefectEngine(), spec, root, runner_kind, dask_address)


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
    address = dask_address or s.runner.address
    inner = build_stages.with_options(task_runner=task_runner(kind, s.runner.workers, address))
    result = inner(s, str(data_root(data_dir)), kind, address)
    prefect_reports.publish_transitions_summary(s.name, result["transitions"])
    _publish_reports(s, result)
    return build_steps.record_build(spec, overrides, data_dir, s, result)


@flow(name="validate-plan", log_prints=True)
def validate_plan(
    plan: str = "latest",
    preset: str = DEFAULT_PRESET,
    spec: str | None = None,
    overrides: dict[str, Any] | None = None,
    suite: Literal["lattice", "unseen", "outside_map", "robustness"] | None = None,
    configs: str | None = None,
    out: str | None = None,
    data_dir: str | None = None,
    runner: RunnerKind | None = None,
    ablation: bool | None = None,
) -> dict[str, Any]:
    """Validate an existing plan in physics; every call makes a new run.

    ``plan``: ``latest`` (the newest plan set of ``preset``), a plan id, a
    unique prefix or a plan directory; ``spec`` defaults to the preset;
    ``configs``: a CSV/Parquet of the user's own starts (px); ``ablation``: run the
    ablation ladder (:mod:`rplan.physics.ablation`) instead of the plan variants (default:
    the spec's ``validation.ablation``).
    """
    out_, main = validation_steps.validate(PrefectEngine(), plan, preset, spec, overrides, suite, configs, out,
                                           data_dir, runner, ablation)
    prefect_reports.publish_validation(load_spec(spec or preset, overrides or {}).name, main)
    return out_


@flow(name="grow-plan", log_prints=True)
def grow_plan(spec: str = DEFAULT_PRESET, overrides: dict[str, Any] | None = None,
              data_dir: str | None = None) -> dict[str, Any]:
    """Grow the spec's ``growth.parent`` plan by ``growth.rule`` over its training episodes in physics
    and publish the grown plan as a new plan (:mod:`pipeline.grow_steps`); an unchanged run reuses it."""
    return build_steps.grow_stages(PrefectEngine(), load_spec(spec, overrides or {}), str(data_root(data_dir)))
