"""Benchmark: exact search + extraction + Parquet writing for the full paper spec,
and the paper's A* per configuration beside networkx.astar_path on a sample.

Run: .venv/bin/python bench/bench_search.py [--sample 150] [--workers 2]
Excludes interpreter and Prefect start-up: the stage functions are called
directly, the same ones the build-plan tasks call.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from functools import partial
from pathlib import Path

import networkx as nx
import numpy as np

from pipeline import stages
from pipeline.spec import load_spec
from rplan import artefact, configurations, cspace, search


def _chunk(spec, staging, c):
    return stages.stage_search(spec, staging, c), stages.stage_extract(spec, staging, c)


def full_build(workers: int, pool: str = "processes") -> dict:
    spec = load_spec("paper", ["search.astar_audit=0", "search.chunk_goals=3"])
    with tempfile.TemporaryDirectory() as d:
        final = Path(d) / "transitions" / spec.dataset_id()
        t0 = time.perf_counter()
        staging = artefact.staging_dir(final)
        chunks = stages.stage_enumerate(spec, staging)
        t1 = time.perf_counter()

        Pool = ProcessPoolExecutor if pool == "processes" else ThreadPoolExecutor
        with Pool(workers) as ex:
            if pool == "processes":  # start the workers before timing, as a warm task runner would be
                list(ex.map(abs, range(workers)))
            t1 = time.perf_counter()
            res = list(ex.map(partial(_chunk, spec, staging), chunks))
        t2 = time.perf_counter()
        out = stages.stage_publish(spec, staging, final, [e for _, e in res], [s for s, _ in res], {"n": 0}, t0)
        t3 = time.perf_counter()
        m = artefact.read_manifest(out)
        size = sum(p.stat().st_size for p in out.rglob("*.parquet"))
    return {"configs": m["rows"]["configurations"], "transitions": m["rows"]["transitions"],
            "enumerate_s": t1 - t0, "search_extract_write_s": t2 - t1, "publish_s": t3 - t2, "total_s": t3 - t0,
            "parquet_mb": size / 1e6}


def astar_vs_networkx(n: int, seed: int) -> dict:
    spec = load_spec("paper")
    world = spec.world.build()
    lam = spec.angle_weight
    cf = configurations.enumerate_all(world)
    rng = np.random.default_rng(seed)
    pick = cf.iloc[np.sort(rng.choice(len(cf), n, replace=False))]
    t_ours = t_nx = t_graph = 0.0
    agree = subopt = 0
    for (gi, gj), grp in pick.groupby(["goal_i", "goal_j"]):
        g = search.goal_graph(world, int(gi), int(gj), lam)
        ag = search.AstarGraph(g, lam)
        h = search.heuristic_values(g, lam)
        v = search.cost_to_go(g)
        tg = time.perf_counter()
        G = nx.DiGraph()
        src, act = np.nonzero(np.isfinite(g.costs))
        G.add_weighted_edges_from(zip(src.tolist(), g.successors[src, act].tolist(), g.costs[src, act].tolist()))
        target = -1  # virtual sink reached from every goal state at zero cost
        G.add_weighted_edges_from((int(s), target, 0.0) for s in np.flatnonzero(g.is_goal))
        hl = h.tolist()
        t_graph += time.perf_counter() - tg
        for s in search.start_states(world, grp):
            t = time.perf_counter()
            r = ag.path(int(s))
            t_ours += time.perf_counter() - t
            ours = float(g.costs[np.asarray(r[0][:-1]), np.asarray(r[1])].sum()) if r[1] else 0.0
            t = time.perf_counter()
            p = nx.astar_path(G, int(s), target, heuristic=lambda u, _t: 0.0 if u == target else hl[u], weight="weight")
            t_nx += time.perf_counter() - t
            theirs = float(sum(G[a][b]["weight"] for a, b in zip(p[:-1], p[1:])))
            agree += abs(ours - theirs) < 1e-6
            subopt += ours > v[s] + 1e-9
    return {"n": n, "astar_ms": 1e3 * t_ours / n, "networkx_ms": 1e3 * t_nx / n, "ratio": t_nx / t_ours,
            "networkx_graph_build_s": t_graph, "same_cost": agree, "astar_suboptimal": subopt}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sample", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pool", choices=["processes", "threads"], default="processes")
    a = ap.parse_args()
    b = full_build(a.workers, a.pool)
    print(f"full paper spec, exact solver, {a.workers} {a.pool}")
    print(f"  configurations        {b['configs']:>12,}")
    print(f"  transitions           {b['transitions']:>12,}")
    print(f"  enumerate             {b['enumerate_s']:>10.2f} s")
    print(f"  search+extract+write  {b['search_extract_write_s']:>10.2f} s")
    print(f"  publish (manifest)    {b['publish_s']:>10.2f} s")
    print(f"  total                 {b['total_s']:>10.2f} s   (target < 5 s)")
    print(f"  parquet on disk       {b['parquet_mb']:>10.1f} MB")
    r = astar_vs_networkx(a.sample, a.seed)
    print(f"paper A* on {r['n']} sampled configurations (same graph, same heuristic)")
    print(f"  rplan astar           {r['astar_ms']:>10.2f} ms / configuration")
    print(f"  networkx.astar_path   {r['networkx_ms']:>10.2f} ms / configuration  (+{r['networkx_graph_build_s']:.1f} s graph build)")
    print(f"  speed ratio           {r['ratio']:>10.1f} x")
    print(f"  same path cost        {r['same_cost']} / {r['n']};  A* suboptimal vs exact: {r['astar_suboptimal']}")
    per_cfg_exact = b["search_extract_write_s"] / b["configs"] * 1e3
    print(f"  exact (amortised)     {per_cfg_exact:>10.4f} ms / configuration incl. extraction and Parquet")


if __name__ == "__main__":
    main()
