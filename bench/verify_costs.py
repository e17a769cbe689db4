"""Check a transitions dataset's optimal costs against an independent computation.

For every goal: the state graph is rebuilt from ``World.step`` and
``cspace.features`` alone (none of rplan.lattice.search), and a plain heapq Dijkstra
runs backwards from the goal states; every configuration's cost in the
dataset must agree to 1e-6.

Run: .venv/bin/python bench/verify_costs.py [DATASET_DIR]   (default: the paper spec's)
"""

from __future__ import annotations

import heapq
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from pipeline.data_dir import data_root
from pipeline.spec import load_spec
from rplan.lattice import cspace
from rplan.store import dataset
from rplan.store.catalog import Catalog

TOL = 1e-6


def independent_costs(world, gi, gj, angle_weight):
    poses = [(ri, rj, k, bi, bj) for ri in range(-world.margin, world.nx_map + world.margin)
             for rj in range(-world.margin, world.ny_map + world.margin) for k in range(8)
             for bi in range(-world.margin, world.nx_map + world.margin)
             for bj in range(-world.margin, world.ny_map + world.margin) if (ri, rj) != (bi, bj)]
    arr = np.array(poses)
    goal = np.array([gi * world.cell, gj * world.cell], float)
    feat = lambda a: cspace.features(a[:, :2] * world.cell, a[:, 2] * 45.0, a[:, 3:5] * world.cell, goal)  # noqa: E731
    f0 = feat(arr)
    preds = defaultdict(list)
    for act in range(3):
        *nxt, ok = world.step(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4], act)
        nxt = np.stack(nxt, axis=1)
        not_done = ~((arr[:, 3] == gi) & (arr[:, 4] == gj))
        ok &= not_done
        c = cspace.distance(f0, feat(nxt), angle_weight)
        for src, dst, w in zip(map(tuple, arr[ok]), map(tuple, nxt[ok]), c[ok]):
            preds[dst].append((src, w))
    dist = {p: 0.0 for p in poses if (p[3], p[4]) == (gi, gj)}
    heap = [(0.0, p) for p in dist]
    heapq.heapify(heap)
    while heap:
        d, p = heapq.heappop(heap)
        if d > dist[p]:
            continue
        for q, w in preds[p]:
            nd = d + w
            if nd < dist.get(q, np.inf):
                dist[q] = nd
                heapq.heappush(heap, (nd, q))
    return dist


def main() -> None:
    spec = load_spec("paper")
    d = Path(sys.argv[1]) if len(sys.argv) > 1 else Catalog(data_root()).dataset_dir(spec.dataset_id())
    world, angle_weight = spec.world.build(), spec.angle_weight
    cf = dataset.read_table(d, "configurations")
    t = time.perf_counter()
    worst, n = 0.0, 0
    for (gi, gj), grp in cf.groupby(["goal_i", "goal_j"]):
        dist = independent_costs(world, int(gi), int(gj), angle_weight)
        ref = np.array([dist.get((r.robot_i, r.robot_j, r.heading, r.box_i, r.box_j), np.inf)
                        for r in grp.itertuples()])
        both_inf = np.isinf(ref) & np.isinf(grp.cost.to_numpy())
        err = np.where(both_inf, 0.0, np.abs(ref - grp.cost.to_numpy()))
        worst = max(worst, float(err.max()))
        n += len(grp)
    print(f"{n:,} configurations of {d.name}: max |cost - independent| = {worst:.2e} "
          f"({'OK' if worst <= TOL else 'FAIL'}, tolerance {TOL:g}; {time.perf_counter() - t:.0f} s)")
    sys.exit(0 if worst <= TOL else 1)


if __name__ == "__main__":
    main()
