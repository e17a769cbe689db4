"""Stage functions: load inputs, call rplan, save outputs (no Prefect here).

Each function is what a Prefect task runs; keeping them plain makes them
testable and reusable from the CLI, the Dask workers and the benchmarks.
Large data moves between stages as files in the artefact's staging
directory, never through the Prefect API.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan import artefact, configurations, dataset, search, transitions
from rplan.world import World

from .spec import Spec

WORK = "_work"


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
        from rplan import backtrack  # the paper's hand-moved sample lives with the plan code

        return backtrack.paper_sample_configs(world)
    raise ValueError(f"configurations.mode: unknown mode {c.mode!r}")


def stage_enumerate(spec: Spec, staging: Path) -> list[list[tuple[int, int]]]:
    """Write the configurations to the staging dir; return goal chunks."""
    cf = enumerate_configs(spec)
    work = staging / WORK
    work.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pandas(cf, preserve_index=False), work / "configs.parquet")
    goals = sorted({(int(a), int(b)) for a, b in zip(cf.goal_i, cf.goal_j)})
    k = spec.search.chunk_goals
    return [goals[i : i + k] for i in range(0, len(goals), k)]


def _configs_for(staging: Path, goals: list[tuple[int, int]]) -> pd.DataFrame:
    cf = pd.read_parquet(staging / WORK / "configs.parquet")
    key = cf.goal_i.astype(np.int64) * 10_000 + cf.goal_j.astype(np.int64)
    want = [gi * 10_000 + gj for gi, gj in goals]
    return cf[key.isin(want)]


def _chunk_name(goals) -> str:
    return "chunk-" + "_".join(f"{gi}-{gj}" for gi, gj in goals)


def stage_search(spec: Spec, staging: Path, goals: list[tuple[int, int]]) -> dict:
    """Solve one chunk of goals; paths go to ``_work/<chunk>.npz``."""
    t = time.perf_counter()
    world = spec.world.build()
    cf = _configs_for(staging, goals)
    parts = search.solve(world, cf, spec.search.solver, spec.angle_weight, spec.search.tie_tolerance,
                         spec.search.heuristic, spec.search.max_expansions)
    arrays = {}
    for n, p in enumerate(parts):
        for k, v in p.to_arrays().items():
            arrays[f"{n}/{k}"] = v
    out = staging / WORK / f"{_chunk_name(goals)}.npz"
    np.savez(out, **arrays)
    return {"goals": goals, "configs": int(len(cf)), "seconds": time.perf_counter() - t, "file": str(out)}


def _load_paths(world: World, file: str | Path) -> list[search.Paths]:
    z = np.load(file, allow_pickle=False)
    n = len({k.split("/")[0] for k in z.files})
    return [search.Paths.from_arrays(world, {k.split("/")[1]: z[k] for k in z.files if k.startswith(f"{i}/")})
            for i in range(n)]


def stage_extract(spec: Spec, staging: Path, goals: list[tuple[int, int]]) -> dict:
    """Transitions (and configurations, optional path steps) per goal partition."""
    t = time.perf_counter()
    world = spec.world.build()
    cf = _configs_for(staging, goals)
    files: dict[str, int] = {}
    for p in _load_paths(world, staging / WORK / f"{_chunk_name(goals)}.npz"):
        gi, gj = int(p.goal_i[0]), int(p.goal_j[0])
        sub = cf[(cf.goal_i == gi) & (cf.goal_j == gj)]
        tables = {
            "transitions": transitions.transitions_table(p),
            "configurations": pa.Table.from_pandas(
                transitions.configurations_table(sub, p, spec.search.solver), preserve_index=False),
        }
        if spec.extract.path_steps:
            tables["paths"] = transitions.path_steps_table(p)
        for name, tab in tables.items():
            f = dataset.write_partition(tab, staging, name, gi, gj)
            files[f.relative_to(staging).as_posix()] = tab.num_rows
    return {"goals": goals, "files": files, "seconds": time.perf_counter() - t}


def stage_audit(spec: Spec, staging: Path) -> dict:
    """Re-solve a seeded sample with the paper's A* and compare with the optimum."""
    n = spec.search.astar_audit
    if n == 0:
        return {"n": 0}
    t = time.perf_counter()
    world = spec.world.build()
    cf = pd.read_parquet(staging / WORK / "configs.parquet")
    rng = np.random.default_rng(spec.search.astar_audit_seed)
    pick = cf.iloc[np.sort(rng.choice(len(cf), size=min(n, len(cf)), replace=False))]
    df = search.audit_astar(world, pick, spec.angle_weight, spec.search.tie_tolerance, spec.search.heuristic)
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), staging / "astar_audit.parquet")
    subopt = df.excess > 1e-9
    return {
        "n": int(len(df)),
        "suboptimal": int(subopt.sum()),
        "suboptimal_rate": float(subopt.mean()),
        "max_excess": float(df.excess.max()),
        "mean_excess_when_suboptimal": float(df.excess[subopt].mean()) if subopt.any() else 0.0,
        "mean_expansions": float(df.expansions.mean()),
        "seconds": time.perf_counter() - t,
    }


def summarise_dataset(directory: Path) -> dict:
    cf = dataset.read_table(directory, "configurations", columns=["status", "cost", "steps", "segments"])
    tr = dataset.read_table(directory, "transitions", columns=["behaviour", "steps"])
    solved = cf[cf.status == "solved"]
    mix = tr.behaviour.value_counts(normalize=True).reindex(["forward", "turn_left", "turn_right"]).fillna(0)
    return {
        "configurations": int(len(cf)),
        "solved": int(len(solved)),
        "status": {k: int(v) for k, v in cf.status.value_counts().sort_index().items()},
        "transitions": int(len(tr)),
        "behaviour_mix": {k: round(float(v), 4) for k, v in mix.items()},
        "segments_per_path": _stats(solved.segments),
        "steps_per_path": _stats(solved.steps),
        "cost": _stats(solved.cost),
    }


def _stats(s: pd.Series) -> dict:
    if s.empty:
        return {}
    q = s.quantile([0.5, 0.95]).to_numpy()
    return {"mean": round(float(s.mean()), 4), "min": round(float(s.min()), 4), "median": round(float(q[0]), 4),
            "p95": round(float(q[1]), 4), "max": round(float(s.max()), 4)}


def stage_publish(spec: Spec, staging: Path, final: Path, extract_results: list[dict], search_results: list[dict],
                  audit: dict, started: float) -> Path:
    files: dict[str, int] = {}
    for r in extract_results:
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
        "summary": summarise_dataset(staging),
        "timings_s": {
            "search": round(sum(r["seconds"] for r in search_results), 3),
            "extract": round(sum(r["seconds"] for r in extract_results), 3),
            "wall": round(time.perf_counter() - started, 3),
        },
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return artefact.publish(staging, final, manifest)


def open_dataset(directory: Path) -> dict:
    """Manifest of a sound dataset: every file's size, SHA-256 and row count
    checked (:func:`rplan.dataset.verify`); one-line ``ValueError`` naming the
    first bad file otherwise. Every reuse and every reader goes through here."""
    return dataset.verify(directory)
