"""Benchmark: exact search + extraction + Parquet writing for the full paper spec,
and the paper's A* per configuration beside networkx's A* and Dijkstra on a sample.

Run: .venv/bin/python bench/bench_search.py [--sample 150] [--workers 2] [--repeat 3] [--command]

* stage functions: :func:`pipeline.build_steps.dataset_jobs` + :func:`pipeline.chunks.run_jobs` +
  :func:`pipeline.build_steps.stage_publish_results`, exactly what the ``search-extract`` task of
  ``rplan build`` runs (same threads and processes, one goal per job), start-up included; without the
  A* audit (the target's measure) and with the spec's;
* the exact solver alone (``cost_to_go`` + ``solve_exact`` per goal, its step costs timed apart as
  networkx's graph build is) beside the paper's A*, ``networkx.astar_path`` and
  ``networkx.dijkstra_path`` on the same sampled configurations and graphs;
* ``--command``: ``rplan build --spec paper --set plan.enabled=false`` as a whole process, cold
  (new data dir) and warm (the same again: every stage reused).

Medians of ``--repeat`` runs go to bench/results.json and bench/results.md (section ``search``).
"""

from __future__ import annotations

import argparse
import gc
import tempfile
import time
import sys
from pathlib import Path

import networkx as nx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import machine, median_of, run_command  # noqa: E402
from _results import record  # noqa: E402

from pipeline import build_steps, chunks  # noqa: E402
from pipeline.spec import load_spec  # noqa: E402
from rplan.lattice import configurations, search  # noqa: E402
from rplan.store import artefact  # noqa: E402
from rplan.store.staging import staging_dir  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def full_build(workers: int, audit: bool = True) -> dict:
    """The paper dataset as the build's search-extract task makes it (with the spec's A* audit, or none)."""
    spec = load_spec("paper", None if audit else ["search.astar_audit=0"])
    with tempfile.TemporaryDirectory() as d:
        final = Path(d) / "transitions" / spec.dataset_id()
        t0 = time.perf_counter()
        staging = staging_dir(final)
        jobs = build_steps.dataset_jobs(spec, staging)
        t1 = time.perf_counter()
        res = chunks.run_jobs(jobs, workers)
        t2 = time.perf_counter()
        out = build_steps.stage_publish_results(spec, staging, final, res, t0)
        t3 = time.perf_counter()
        m = artefact.read_manifest(out)
        size = sum(p.stat().st_size for p in out.rglob("*.parquet"))
    return {"configs": m["rows"]["configurations"], "transitions": m["rows"]["transitions"],
            "enumerate_s": t1 - t0, "search_extract_write_s": t2 - t1, "publish_s": t3 - t2, "total_s": t3 - t0,
            "audit_cpu_s": sum(r["audit_seconds"] for r in res), "parquet_mb": size / 1e6}


def whole_command() -> dict:
    """``rplan build --spec paper`` (dataset only) as a process: cold, then warm (everything reused)."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [str(REPO / ".venv" / "bin" / "rplan"), "build", "--spec", "paper", "--set", "plan.enabled=false",
               "--data-dir", d]
        cold = run_command(cmd)
        warm = run_command(cmd)
    return {"cold_s": cold["seconds"], "warm_s": warm["seconds"], "cold_rc": cold["rc"], "warm_rc": warm["rc"],
            "cold_peak_gib": cold["peak_rss_gib"]}


def exact_solver() -> dict:
    """The exact solver alone over every paper configuration, in this process: per goal the step costs
    (``goal_graph``, like networkx's graph build), then ``cost_to_go`` + ``solve_exact``."""
    spec = load_spec("paper")
    world = spec.world.build()
    cf = configurations.enumerate_all(world)
    t_graph = t_solve = 0.0
    for (gi, gj), grp in cf.groupby(["goal_i", "goal_j"]):
        t = time.perf_counter()
        g = search.goal_graph(world, int(gi), int(gj), spec.angle_weight)
        t_graph += time.perf_counter() - t
        starts = search.start_states(world, grp)
        t = time.perf_counter()
        search.solve_exact(g, grp.config_id.to_numpy(), starts, spec.search.tie_tolerance, search.cost_to_go(g))
        t_solve += time.perf_counter() - t
    return {"configs": len(cf), "graph_s": t_graph, "solve_s": t_solve,
            "solve_us": 1e6 * t_solve / len(cf), "with_graph_us": 1e6 * (t_graph + t_solve) / len(cf)}


def astar_vs_networkx(n: int, seed: int) -> dict:
    spec = load_spec("paper")
    world = spec.world.build()
    angle_weight = spec.angle_weight
    cf = configurations.enumerate_all(world)
    rng = np.random.default_rng(seed)
    pick = cf.iloc[np.sort(rng.choice(len(cf), n, replace=False))]
    t_ours = t_nx = t_dj = t_graph = 0.0
    agree = subopt = 0
    for (gi, gj), grp in pick.groupby(["goal_i", "goal_j"]):
        g = search.goal_graph(world, int(gi), int(gj), angle_weight)
        ag = search.AstarGraph(g, angle_weight)
        h = search.heuristic_values(g, angle_weight)
        v = search.cost_to_go(g)
        tg = time.perf_counter()
        G = nx.DiGraph()
        src, act = np.nonzero(np.isfinite(g.costs))
        G.add_weighted_edges_from(zip(src.tolist(), g.successors[src, act].tolist(), g.costs[src, act].tolist()))
        target = -1  # virtual sink reached from every goal state at zero cost
        G.add_weighted_edges_from((int(s), target, 0.0) for s in np.flatnonzero(g.is_goal))
        hl = h.tolist()
        t_graph += time.perf_counter() - tg
        gc.collect()
        gc.freeze()  # the big networkx graph out of the collector's way: neither solver pays for it
        for s in search.start_states(world, grp):
            t = time.perf_counter()
            r = ag.path(int(s))
            t_ours += time.perf_counter() - t
            ours = float(g.costs[np.asarray(r[0][:-1]), np.asarray(r[1])].sum()) if r[1] else 0.0
            t = time.perf_counter()
            p = nx.astar_path(G, int(s), target, heuristic=lambda u, _t: 0.0 if u == target else hl[u], weight="weight")
            t_nx += time.perf_counter() - t
            theirs = float(sum(G[a][b]["weight"] for a, b in zip(p[:-1], p[1:])))
            t = time.perf_counter()
            nx.dijkstra_path(G, int(s), target, weight="weight")
            t_dj += time.perf_counter() - t
            agree += abs(ours - theirs) < 1e-6
            subopt += ours > v[s] + 1e-9
        gc.unfreeze()
    return {"n": n, "astar_ms": 1e3 * t_ours / n, "networkx_ms": 1e3 * t_nx / n, "ratio": t_nx / t_ours,
            "networkx_dijkstra_ms": 1e3 * t_dj / n,
            "networkx_graph_build_s": t_graph, "same_cost": agree, "astar_suboptimal": subopt}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sample", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--command", action="store_true", help="also time the whole 'rplan build' process, cold and warm")
    a = ap.parse_args()
    mach = machine()
    runs = [full_build(a.workers) for _ in range(a.repeat)]
    b = {k: median_of([r[k] for r in runs]) for k in runs[0]}
    bare = [full_build(a.workers, audit=False) for _ in range(a.repeat)]
    nb = {k: median_of([r[k] for r in bare]) for k in bare[0]}
    ex = [exact_solver() for _ in range(a.repeat)]
    e = {k: median_of([r[k] for r in ex]) for k in ex[0]}
    r = astar_vs_networkx(a.sample, a.seed)
    stage_us = nb["search_extract_write_s"] / nb["configs"] * 1e6
    nx_us = r["networkx_ms"] * 1e3
    rows = [
        ("configurations / transitions", f"{b['configs']:,.0f} / {b['transitions']:,.0f}", "paper"),
        ("search + extract + Parquet", f"{nb['search_extract_write_s']:.2f} s",
         f"{a.workers} workers (run_jobs: threads of this process, spawned processes past two), start-up "
         "included; no A* audit; target < 3 s"),
        ("same + the spec's A* audit (150 configurations)", f"{b['search_extract_write_s']:.2f} s",
         f"audit CPU {b['audit_cpu_s']:.2f} s on the same graphs"),
        ("publish (summary, manifest)", f"{b['publish_s']:.2f} s", ""),
        ("dataset stage total (with audit)", f"{b['total_s']:.2f} s", f"{b['parquet_mb']:.1f} MB Parquet"),
        ("exact solver, amortised", f"{e['solve_us']:.2f} us / configuration",
         f"cost_to_go + solve_exact, 1 process; step costs (goal_graph) {e['graph_s']:.2f} s more: "
         f"{e['with_graph_us']:.2f} us with them"),
        ("dataset stage, amortised", f"{stage_us:.2f} us / configuration",
         f"incl. extraction, Parquet, {a.workers} workers"),
        ("paper A* (rplan)", f"{r['astar_ms']:.2f} ms / configuration", f"{r['n']} sampled configurations"),
        ("networkx.astar_path", f"{r['networkx_ms']:.2f} ms / configuration",
         f"graph build +{r['networkx_graph_build_s']:.1f} s not counted; {nx_us / e['solve_us']:,.0f}x exact "
         f"(target >= 1,000x); {nx_us / e['with_graph_us']:,.0f}x exact with step costs; "
         f"{nx_us / stage_us:,.0f}x the whole stage"),
        ("networkx.dijkstra_path", f"{r['networkx_dijkstra_ms']:.2f} ms / configuration",
         f"{r['networkx_dijkstra_ms'] * 1e3 / e['solve_us']:,.0f}x exact"),
        ("rplan A* vs networkx A*", f"{r['ratio']:.1f} x", f"same cost {r['same_cost']}/{r['n']}; "
         f"A* suboptimal vs exact {r['astar_suboptimal']}"),
    ]
    data = {"runs": runs, "median": b, "no_audit": nb, "exact": e, "peers": r}
    if a.command:
        c = whole_command()
        rows += [("rplan build --spec paper (dataset only), cold", f"{c['cold_s']:.1f} s",
                  f"whole process, rc {c['cold_rc']}, peak {c['cold_peak_gib']:.2f} GiB"),
                 ("same, warm (reused)", f"{c['warm_s']:.1f} s", f"rc {c['warm_rc']}")]
        data["command"] = c
    for row in rows:
        print(f"  {row[0]:<44} {row[1]:>28}  {row[2]}")
    record("search", mach, rows, data)


if __name__ == "__main__":
    main()
