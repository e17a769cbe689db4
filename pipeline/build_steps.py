"""The build and the validation as one sequence of stages, whichever engine runs them (no Prefect here).

Every stage call goes through an :class:`Engine`. :mod:`pipeline.flows` runs each call as a Prefect
task inside the ``build-plan`` / ``validate-plan`` flows (deployments, a server in
``PREFECT_API_URL``); :mod:`pipeline.local` calls the same stage functions in this process, with no
server. The order, the reuse decisions, the arguments and the artefacts are this module's, so both
engines write the same bytes (tests/pipeline/test_build.py).

Caching is by artefact id, not by Prefect's input hashing: a stage whose content-addressed output
already exists (and verifies) is skipped and the run says so. The dataset stage and the dashboard
page are here; the plan set and its validation are :mod:`pipeline.plan_steps`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import dashboards
from rplan.store.catalog import Catalog
from rplan.store.staging import building, clean_stale

from . import chunks, stages, uptodate
from .data_dir import data_root
from .engines import Engine
from .progress import progress
from .spec import Spec, load_spec


# --- the stage functions both engines call ---------------------------------------------
def search_extract(spec: Spec, staging: str, log: Callable[..., None]) -> list:
    """Every goal of the dataset on ``runner.workers`` workers (threads, then processes: :func:`pipeline.chunks.run_jobs`):
    search, extraction, Parquet partitions and the A* audit, one goal per job, with a progress bar."""
    jobs = stages.dataset_jobs(spec, Path(staging))
    workers = min(spec.runner.workers, os.cpu_count() or 1)
    log("search + extract: %d goals on %d workers", len(jobs), workers)
    with progress(len(jobs), "search + extract", unit="goals", log=log) as advance:
        return chunks.run_jobs(jobs, workers, lambda _r: advance())


def publish_dataset(spec: Spec, staging: str, final: str, results: list, started: float) -> str:
    return str(stages.stage_publish_results(spec, Path(staging), Path(final), results, started))


def dashboard(root: str, preset: str) -> str:
    dashboards.build(Path(root), presets=[preset])
    return str(dashboards.preset_page(Path(root), preset))


# --- the stages, in order ------------------------------------------------------------
def dataset_stage(engine: Engine, spec: Spec, root: str, runner_kind: str = "threads") -> str:
    """Search, extract, audit (per goal, streamed to partitions), publish.

    With the ``threads`` or ``processes`` runner the work is one unit whose goals run on spawned
    processes (the GIL would serialise threads; a Prefect task per chunk costs start-up and API
    round trips); with ``dask`` one unit per ``search.chunk_goals`` goals goes to the cluster.
    """
    final = Catalog(Path(root)).dataset_dir(spec.dataset_id())
    if final.exists():  # reused only when sound; a damaged one fails naming the file (stages.open_dataset)
        stages.open_dataset(final)
        engine.info("transitions %s: reused (inputs unchanged)", final.name)
        return str(final)
    clean_stale(final.parent)
    started = time.perf_counter()
    with building(final) as staging:
        if runner_kind == "dask":
            results = engine.search_chunks(stages.dataset_jobs(spec, staging, spec.search.chunk_goals))
        else:
            results = engine.search_extract(spec, str(staging))
        out = engine.publish_dataset(spec, str(staging), str(final), results, started)
    engine.info("transitions %s: written (%.1f s)", Path(out).name, time.perf_counter() - started)
    return out


def build_stages(engine: Engine, spec: Spec, root: str, runner_kind: str = "threads",
                 dask_address: str | None = None) -> dict[str, Any]:
    """Every stage of one build: the dataset, the plan set, its validation, the dashboard page."""
    result: dict[str, Any] = {"spec": spec.name, "spec_hash": spec.spec_hash(), "root": root}
    engine.info("build %s on the %s engine: data dir %s", spec.name, engine.name, root)
    Catalog(root).clean_staging()  # dead runs' leftovers go even when every stage is reused
    result["transitions"] = dataset_stage(engine, spec, root, runner_kind)
    if spec.plan.enabled:
        # deferred: scikit-learn and the plan builder load only for a build that makes plans
        from . import plan_steps

        result["plans"] = plan_steps.plan_stage(engine, spec, result["transitions"], root)
        if spec.validation.enabled:
            result["validation"] = plan_steps.validation_stage(engine, spec, result["plans"], root, runner_kind,
                                                               dask_address)
        if spec.growth.enabled:
            result["growth"] = grow_stages(engine, spec, root)
    started = time.perf_counter()
    result["dashboard"] = engine.dashboard(root, spec.name)
    engine.info("dashboard %s: written (%.1f s)", result["dashboard"], time.perf_counter() - started)
    return result


def parent_stage(engine: Engine, spec: Spec, root: str) -> tuple[str, str]:
    """The growth parent (``growth.parent``): (its plan id, its preset), its preset's dataset and plan
    set built or reused first."""
    from . import plan_steps  # deferred: as in build_stages

    preset, variant = spec.growth.parent_ref(spec.name)
    pspec = spec if preset == spec.name else load_spec(preset)
    plans = plan_steps.plan_stage(engine, pspec, dataset_stage(engine, pspec, root), root)
    if variant not in plans["variants"]:
        raise ValueError(f"growth.parent: preset {preset!r} has no variant {variant!r} "
                         f"(variants: {', '.join(plans['variants'])})")
    return plans["variants"][variant], preset


def grow_stages(engine: Engine, spec: Spec, root: str) -> dict:
    """The growth parent, then the grow stage (:mod:`pipeline.grow_steps`)."""
    parent_id, preset = parent_stage(engine, spec, root)
    from . import grow_steps  # deferred: the physics and the plan builder only for a run that grows

    return grow_steps.grow_stage(engine, spec, root, parent_id, preset)


def record_build(spec_arg: str, overrides: dict | None, data_dir: str | None, spec: Spec, result: dict) -> dict:
    """The build's brief result (what the command prints), recorded for the up-to-date check."""
    brief = _brief(result)
    uptodate.record(data_root(data_dir), uptodate.build_key(spec_arg, overrides), brief, _named_files(spec, result))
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
