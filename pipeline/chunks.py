"""The dataset stage's work on a few goals: on this process's threads, or on spawned worker processes.

For each goal, in order: its configurations (enumerated here for ``mode = "all"``, so no
process ever holds the whole population), the exact search, the A* audit of the goal's sampled
configurations on the same graph and cost-to-go, the transitions / configurations (/ paths)
partitions (written on a background thread while the stage goes on, :class:`_Writer`), and the
goal's configuration-space counts (:func:`rplan.store.cspace_stats.cspace_counts`). Nothing larger
than two goals' tables is held.

:func:`run_jobs` runs the jobs on two threads of this process (no start-up: everything is imported
and compiled once) and, with more workers, on spawned processes too; it is what the flow and
``bench/bench_search.py`` both call. Only rplan, numpy, numba, pandas and pyarrow are imported (not
:mod:`pipeline.spec`, pydantic or Prefect), so a spawned worker starts quickly.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import pandas as pd
import pyarrow as pa

from rplan.lattice import configurations, search, transitions
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import World
from rplan.store import cspace_stats, dataset

from . import pool

#: Jobs this process runs at once, on threads: the compiled search kernels and pyarrow's Parquet
#: encoding release the GIL, so two such threads keep two cores busy; more workers are processes.
THREADS = 2


@dataclass(frozen=True)
class Job:
    """One unit of dataset work: plain values only (pickled to a worker without importing the spec)."""

    world: tuple[int, int, int, int]  # width_px, height_px, cell_px, margin
    solver: str
    angle_weight: float
    tie_tolerance: float
    heuristic: str
    max_expansions: int | None
    path_steps: bool
    staging: str
    goals: tuple[tuple[int, int], ...]
    configs_file: str | None  # None: every configuration of each goal (enumerated in the worker)
    audit_ids: tuple[int, ...] = field(default=())  # config ids re-solved with the paper's A*


def _goal_configs(world: World, cf: pd.DataFrame | None, gi: int, gj: int) -> pd.DataFrame:
    if cf is None:
        return configurations.enumerate_goal(world, gi, gj)
    return cf[(cf.goal_i == gi) & (cf.goal_j == gj)]


def _write_goal(out: "_Writer", job: Job, sub: pd.DataFrame, paths: search.Paths, gi: int, gj: int
                ) -> tuple[dict, pa.Table]:
    """Hand the goal's tables to the writer as each is built (the transitions first, the largest); the
    paths' behaviour runs (:func:`rplan.lattice.transitions.runs`), for the counts, and the
    configurations' :data:`rplan.store.dataset.SUMMARY_COLUMNS`, for the manifest's summary."""
    r = transitions.runs(paths)
    out.write("transitions", transitions.transitions_table(paths, r), gi, gj)
    ct = transitions.configurations_table(sub, paths, job.solver)
    out.write("configurations", ct, gi, gj)
    if job.path_steps:
        out.write("paths", transitions.path_steps_table(paths), gi, gj)
    return r, ct.select(list(dataset.SUMMARY_COLUMNS))


def goal_counts(paths: search.Paths, r: dict) -> pd.DataFrame:
    """The goal's configuration-space counts, from the runs' start states and the goal's state features."""
    feats = paths.state_features
    if feats is None:  # no goal graph's features: those of the path states
        feats = np.stack(paths.feature_columns(np.arange(len(paths.states))))
        states = r["start_state"]
    else:
        states = paths.states[r["start_state"]]
    cols = dict(zip(STATE_COLUMNS, feats))
    pair_columns = {c: cols[c] for p in cspace_stats.PAIRS.values() for c in p}
    return cspace_stats.cspace_counts_of_states(r["behaviour"], states, pair_columns)


_WORLD_LOCK = threading.Lock()


def _world(dims: tuple[int, int, int, int]) -> World:
    """One World per process and geometry, so its successor and pose tables are computed once, not per
    job, nor by two threads at once."""
    with _WORLD_LOCK:
        return _tabled_world(dims)


@lru_cache(maxsize=4)
def _tabled_world(dims: tuple[int, int, int, int]) -> World:
    w = World(*dims)
    w.successors, w.pose_table, w.valid_states  # noqa: B018 - computed here, under the lock
    return w


def _merged(counts: list[pd.DataFrame]) -> pd.DataFrame | None:
    """One job's configuration-space counts (the publish step merges all jobs' anyway)."""
    if not counts:
        return None
    return counts[0] if len(counts) == 1 else cspace_stats.merge_cspace_counts(counts)


class _Writer:
    """The goals' partitions, written in order on a background thread while the stage goes on (pyarrow
    releases the GIL while it encodes and compresses). A goal's first table waits until the previous
    goal's are written, so at most two goals' tables are held; a failed write raises there or at
    :meth:`files`; leaving the block waits for the writes in progress and cancels the rest."""

    def __init__(self, staging: str) -> None:
        self.staging = staging
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="rplan-parquet")
        self.written: list[tuple[str, int, Future]] = []  # (relative path, rows, its write), in order
        self.goal: tuple[int, int] | None = None
        self.last: list[Future] = []  # this goal's writes

    def __enter__(self) -> "_Writer":
        return self

    def __exit__(self, *exc) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)

    def write(self, name: str, tab: pa.Table, gi: int, gj: int) -> None:
        if self.goal != (gi, gj):
            for f in self.last:
                f.result()
            self.goal, self.last = (gi, gj), []
        self.last.append(self.pool.submit(dataset.write_partition, tab, self.staging, name, gi, gj))
        rel = dataset.partition_path(self.staging, name, gi, gj).relative_to(self.staging).as_posix()
        self.written.append((rel, tab.num_rows, self.last[-1]))

    def files(self) -> dict[str, int]:
        """Every partition (relative path) and its rows, in the order written, once all are written."""
        for _, _, f in self.written:
            f.result()
        return {rel: rows for rel, rows, _ in self.written}


def run(job: Job) -> dict:
    """Solve, extract and write every goal of ``job``; return what the publish step needs (``seconds`` the
    job's, ``extract_seconds`` its part in building the goals' tables and waiting for their writes)."""
    t = time.perf_counter()
    world = _world(job.world)
    cf = pd.read_parquet(job.configs_file) if job.configs_file else None
    want = np.asarray(job.audit_ids, dtype=np.int64)
    audits, counts, summary, mix = [], [], [], np.zeros(3, np.int64)
    n, audit_s, extract_s = 0, 0.0, 0.0
    with _Writer(job.staging) as out:
        for gi, gj in job.goals:
            sub = _goal_configs(world, cf, gi, gj)
            aud = sub[sub.config_id.isin(want)] if len(want) else None
            paths, rows = search.solve_goal(world, gi, gj, sub, job.solver, job.angle_weight, job.tie_tolerance,
                                            job.heuristic, job.max_expansions, aud)
            if rows is not None:
                audit_s += rows.attrs.pop("seconds", 0.0)
                audits.append(rows)
            te = time.perf_counter()
            r, summary_cols = _write_goal(out, job, sub, paths, gi, gj)
            summary.append((dataset.partition_path("", "configurations", gi, gj).as_posix(), summary_cols))
            counts.append(goal_counts(paths, r))
            mix += np.bincount(r["behaviour"], minlength=3)[:3]
            extract_s += time.perf_counter() - te
            n += len(sub)
        te = time.perf_counter()
        files = out.files()
        extract_s += time.perf_counter() - te
    return {"goals": [list(g) for g in job.goals], "configs": n, "files": files, "audit": audits,
            "cspace": _merged(counts), "behaviour_counts": mix.tolist(), "summary": summary, "audit_seconds": audit_s,
            "extract_seconds": extract_s, "seconds": time.perf_counter() - t}


def run_jobs(jobs: list[Job], workers: int, on_done: Callable[[dict], None] | None = None) -> list[dict]:
    """Every job, ``workers`` at a time; results in job order (:func:`pipeline.pool.run_all`).

    This process runs up to :data:`THREADS` jobs at once on threads (it has everything imported and
    compiled already, and a thread costs no start-up), taking the last jobs; ``workers`` beyond that
    are spawned processes, which take the first jobs, two in flight each so that none waits for its
    next job. Whoever runs a job writes the same bytes. ``on_done`` is called in this process as each
    job finishes, one call at a time (a progress bar's advance). Once it returns or raises, no job is
    running.
    """
    threads = max(1, min(THREADS, workers, len(jobs)))
    n_proc = max(0, min(workers, len(jobs)) - threads)
    with pool.spawned(n_proc) as ex:
        return pool.run_all(run, jobs, ex, threads, 2 * n_proc, on_done)
