"""The build and the validation as one sequence of stages, whichever engine runs them (no Prefect here).

Every stage call goes through an :class:`Engine`. :mod:`pipeline.flows` runs each call as a Prefect
task inside the ``build-plan`` / ``validate-plan`` flows (deployments, a server in
``PREFECT_API_URL``); :mod:`pipeline.local` calls the same stage functions in this process, with no
server. The order, the reuse decisions, the arguments and the artefacts are this module's, so both
engines write the same bytes (tests/pipeline/test_build.py).

Caching is by artefact id, not by Prefect's input hashing: a stage whose content-addressed output
already exists (and verifies) is skipped and the run says so. The dataset stage and the dashboard
page are here; the plan set is :mod:`pipeline.plan_steps`, its validation :mod:`pipeline.validation_steps`.
The dataset's functions load their inputs, call rplan and save their outputs as files in the
artefact's staging directory, never through the Prefect API, so the CLI, the Dask workers and the
benchmarks call them as they are.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan.lattice import configurations, search
from rplan.lattice.search.graph import NO_SOLUTION
from rplan.plan.paper_sample import paper_sample_configs
from rplan.physics import integrity
from rplan.store import artefact, cspace_stats, dataset
from rplan.store.catalog import ASTAR_AUDIT, Catalog
from rplan.store.staging import building, clean_stale

from . import chunks, uptodate
from .chunks import Job
from .data_dir import data_root
from .engines import Engine
from .progress import progress
from .spec import Spec, load_spec

WORK = "_work"
#: The configurations, in the staging dir's working directory while the dataset is built (not a dataset file).
CONFIGS = "configs.parquet"


def enumerate_configs(spec: Spec) -> pd.DataFrame:
    world = spec.world.build()
    c = spec.configurations
    if c.mode == "all":
        return configurations.enumerate_all(world)
    if c.mode == "sample":
        return configurations.sample(world, c.n, np.random.default_rng(c.seed))
    if c.mode == "file":
        return configurations.read_file(world, c.file)
    if c.mode == "paper-sample":
        return paper_sample_configs(world)
    raise ValueError(f"configurations.mode: unknown mode {c.mode!r}")


def _audit_positions(spec: Spec, population: int) -> np.ndarray:
    """Rows (of the configurations in enumeration order) the A* audit re-solves: seeded, sorted."""
    rng = np.random.default_rng(spec.search.astar_audit_seed)
    return np.sort(rng.choice(population, size=min(spec.search.astar_audit, population), replace=False))


def write_audit(staging: Path, df: pd.DataFrame, seconds: float) -> dict:
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), staging / ASTAR_AUDIT)
    return dataset.audit_summary(df, seconds)


def dataset_jobs(spec: Spec, staging: Path, goals_per_job: int = 1) -> list[Job]:
    """The dataset stage as :class:`pipeline.chunks.Job` s of ``goals_per_job`` goals each, in goal order.

    ``mode = "all"`` writes nothing here: each job enumerates its own goals' configurations
    (:func:`rplan.lattice.configurations.enumerate_goal`), so the population is never in one process.
    """
    world = spec.world.build()
    work = staging / WORK
    work.mkdir(parents=True, exist_ok=True)
    if spec.configurations.mode == "all":
        n = configurations.population_size(world)
        goals = [(i, j) for i in range(world.nx_map) for j in range(world.ny_map)] if n else []
        audit = _audit_positions(spec, n) if spec.search.astar_audit and n else np.zeros(0, np.int64)
        configs_file = None
    else:
        cf = enumerate_configs(spec)
        configs_file = str(work / CONFIGS)
        pq.write_table(pa.Table.from_pandas(cf, preserve_index=False), configs_file)
        goals = sorted({(int(a), int(b)) for a, b in zip(cf.goal_i, cf.goal_j)})
        pos = _audit_positions(spec, len(cf)) if spec.search.astar_audit else np.zeros(0, np.int64)
        audit = cf.config_id.to_numpy()[pos]
    s = spec.search
    base = dict(world=(spec.world.width_px, spec.world.height_px, spec.world.cell_px, spec.world.margin),
                solver=s.solver, angle_weight=float(spec.angle_weight), tie_tolerance=s.tie_tolerance,
                heuristic=s.heuristic, max_expansions=s.max_expansions, path_steps=spec.extract.path_steps,
                staging=str(staging), configs_file=configs_file, audit_ids=tuple(int(x) for x in audit))
    k = max(1, goals_per_job)
    return [Job(goals=tuple(goals[i : i + k]), **base) for i in range(0, len(goals), k)]


def stage_publish_results(spec: Spec, staging: Path, final: Path, results: list[dict], started: float) -> Path:
    """Audit table, configuration-space summary and manifest from the jobs' results; publish."""
    audit: dict = {"n": 0}
    if spec.search.astar_audit:
        df = search.finish_audit([r for res in results for r in res["audit"]])
        audit = write_audit(staging, df, sum(res.get("audit_seconds", 0.0) for res in results))
    counts = [res["cspace"] for res in results if res["cspace"] is not None]
    if counts:
        cspace_stats.write_cspace_counts(cspace_stats.merge_cspace_counts(counts), staging / cspace_stats.CSPACE_SUMMARY)
    return stage_publish(spec, staging, final, results, audit, started)


def stage_publish(spec: Spec, staging: Path, final: Path, results: list[dict], audit: dict, started: float) -> Path:
    """The manifest from the jobs' results (:func:`pipeline.chunks.run`): their files, rows and timings
    (``search``: the jobs' time less their ``extract``, both summed over jobs); publish."""
    files: dict[str, int] = {}
    for r in results:
        files.update(r["files"])
    for f in sorted((staging / WORK).glob("*")):
        f.unlink()
    (staging / WORK).rmdir()
    counts: dict[str, int] = {}
    for rel, n in files.items():
        counts[rel.split("/")[0]] = counts.get(rel.split("/")[0], 0) + n
    manifest = {
        "kind": "transitions-dataset",
        "dataset_id": final.name,
        "spec": spec.model_dump(mode="json"),
        "spec_hash": spec.spec_hash(),
        "dataset_key": spec.dataset_key(),
        "code_version": artefact.code_version(),
        "rows": counts,
        "files": {rel: {"rows": n} for rel, n in sorted(files.items())},  # publish() adds bytes and SHA-256
        "astar_audit": audit,
        "summary": (summary := results_summary(staging, results)),
        "timings_s": {
            "search": round(sum(r["seconds"] - r["extract_seconds"] for r in results), 3),
            "extract": round(sum(r["extract_seconds"] for r in results), 3),
            "wall": round(time.perf_counter() - started, 3),
        },
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if (warning := no_solution_warning(summary)) is not None:
        logging.getLogger(__name__).warning("dataset %s: %s", final.name, warning)
    return artefact.publish(staging, final, manifest)


def results_summary(staging: Path, results: list[dict]) -> dict:
    """The manifest's ``summary`` from the jobs' results (:func:`rplan.store.dataset.summary_of`): the
    figures :func:`rplan.store.dataset.summarise` reads back from the files, with their rows in the
    same (partition path) order, so a verify recomputes them to the bit, without reading them here."""
    parts = sorted((p for r in results for p in r["summary"]), key=lambda p: p[0])
    if not parts:  # nothing was written: summarise says so
        return dataset.summarise(staging)
    counts = np.sum([r["behaviour_counts"] for r in results], axis=0)
    return dataset.summary_of(pa.concat_tables([t for _, t in parts]).to_pandas(), counts)


def no_solution_warning(summary: dict) -> str | None:
    """The warning for a dataset whose configurations are mostly (more than half) ``no_solution``, else None.

    A parameter-free rule: more unsolvable configurations than solvable ones means the world
    (``world.margin``) or the distance (``search.angle_weight``) no longer fits the task."""
    n, bad = summary.get("configurations", 0), summary.get("status", {}).get(NO_SOLUTION, 0)
    if not n or bad * 2 <= n:
        return None
    return (f"{bad:,} of {n:,} configurations ({bad / n:.1%}) have no solution (more than half); "
            "published anyway: check world.margin and search.angle_weight")


def open_dataset(directory: Path) -> dict:
    """Manifest of a sound dataset: every file's size, SHA-256 and row count checked, and the figures
    it derives from the tables (:func:`rplan.physics.integrity.check`); one-line ``ValueError`` naming
    the first bad file otherwise. Every reuse and every reader goes through here."""
    return integrity.check(directory)


# --- the stage functions both engines call ---------------------------------------------
def search_extract(spec: Spec, staging: str, log: Callable[..., None]) -> list:
    """Every goal of the dataset on ``runner.workers`` workers (threads, then processes: :func:`pipeline.chunks.run_jobs`):
    search, extraction, Parquet partitions and the A* audit, one goal per job, with a progress bar."""
    jobs = dataset_jobs(spec, Path(staging))
    workers = min(spec.runner.workers, os.cpu_count() or 1)
    log("search + extract: %d goals on %d workers", len(jobs), workers)
    with progress(len(jobs), "search + extract", unit="goals", log=log) as advance:
        return chunks.run_jobs(jobs, workers, lambda _r: advance())


def publish_dataset(spec: Spec, staging: str, final: str, results: list, started: float) -> str:
    return str(stage_publish_results(spec, Path(staging), Path(final), results, started))


def dashboard(root: str, preset: str) -> str:
    import dashboards  # deferred: matplotlib, jinja2 and scipy load only for a build that draws the page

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
    if final.exists():  # reused only when sound; a damaged one fails naming the file (open_dataset)
        open_dataset(final)
        engine.info("transitions %s: reused (inputs unchanged)", final.name)
        return str(final)
    clean_stale(final.parent)
    started = time.perf_counter()
    with building(final) as staging:
        if runner_kind == "dask":
            results = engine.search_chunks(dataset_jobs(spec, staging, spec.search.chunk_goals))
        else:
            results = engine.search_extract(spec, str(staging))
        out = engine.publish_dataset(spec, str(staging), str(final), results, started)
    engine.info("transitions %s: written (%.1f s)", Path(out).name, time.perf_counter() - started)
    return out


def build_stages(engine: Engine, spec: Spec, root: str, runner_kind: str = "threads",
                 dask_address: str | None = None) -> dict[str, Any]:
    """Every stage of one build: the dataset, the plan set, its validation, the dashboard page (not for a
    dataset-only build, ``plan.enabled = false``)."""
    result: dict[str, Any] = {"spec": spec.name, "spec_hash": spec.spec_hash(), "root": root}
    engine.info("build %s on the %s engine: data dir %s", spec.name, engine.name, root)
    Catalog(root).clean_staging()  # dead runs' leftovers go even when every stage is reused
    result["transitions"] = dataset_stage(engine, spec, root, runner_kind)
    if spec.plan.enabled:
        # deferred: scikit-learn and the plan builder load only for a build that makes plans
        from . import plan_steps

        result["plans"] = plan_steps.plan_stage(engine, spec, result["transitions"], root)
        if spec.validation.enabled:
            from . import validation_steps  # deferred: pymunk and the physics only for a build that validates

            result["validation"] = validation_steps.validation_stage(engine, spec, result["plans"], root,
                                                                     runner_kind, dask_address)
        if spec.growth.enabled:
            result["growth"] = grow_stages(engine, spec, root)
    else:  # a dataset-only build draws no page: the next full build or ``rplan dashboard`` draws it
        engine.info("dashboard: not drawn for a dataset-only build (plan.enabled = false); `rplan dashboard` draws it")
        return result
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
