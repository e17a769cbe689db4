"""Cost of one BehaviorTree.CPP / py_trees tick of an exported plan vs a direct ``FilterPolicy.select``.

    python bench/bench_bt.py [PLAN_DIR] [--n 3000]

Without PLAN_DIR the paper-sample plan is built in-process (a few seconds).
Prints microseconds per decision on the same states (the plan's filter
states, noisy copies and random states), and the agreement of the choices.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import pandas as pd

from rplan import plan as PL
from rplan.export.btcpp import write_btcpp
from rplan.export.engine import BTCppAgent
from rplan.export.pytrees import PyTreesAgent
from rplan.lattice import search, transitions
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import World
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.paper_sample import paper_sample_configs


def paper_sample_plan() -> PL.Plan:
    w = World()
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, paper_sample_configs(w))])
    return PL.make_plan(df, w, provenance={"spec": "paper-sample"})


def states(plan: PL.Plan, n: int, rng: np.random.Generator) -> np.ndarray:
    base = plan.prototypes[list(STATE_COLUMNS)].to_numpy()[rng.integers(0, len(plan.prototypes), n)]
    s = base + rng.normal(0, 4, base.shape) * (rng.random((n, 1)) < 0.5)
    s[:, 0::2] = np.abs(s[:, 0::2])
    return s


def per_call_us(fn, xs) -> float:
    t = time.perf_counter()
    for x in xs:
        fn(x)
    return (time.perf_counter() - t) / len(xs) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("plan", nargs="?", default=None)
    ap.add_argument("--n", type=int, default=3000)
    a = ap.parse_args()
    plan = PL.load_plan(a.plan) if a.plan else paper_sample_plan()
    xs = states(plan, a.n, np.random.default_rng(0))
    with tempfile.TemporaryDirectory() as d:
        xml = write_btcpp(plan, d)
        agent, pyt = BTCppAgent(xml), PyTreesAgent(xml)
        policy = FilterPolicy().fit(plan)
        nearest = agent.perception.nearest
        for fn in (policy.select, agent.select, pyt.select):  # warm up
            fn(xs[0])
        rows = [("FilterPolicy.select (direct)", per_call_us(policy.select, xs)),
                ("PerceiveNearest's query alone", per_call_us(nearest, xs)),
                ("BehaviorTree.CPP tick (behaviortreepy)", per_call_us(agent.select, xs)),
                ("py_trees tick", per_call_us(pyt.select, xs))]
        want = policy.select_many(xs)
        agree = [np.mean([(r["sbm"], r["dbm"]) == (s, d) for r, s, d in zip(map(ag.select, xs), want["sbm"], want["dbm"])])
                 for ag in (agent, pyt)]
    print(f"plan {plan.plan_id[:12]}: {plan.n_sbms} SBMs, {len(plan.dbms)} DBMs, {len(plan.prototypes)} filter states; "
          f"{a.n} states")
    for name, us in rows:
        print(f"  {name:<40s} {us:8.1f} us/decision")
    print(f"  tree walk overhead (BT.CPP - query)        {rows[2][1] - rows[1][1]:8.1f} us")
    print(f"  same DBM as select_many: BT.CPP {agree[0]:.4f}, py_trees {agree[1]:.4f}")


if __name__ == "__main__":
    main()
