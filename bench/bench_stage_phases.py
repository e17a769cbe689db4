"""Benchmark: where the dataset stage's CPU goes, one goal after another on one thread.

Run: .venv/bin/python bench/bench_stage_phases.py [--spec paper]

In a fresh process, the first goal's goal graph alone (the world's tables and its first numba kernel
call: numba's one-time start and the cached kernel's load), then every goal of the spec through the stage's steps in order
(:func:`pipeline.chunks.run`'s, without its threads): thread CPU seconds per step summed over the
goals. A child process times ``import scipy.linalg.cython_blas`` after numpy, pandas, pyarrow and
numba (numba's BLAS probe makes that import at its start). Section ``stage-phases`` of
bench/results.json and bench/results.md.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _measure import machine  # noqa: E402
from _results import record  # noqa: E402

from pipeline import build_steps, chunks  # noqa: E402
from pipeline.spec import load_spec  # noqa: E402
from rplan.lattice import configurations, search, transitions  # noqa: E402
from rplan.lattice.search import exact, graph  # noqa: E402
from rplan.lattice.world import World  # noqa: E402
from rplan.store import dataset  # noqa: E402

PROBE = ("import time, numpy, pandas, pyarrow, numba; t = time.perf_counter(); import scipy.linalg.cython_blas; "
         "print(time.perf_counter() - t)")


def steps(spec_name: str) -> tuple[float, Counter, int]:
    """(the first goal graph's seconds, thread CPU per step over every goal, goals)."""
    spec = load_spec(spec_name)
    with tempfile.TemporaryDirectory() as stg:
        jobs = build_steps.dataset_jobs(spec, Path(stg))
        job, cpu = jobs[0], Counter()
        world = World(*job.world)
        first = time.perf_counter()
        graph.goal_graph(world, *job.goals[0], job.angle_weight)
        first = time.perf_counter() - first

        def timed(name, f, *a):
            t = time.thread_time()
            r = f(*a)
            cpu[name] += time.thread_time() - t
            return r

        want = np.asarray(job.audit_ids, dtype=np.int64)
        for j in jobs:
            gi, gj = j.goals[0]
            sub = timed("configurations enumerated", configurations.enumerate_goal, world, gi, gj)
            g = timed("goal graph", graph.goal_graph, world, gi, gj, job.angle_weight)
            starts = timed("goal graph", graph.start_states, world, sub)
            v = timed("cost-to-go (Dijkstra)", graph.cost_to_go, g)
            paths = timed("greedy walk and paths", exact.solve_exact, g, sub.config_id.to_numpy(), starts,
                          job.tie_tolerance, v)
            aud = sub[sub.config_id.isin(want)]
            if len(aud):
                timed("A* audit", search.audit_goal, g, v, aud, job.angle_weight, job.heuristic)
            r = timed("extraction (runs, transitions table)", transitions.runs, paths)
            tr = timed("extraction (runs, transitions table)", transitions.transitions_table, paths, r)
            ct = timed("configurations table", transitions.configurations_table, sub, paths, job.solver)
            timed("Parquet: transitions", dataset.write_partition, tr, stg, "transitions", gi, gj)
            timed("Parquet: configurations", dataset.write_partition, ct, stg, "configurations", gi, gj)
            timed("configuration-space counts", chunks.goal_counts, paths, r)
    return first, cpu, len(jobs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="paper")
    a = ap.parse_args()
    m = machine()
    first, cpu, n = steps(a.spec)
    blas = float(subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True).stdout)
    total = sum(cpu.values())
    rows = [("first goal graph (the world's tables, numba's one-time start, its first kernel)", f"{first:.2f} s",
             "wall, one thread; both stage threads wait for it"),
            ("numba's BLAS probe: import scipy.linalg", f"{blas:.2f} s",
             "part of numba's start: a child process, after numpy, pandas, pyarrow and numba; wall")]
    rows += [(f"{k}", f"{v:.3f} s = {v / total:.0%}", f"thread CPU over {n} goals")
             for k, v in sorted(cpu.items(), key=lambda kv: -kv[1])]
    rows.append(("every step, one thread", f"{total:.2f} s", f"{a.spec}; thread CPU, the first goal graph aside"))
    record("stage-phases", m, rows, {"first_goal_graph_s": first, "scipy_linalg_s": blas, "cpu": dict(cpu)})
    for r in rows:
        print(" | ".join(r))


if __name__ == "__main__":
    main()
