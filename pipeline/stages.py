"""Stage functions: load inputs, call rplan, save outputs (no Prefect here).

Each function is what a Prefect task runs; keeping them plain makes them
testable and reusable from the CLI, the Dask workers and the benchmarks.
Large data moves between stages as files in the artefact's staging
directory, never through the Prefect API.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan.lattice import configurations, search
from rplan.lattice.search.graph import NO_SOLUTION
from rplan.plan.paper_sample import paper_sample_configs
from rplan.physics import integrity
from rplan.store import artefact, dataset
from rplan.store.catalog import ASTAR_AUDIT

from .chunks import Job
from .spec import Spec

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
        dataset.write_cspace_counts(dataset.merge_cspace_counts(counts), staging / dataset.CSPACE_SUMMARY)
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
        "summary": (summary := dataset.summarise(staging)),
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
