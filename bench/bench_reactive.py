"""Reactive rung speed: one decision through the plan's filters and its target, and validation episodes.

    .venv/bin/python bench/bench_reactive.py [PLAN_DIR] [--episodes 400] [--states 2000]

``PLAN_DIR`` defaults to the default plan of the newest ``paper`` build under ``data/`` (``make run``'s).

Section ``reactive`` of bench/results.{json,md}:

* a decision: ``FilterPolicy.step`` on a perceived unseen scene (the nearest filter and its target state)
  plus the target frame (``target_view``, ``turn_index`` / ``forward_start``): median and p95 over
  ``--states`` scenes of the unseen suite, one at a time as the robot asks;
* validation throughput: ``--episodes`` unseen episodes of the ``reactive`` rung on 1 and 2 processes
  (``rplan.physics.runs.run_chunk``; episodes end at success or failure as in a validation run),
  episodes per minute of wall time, median of 3.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the bench helpers, as the other scripts
from _measure import machine, median_of  # noqa: E402
from _results import record  # noqa: E402

from pipeline.validation_steps import make_suites  # noqa: E402
from rplan.lattice.cspace import features_one  # noqa: E402
from rplan.lattice.world import FORWARD, TURN_LEFT, World  # noqa: E402
from rplan.physics.ablation import Variant  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.physics.runs import run_chunk  # noqa: E402
from rplan.physics.targets import forward_start, target_view, turn_index  # noqa: E402
from rplan.plan.filter_policy import FilterPolicy  # noqa: E402
from rplan.plan.io import load_plan  # noqa: E402
from rplan.plan.plan_params import PolicyParams  # noqa: E402
from rplan.store.catalog import Catalog  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _suite(n: int, seed: int = 1000):
    vspec = SimpleNamespace(seed=seed, lattice=0, unseen=n, outside_map=0, robustness=0)
    return make_suites(vspec, World(120, 80, 20, 2))


def decision_latency(plan, n: int) -> tuple[float, float]:
    """Median and p95 seconds of one reactive decision (policy step + target frame)."""
    policy = FilterPolicy(PolicyParams()).fit(plan)
    ex = policy.execution_  # the plan's own execution: its cell and its targets' parameters
    scenes = _suite(n)
    times = []
    for s in scenes.itertuples():
        t0 = time.perf_counter()
        state = features_one(s.robot_x, s.robot_y, s.heading_deg, s.box_x, s.box_y, s.goal_x, s.goal_y)
        b, info = policy.step(state)
        theta = math.radians(s.heading_deg)
        view = target_view(np.asarray(info["target"]), state, s.robot_x, s.robot_y, theta, ex.cell_px,
                           ex.box_weight)
        if b == FORWARD:
            forward_start(view, s.robot_x, s.robot_y, ex.min_forward_px)
        else:
            turn_index(view, theta, 1 if b == TURN_LEFT else -1, ex.min_turn_deg)
        times.append(time.perf_counter() - t0)
    t = np.asarray(times)
    return float(np.median(t)), float(np.percentile(t, 95))


def _episodes(job) -> int:
    plan_dir, lo, hi, n = job
    agent, params = Variant("reactive", "rung", plan_dir, "reactive").make(PhysicsParams())
    m, _ = run_chunk(_suite(n), range(lo, hi), agent, params, 1000)
    return len(m)


def throughput(plan_dir: str, n: int, procs: int) -> float:
    """Episodes per wall minute over ``n`` unseen reactive episodes on ``procs`` processes."""
    cuts = np.linspace(0, n, procs + 1).astype(int)
    jobs = [(plan_dir, int(a), int(b), n) for a, b in zip(cuts[:-1], cuts[1:])]
    with ProcessPoolExecutor(procs) as ex:
        list(ex.map(_episodes, [(plan_dir, 0, 1, n)] * procs))  # warm: imports, plan load
        t = time.perf_counter()
        done = sum(ex.map(_episodes, jobs))
        return 60.0 * done / (time.perf_counter() - t)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan", nargs="?", default=None)
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--states", type=int, default=2000)
    a = ap.parse_args(argv)
    if a.plan is None:
        cat = Catalog(os.path.join(REPO, "data"))
        plans = cat.latest_set("paper")
        if plans is None:
            raise SystemExit("bench_reactive: no paper build under data/ (run `make run` first) and no PLAN_DIR")
        a.plan = str(cat.plan_dir(plans.default))
    mach = machine()
    plan = load_plan(a.plan)
    med, p95 = decision_latency(plan, a.states)
    rates = {p: median_of([throughput(a.plan, a.episodes, p) for _ in range(3)]) for p in (1, 2)}
    rows = [("reactive decision (filters + target)", f"{med * 1e6:,.0f} us",
             f"median of {a.states} unseen scenes; p95 {p95 * 1e6:,.0f} us; plan {plan.plan_id[:8]}, "
             f"{len(plan.prototypes):,} filter states; target < 500 us"),
            *((f"reactive validation, {p} process{'es' if p > 1 else ''}", f"{r:,.0f} episodes/min",
               f"{a.episodes} unseen episodes (ending at success or failure), median of 3"
               + ("; target >= 2,000 on 2" if p == 2 else "")) for p, r in rates.items())]
    for row in rows:
        print(" | ".join(row))
    record("reactive", mach, rows, {"decision_median_s": med, "decision_p95_s": p95,
                                    "episodes_per_min": {str(k): v for k, v in rates.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
