"""Prefect flows: ``build-plan`` (every stage) and, later, ``validate-plan``.

Tasks are thin adapters over :mod:`pipeline.stages`. Caching is by artefact
id, not by Prefect's input hashing (``cache_policy=NO_CACHE``): a stage whose
content-addressed output already exists is skipped and the run says so.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import pandas as pd
from prefect import flow, get_run_logger, task
from prefect.cache_policies import NO_CACHE
from prefect.context import FlowRunContext
from prefect.futures import as_completed
from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner
from prefect_dask import DaskTaskRunner

import dashboards
from rplan import plan as planmod
from rplan.physics.ablation import RUNGS, Variant
from rplan.store import artefact
from rplan.store.catalog import SUITES, SUMMARY, Catalog
from rplan.store.staging import building, clean_stale

from . import artifacts, children, chunks, plan_stages, stages, uptodate, validation_stages
from .data_dir import data_root
from .progress import progress
from .presets import DEFAULT_PRESET
from .spec import Spec, load_spec

VALIDATION_STAGE_VERSION = "3"  # 2: the context policy runs the shared subset; 3: the reactive rung beside the default

RunnerKind = Literal["threads", "processes", "dask"]


def _task(name: str, **kw):
    return task(name=name, cache_policy=NO_CACHE, persist_result=False, **kw)


@_task("search-extract")
def t_search_extract(spec: Spec, staging: str) -> list:
    """Every goal of the dataset on ``runner.workers`` spawned processes (:func:`pipeline.chunks.run_jobs`):
    search, extraction, Parquet partitions and the A* audit, one goal per job, with a progress bar."""
    log = get_run_logger()
    jobs = stages.dataset_jobs(spec, Path(staging))
    workers = min(spec.runner.workers, os.cpu_count() or 1)
    log.info("search + extract: %d goals on %d processes", len(jobs), workers)
    with progress(len(jobs), "search + extract", unit="goals", log=log.info) as advance:
        return chunks.run_jobs(jobs, workers, lambda _r: advance())


@_task("search-extract-chunk")
def t_chunk(job: chunks.Job) -> dict:
    return chunks.run(job)


@_task("publish-dataset")
def t_publish(spec: Spec, staging: str, final: str, results: list, started: float) -> str:
    return str(stages.stage_publish_results(spec, Path(staging), Path(final), results, started))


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


def _dataset_stages(spec: Spec, root: str, runner_kind: str = "threads") -> str:
    """Search, extract, audit (per goal, streamed to partitions), publish.

    With the ``threads`` or ``processes`` runner the work is one task whose goals run on spawned
    processes (the GIL would serialise threads; Prefect tasks per chunk cost start-up and API
    round trips); with ``dask`` one task per ``search.chunk_goals`` goals goes to the cluster.
    """
    log = get_run_logger()
    root_p = Path(root)
    final = Catalog(root_p).dataset_dir(spec.dataset_id())
    if final.exists():  # reused only when sound; a damaged one fails naming the file (stages.open_dataset)
        stages.open_dataset(final)
        log.info("transitions %s: reused (inputs unchanged)", final.name)
        return str(final)
    clean_stale(final.parent)
    started = time.perf_counter()
    with building(final) as staging:
        if runner_kind == "dask":
            jobs = stages.dataset_jobs(spec, staging, spec.search.chunk_goals)
            with progress(len(jobs), "search + extract", unit="chunks", log=log.info) as advance:
                futures = [t_chunk.submit(j) for j in jobs]
                results = []
                for f in futures:
                    results.append(f.result())
                    advance()
        else:
            results = t_search_extract(spec, str(staging))
        out = t_publish(spec, str(staging), str(final), results, started)
    log.info("transitions %s: written (%.1f s)", Path(out).name, time.perf_counter() - started)
    return out


@_task("back-track-and-consolidate")
def t_plan(spec: Spec, dataset_dir: str, root: str) -> dict:
    log = get_run_logger()
    return plan_stages.build_plan_set(spec, Path(dataset_dir), Path(root), log=log.info)


def _plan_stages(spec: Spec, dataset_dir: str, root: str) -> dict:
    log = get_run_logger()
    root_p = Path(root)
    set_id = plan_stages.plan_set_id(spec, Path(dataset_dir).name)
    s = plan_stages.load_set(root_p, set_id)
    if s is not None:
        log.info("plans %s: reused (set %s, inputs unchanged)", s["default"][:12], set_id)
        return s
    s = t_plan(spec, dataset_dir, root)
    log.info("plans: %s", ", ".join(f"{k} {v[:12]}" for k, v in s["variants"].items()))
    return s


@_task("prepare-validation")
def t_prepare_validation(staging: str, suites_file: str | None, spec: Spec, suite: str | None) -> int:
    world = spec.world.build()
    vspec = spec.validation
    if suites_file:
        suites = validation_stages.user_suite(suites_file, world, vspec.physics_params,
                                              max_rows=vspec.max_episodes)
    else:
        suites = validation_stages.make_suites(vspec, world)
        if suite:
            suites = suites[suites.suite == suite].reset_index(drop=True)
            if suites.empty:
                raise ValueError(f"unknown suite {suite!r} (suites: lattice, unseen, outside_map, robustness)")
            suites["config_index"] = range(len(suites))
    validation_stages.prepare(Path(staging), suites)
    return int(len(suites))


@_task("validate-episodes")
def t_validate_chunk(staging: str, variant: Variant, indices: list, vspec, cell: float, traces: list) -> dict:
    return validation_stages.stage_validate_chunk(staging, variant, indices, vspec, cell, traces)


@flow(name="validate-episodes", log_prints=True)
def validate_episodes(staging: str, tasks: list, vspec, cell: float, traces: list) -> list:
    futures = [t_validate_chunk.submit(staging, v, idx, vspec, cell, traces) for v, idx in tasks]
    position = {id(f): i for i, f in enumerate(futures)}
    out: list = [None] * len(futures)
    total = sum(len(idx) for _, idx in tasks)
    with progress(total, "validation", unit="episodes", log=get_run_logger().info) as advance:
        for f in as_completed(futures):
            out[position[id(f)]] = r = f.result()
            advance(r["episodes"])
    return out  # in task order


def _validation_variants(spec: Spec, plan_set: dict, root_p: Path, ablation: bool) -> list[Variant]:
    """The ablation rungs (``ablation``), else the default plan, its context policy, the variants and
    the fair open loop."""
    vspec, plans = spec.validation, dict(plan_set["variants"])
    world = spec.world.build()
    cat = Catalog(root_p)
    plan_dir = plan_set.get("dir") or str(cat.plan_dir(plans[plan_stages.DEFAULT_VARIANT]))
    if ablation:
        return validation_stages.ablation_variants(plan_dir, world, spec.angle_weight)
    fair = validation_stages.ablation_variants(plan_dir, world, spec.angle_weight)
    # the plan in charge (raw perception, its own decisions and targets) first, beside the default execution
    variants = [replace(next(v for v in fair if v.rung == "reactive"), main=True),
                Variant(plan_stages.DEFAULT_VARIANT, "plan", plan_dir, policy="filter", main=True)]
    if vspec.context_policy:
        # a comparison like the variants: the seeded shared subset (variant_fraction), as the README says
        variants.append(Variant("context", "plan", plan_dir, policy="context", main=False))
    for name, pid in plans.items():
        if name != plan_stages.DEFAULT_VARIANT:
            variants.append(Variant(name, "plan", str(cat.plan_dir(pid)), policy="filter", main=False))
    if vspec.open_loop:
        variants.append(replace(next(v for v in fair if v.rung == "open_loop"), main=False))
    return variants


def _variant_plan_id(variant: Variant, plans: dict) -> str:
    """The plan a variant runs ("" for the oracle rungs, which use none)."""
    if variant.kind == "rung" and not variant.uses_plan:
        return ""
    return plans.get(variant.name, plans[plan_stages.DEFAULT_VARIANT])


def _validation_key(spec: Spec, plans: dict, suite: str | None, configs: str | None, ablation: bool) -> str:
    return artefact.content_hash({
        "plans": plans, "validation": spec.section("validation")["validation"], "world": spec.section("world")["world"],
        "suite": suite, "configs": artefact.file_hash(configs) if configs else None, "ablation": bool(ablation),
        "stage_version": VALIDATION_STAGE_VERSION, "code": artefact.code_version()})


def _validation_stages(spec: Spec, plan_set: dict, root: str, runner_kind: str, dask_address: str | None = None,
                       suite: str | None = None, configs: str | None = None, reuse: bool = True,
                       out: str | None = None, ablation: bool | None = None) -> dict:
    """Validate the default plan, its context policy, the variants and the fair open loop; or, with
    ``ablation`` (default: the spec's ``validation.ablation``), every rung of the ablation ladder."""
    log = get_run_logger()
    root_p = Path(root)
    vspec = spec.validation
    ablation = vspec.ablation if ablation is None else bool(ablation)
    plans = dict(plan_set["variants"])
    key = _validation_key(spec, plans, suite, configs, ablation)
    base = Catalog(root_p).runs_dir(plan_set["default"])
    if reuse and out is None and base.is_dir():
        for d in sorted(base.iterdir(), reverse=True):
            if artefact.is_complete(d) and artefact.read_manifest(d).get("key") == key:
                artefact.check(d)  # a damaged run fails naming the file, never reused
                log.info("validation %s: reused (inputs unchanged)", d.name)
                return {"run_dir": str(d), **artefact.read_manifest(d)}
    clean_stale(base)
    run_id = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + "-" + key[:8]
    final = Path(out) if out else base / run_id
    if final.exists():
        raise ValueError(f"{final}: a validation run is already there (runs are never overwritten)")
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    t0 = time.perf_counter()
    variants = _validation_variants(spec, plan_set, root_p, ablation)
    with building(final) as staging:
        n = t_prepare_validation(str(staging), configs, spec, suite)
        suites = pd.read_parquet(staging / SUITES)
        tasks = validation_stages.plan_tasks(suites, variants, vspec)
        traces = validation_stages.trace_sample(suites, vspec.trace_sample, vspec.seed)
        runs = sum(len(idx) for _, idx in tasks)
        kind = "processes" if runner_kind == "threads" and runs > vspec.inline_episodes else runner_kind
        log.info("validation: %d episodes x %d variants in %d tasks%s", n, len(variants), len(tasks),
                 " (in this process)" if kind == "threads" else "")
        runner = task_runner(kind, vspec.workers, dask_address)
        done = validate_episodes.with_options(task_runner=runner)(str(staging), tasks, vspec, float(spec.world.cell_px),
                                                                    traces)
        plan_ids = {v.name: _variant_plan_id(v, plans) for v in variants}
        manifest = {"kind": "validation-run", "run_id": final.name, "key": key, "preset": spec.name,
                    "plan_id": plan_set["default"], "plan_set": plan_set.get("set_id"), "plan_ids": plan_ids,
                    "validation_spec": spec.section("validation")["validation"], "seed": vspec.seed,
                    "suite": suite, "configs": configs, "ablation": ablation, "spec_hash": spec.spec_hash(),
                    "code_version": artefact.code_version(), "started": started,
                    "episodes_run": int(sum(d["episodes"] for d in done)),
                    "seconds": round(time.perf_counter() - t0, 2)}
        extra = {"ablation": ablation, "rungs": [r.describe() for r in RUNGS] if ablation else None}
        out_dir = validation_stages.publish(staging, final, manifest, plan_ids, extra)
    log.info("validation %s: written (%.1f s)", out_dir.name, time.perf_counter() - t0)
    return {"run_dir": str(out_dir), **artefact.read_manifest(out_dir)}


def _publish_reports(spec: Spec, result: dict) -> None:

    if "plans" in result:
        s = result["plans"]

        p = planmod.load_plan(Catalog(result["root"]).plan_dir(s["default"]))
        artifacts.publish_table1(spec.name, p.table1)
        artifacts.publish_variants(spec.name, pd.DataFrame(s["comparison"]))
    if "validation" in result:
        summ = json.loads((Path(result["validation"]["run_dir"]) / SUMMARY).read_text())
        main = summ["variants"].get(plan_stages.DEFAULT_VARIANT, {}).get("suites", {})
        artifacts.publish_validation(spec.name, main)
    if "dashboard" in result:
        artifacts.publish_dashboard_link(spec.name, result["dashboard"])


@_task("dashboard")
def t_dashboard(root: str, preset: str) -> str:
    dashboards.build(Path(root), presets=[preset])
    return str(dashboards.preset_page(Path(root), preset))


@flow(name="build-stages", log_prints=True)
def build_stages(spec: Spec, root: str, runner_kind: str = "threads", dask_address: str | None = None) -> dict[str, Any]:
    result: dict[str, Any] = {"spec": spec.name, "spec_hash": spec.spec_hash(), "root": root}
    Catalog(root).clean_staging()  # dead runs' leftovers go even when every stage is reused
    result["transitions"] = _dataset_stages(spec, root, runner_kind)
    if spec.plan.enabled:
        result["plans"] = _plan_stages(spec, result["transitions"], root)
        if spec.validation.enabled:
            result["validation"] = _validation_stages(spec, result["plans"], root, runner_kind, dask_address)
    result["dashboard"] = t_dashboard(root, spec.name)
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
    address = dask_address or s.runner.address
    inner = build_stages.with_options(task_runner=task_runner(kind, s.runner.workers, address))
    result = inner(s, str(data_root(data_dir)), kind, address)
    artifacts.publish_transitions_summary(s.name, result["transitions"])
    _publish_reports(s, result)
    brief = _brief(result)
    uptodate.record(data_root(data_dir), uptodate.build_key(spec, overrides), brief, _named_files(s, result))
    return brief


def _named_files(spec: Spec, result: dict) -> list[str]:
    """Files a build's result depends on beyond its artefacts: the spec's configurations file, the plan set."""
    files = [spec.configurations.file] if spec.configurations.mode == "file" and spec.configurations.file else []
    set_id = (result.get("plans") or {}).get("set_id")
    if set_id:
        files.append(str(Catalog(result["root"]).set_file(set_id)))
    return files


def _brief(result: dict) -> dict:
    out = {k: result[k] for k in ("spec", "spec_hash", "transitions", "dashboard") if k in result}
    if "plans" in result:
        out["plans"] = {k: str(Catalog(result["root"]).plan_dir(v)) for k, v in result["plans"]["variants"].items()}
    if "validation" in result:
        out["validation"] = result["validation"]["run_dir"]
    return out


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
    root = data_root(data_dir)
    s = load_spec(spec or preset, overrides or {})
    plan_set = plan_stages.resolve_plan_set(root, plan, preset)
    result = _validation_stages(s, plan_set, str(root), runner or s.runner.kind, s.runner.address, suite=suite,
                                configs=configs, reuse=False, out=out, ablation=ablation)
    summ = json.loads((Path(result["run_dir"]) / SUMMARY).read_text())["variants"]
    main = (summ.get(plan_stages.DEFAULT_VARIANT) or summ.get("default") or {}).get("suites", {})
    artifacts.publish_validation(s.name, main)
    return {"run_dir": result["run_dir"], "plan_id": plan_set["default"]}
