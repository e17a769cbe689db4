"""Rows 1 and 2 of the execution ladder for one or more plans, as a Markdown table.

Row 1 ``paper_execution``: raw 6-D perception, re-decided every control tick
(``execution = "tick"``). Row 2 ``raw_completion``: raw perception, decisions
at behaviour completion (``execution = "lattice"``). Episodes are the
``unseen`` suite of :mod:`rplan.physics.suites` drawn with ``seed``; tune on
seeds 100-199, report on 1000+.

    python bench/paper_execution.py PLAN_DIR [PLAN_DIR ...] --seed 1000 --n 1000 [--rows 1,2]
"""
from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from rplan.physics.agents import run_episode
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.metrics import wilson_interval
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import episode_seed
from rplan.physics.suites import unseen_suite
from rplan.plan.filter_policy import FilterPolicy, PolicyParams
from rplan.plan.io import load_plan

ROWS = {1: ("paper_execution", PhysicsParams(perception="raw", execution="tick")),
        2: ("raw_completion", PhysicsParams(perception="raw"))}


def measure(policy, params: PhysicsParams, seed: int, n: int) -> tuple[int, int, Counter]:
    """Successes, episodes and failure reasons of ``policy`` on ``n`` unseen starts drawn with ``seed``."""
    configs = unseen_suite(np.random.default_rng(seed), n)
    ok, why = 0, Counter()
    for i in range(n):
        rng = np.random.default_rng(episode_seed(seed, i))
        res = run_episode(EpisodeConfig.from_mapping(configs.iloc[i]), policy, params, rng)
        ok += bool(res.success)
        if not res.success:
            why[res.failure] += 1
    return ok, n, why


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plans", nargs="+")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--rows", default="1,2")
    a = ap.parse_args(argv)
    print(f"unseen suite, seed {a.seed}, {a.n} episodes per row\n")
    print("| plan | row | success | 95% CI | failures | s |")
    print("|---|---|---|---|---|---|")
    for path in a.plans:
        plan = load_plan(path)
        for r in (int(x) for x in a.rows.split(",")):
            name, params = ROWS[r]
            policy = FilterPolicy(PolicyParams()).fit(plan)
            t = time.perf_counter()
            ok, n, why = measure(policy, params, a.seed, a.n)
            lo, hi = wilson_interval(ok, n)
            fails = ", ".join(f"{k} {v}" for k, v in why.most_common())
            print(f"| {plan.plan_id[:8]} | {r} {name} | {ok / n:.1%} ({ok}/{n}) | {lo:.1%}-{hi:.1%} | {fails} "
                  f"| {time.perf_counter() - t:.0f} |", flush=True)


if __name__ == "__main__":
    main()
