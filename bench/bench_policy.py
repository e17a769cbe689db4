"""Benchmark: back-tracking, consolidation and policy throughput on the full paper plan.

Run: ``.venv/bin/python bench/bench_policy.py [--closed-loop] [--repeat N]``.
Builds the paper transitions (every configuration, exact solver) in memory,
then times each stage (the median of ``--repeat`` runs where stated, else one) and prints a small table; writes section ``policy`` of
bench/results.json. Target (issue 12): ``predict`` >= 200,000 states/s, off-manifold states included.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import machine  # noqa: E402
from _nearest_profile import profile  # noqa: E402
from _results import record  # noqa: E402

from rplan import plan as PL
from rplan.lattice import configurations, cspace, search, transitions
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import World
from rplan.plan import backtrack as bt
from rplan.plan import closedloop as cl
from rplan.plan import consolidation as C
from rplan.plan import context_policy as P
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.plan_params import ConsolidationParams, ContextParams


def median_run(fn, repeat):
    """``fn()``'s result and the median of ``repeat`` timed runs."""
    out, times = None, []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, float(np.median(times))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--n", type=int, default=200_000, help="states per predict call")
    ap.add_argument("--closed-loop", action="store_true", help="also run the closed loop on every configuration")
    a = ap.parse_args(argv)

    mach = machine()
    rows = []
    w = World()
    cfg = configurations.enumerate_all(w)
    t = time.perf_counter()
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg)], ignore_index=True)
    rows.append(("search + transitions (paper)", f"{time.perf_counter() - t:.2f} s", f"{len(df):,} transitions"))

    r, s = median_run(lambda: bt.backtrack(df), a.repeat)
    rows.append(("back-tracking", f"{s:.2f} s", f"{r.n_levels} SBMs, {r.summary()['leftovers']} leftovers"))
    d = r.dbms()
    rows.append(("DBMs before consolidation", "", f"{len(d):,}"))
    it, s = median_run(lambda: r.interior_states(w), a.repeat)
    rows.append(("interior states", f"{s:.2f} s", f"{len(it):,} states"))
    cp = ConsolidationParams()
    c, s = median_run(lambda: C.consolidate(d, cp, interior=it), a.repeat)
    rows.append((f"consolidation (leader rho={cp.rho:g}, condensed)", f"{s:.2f} s",
                 f"{len(c.dbms):,} DBMs, {len(c.prototypes):,} filter states"))
    c2, s = median_run(lambda: C.consolidate(d, ConsolidationParams(prototypes="maximin", cap=16)), a.repeat)
    rows.append(("consolidation (leader, maximin cap 16)", f"{s:.2f} s", f"{len(c2.dbms):,} DBMs, {len(c2.prototypes):,} filter states"))
    plan = PL.build_plan(r, c)
    pol, s = median_run(lambda: FilterPolicy().fit(plan), a.repeat)
    rows.append(("policy fit (KD-tree)", f"{s:.3f} s", f"{len(pol.prototypes_):,} prototypes"))

    rng = np.random.default_rng(0)
    lattice = df[list(STATE_COLUMNS)].to_numpy()[rng.integers(0, len(df), a.n)]
    noisy = lattice + rng.normal(0, 3.0, lattice.shape)
    noisy[:, 0::2] = np.abs(noisy[:, 0::2])
    nu = max(1, a.n // 10)
    uniform = np.column_stack([rng.uniform(0, 250, nu), rng.uniform(-180, 180, nu)] * 3)
    # valid states off the lattice: continuous scenes on and around the map (what a robot perceives)
    ns = a.n // 4
    scenes = cspace.features(np.column_stack([rng.uniform(-40, 160, ns), rng.uniform(-40, 120, ns)]),
                             rng.uniform(-180, 180, ns),
                             np.column_stack([rng.uniform(-20, 140, ns), rng.uniform(-20, 100, ns)]),
                             np.column_stack([rng.uniform(0, 120, ns), rng.uniform(0, 80, ns)]))
    for name, q in (("lattice states", lattice), ("lattice + N(0, 3) noise", noisy),
                    ("continuous scenes (valid, off the lattice)", scenes),
                    ("uniform random 6-D (not a valid scene)", uniform)):
        _, s = median_run(lambda q=q: pol.predict(q), a.repeat)
        rows.append((f"predict, {name}", f"{len(q) / s:,.0f} states/s", f"{len(q):,} states in {s:.3f} s, median of {a.repeat}"))
    # where the far states' time goes: boxes the depth-first search opens vs the least any search with this bound opens
    for name, q in (("continuous scenes", scenes[:500]), ("uniform random 6-D", uniform[:500])):
        pr = profile(pol.index_.kernel, q)
        rows.append((f"profile, {name}", f"{pr['opened']:.0f} boxes/state",
                     f"minimum with this bound {pr['minimum']:.0f} of {pr['boxes']:,.0f}; {pr['distances']:.0f} distances/state"))
    ctx = P.ContextPolicy(ContextParams(margin=1.0, prefer="lower")).fit(plan)
    _, s = median_run(lambda: ctx.predict_context(noisy, rng.integers(0, 17, a.n)), a.repeat)
    rows.append(("context predict, noisy states", f"{a.n / s:,.0f} states/s", ""))
    one = noisy[:1000]
    lat = []
    for st in one:
        t = time.perf_counter()
        pol.select(st)
        lat.append(time.perf_counter() - t)
    lat = np.asarray(lat) * 1e6
    rows.append(("single select latency (noisy state)", f"{np.median(lat):.0f} us",
                 f"median of {len(lat):,}; p95 {np.percentile(lat, 95):.0f} us"))
    # exactness spot check against brute force
    sub = noisy[:2000]
    x = pol.prototypes_
    best = np.concatenate([cspace.pairwise_distance(sub[i:i + 100], x, pol.angle_weight_).min(axis=1)
                           for i in range(0, len(sub), 100)])
    got = pol.select_many(sub)["distance"]
    rows.append(("exactness vs brute force (2,000 noisy states)", "", f"max |dD| = {np.abs(best - got).max():.2e}"))

    if a.closed_loop:
        opt = cl.optimal_outcomes(w, cfg)
        for name, p in (("memoryless", pol), ("context", ctx), ("ceiling table", cl.ceiling_policy(w))):
            res = cl.run(p, w, cfg, optimal=opt).summary()
            rows.append((f"closed loop, {name}", f"{res['seconds']:.1f} s",
                         f"success {res['success_rate']:.4%}, cost ratio {res['cost_ratio_mean']:.4f}"))

    record("policy", mach, rows, {"n": a.n, "repeat": a.repeat})
    wcol = max(len(r_[0]) for r_ in rows)
    w2 = max(len(r_[1]) for r_ in rows)
    print(f"{'stage':<{wcol}}  {'time / rate':>{w2}}  detail")
    print("-" * (wcol + w2 + 30))
    for n_, v, dtl in rows:
        print(f"{n_:<{wcol}}  {v:>{w2}}  {dtl}")


if __name__ == "__main__":
    main()
