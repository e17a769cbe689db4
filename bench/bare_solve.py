"""The bare solve: the exact optimal cost of every configuration of a spec, and nothing else, as one process.

The yardstick of the whole-command figures (``bench/bench_cli.py``): a user who only wanted the costs
would write this. It builds each goal's state graph with the lattice world's step costs
(:func:`rplan.lattice.search.goal_graph`, the world model) and hands it to scipy's multi-source
Dijkstra directly (``scipy.sparse.csgraph.dijkstra`` from the goal states on the reversed graph), one
goal after another on one core; no Prefect, no extraction of behaviour sequences, no Parquet, no audit.

Run: .venv/bin/python bench/bare_solve.py [--spec paper]   (prints one JSON line)
"""

from __future__ import annotations

import argparse
import json
import time
import tomllib
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from rplan.lattice import configurations
from rplan.lattice.search import goal_graph, start_states
from rplan.lattice.world import World

SPECS = Path(__file__).resolve().parent.parent / "pipeline" / "specs"


def solve_costs(preset: str) -> dict:
    """The preset's world read from its TOML (not through the spec loader), every configuration solved."""
    w = tomllib.loads((SPECS / f"{preset}.toml").read_text())["world"]
    world = World(w["width_px"], w["height_px"], w["cell_px"], w["margin"])
    configs = configurations.enumerate_all(world)
    total, solved = 0.0, 0
    for (gi, gj), grp in configs.groupby(["goal_i", "goal_j"], sort=True):
        g = goal_graph(world, int(gi), int(gj), world.default_angle_weight)
        src, act = np.nonzero(np.isfinite(g.costs))
        dst = world.successors[src, act]
        rev = csr_matrix((g.costs[src, act], (dst, src)), shape=(world.n_states, world.n_states))
        v = dijkstra(rev, directed=True, indices=np.flatnonzero(g.is_goal), min_only=True)
        cost = v[start_states(world, grp)]
        ok = np.isfinite(cost)
        solved += int(ok.sum())
        total += float(cost[ok].sum())
    return {"configurations": len(configs), "solved": solved, "cost_sum": round(total, 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="paper", help="a preset of pipeline/specs with configurations mode 'all'")
    a = ap.parse_args()
    t = time.perf_counter()
    out = solve_costs(a.spec)
    out["solve_s"] = round(time.perf_counter() - t, 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
