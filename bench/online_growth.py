"""Online filter growth (the paper's 3.4) on the reactive rung: a learning curve over one run's episodes.

    .venv/bin/python bench/online_growth.py PLAN_DIR [--seed 1000] [--episodes 1000] [--block 100]
        [--suite unseen] [--out bench/online_growth.md]

One :class:`rplan.plan.filter_policy.FilterPolicy` with ``online=True`` runs ``--episodes`` episodes of
``--suite`` (drawn by ``pipeline.validation_steps.make_suites`` with suite seed ``--seed``) in order,
through the ``reactive`` rung: every perceived state at a decision joins the filter that won it, and
keeps that filter state's target, so the filters grow over the run. The frozen plan runs the same
episodes beside it (two processes). Success per block of ``--block`` episodes with 95% Wilson
intervals, and the filter states the online policy holds at the end of each block.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from pipeline.validation_steps import make_suites
from rplan.lattice.world import World
from rplan.physics.ablation import Variant
from rplan.physics.metrics import wilson_interval
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import run_chunk
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.io import load_plan
from rplan.plan.plan_params import PolicyParams


def _suite(name: str, seed: int, n: int) -> pd.DataFrame:
    sizes = {"lattice": 0, "unseen": 0, "outside_map": 0, "robustness": 0}
    sizes[name] = n // 6 if name == "robustness" else n
    return make_suites(SimpleNamespace(seed=seed, **sizes), World(120, 80, 20, 2))


def _run(job) -> tuple[np.ndarray, list[int]]:
    plan_dir, suite, seed, n, block, online = job
    policy = FilterPolicy(PolicyParams(online=online)).fit(load_plan(plan_dir))
    agent, params = Variant("reactive", "rung", plan_dir, "reactive").make(PhysicsParams(), plan=policy)
    configs = _suite(suite, seed, n)
    ok, sizes = [], []
    for start in range(0, len(configs), block):
        m, _ = run_chunk(configs, range(start, min(start + block, len(configs))), agent, params, seed)
        ok.extend(m.success.astype(bool).tolist())
        sizes.append(int(len(policy.prototypes_)))
    return np.asarray(ok), sizes


def table(frozen: np.ndarray, online: np.ndarray, sizes: list[int], block: int) -> str:
    out = ["| episodes | frozen plan | online growth | filter states (online) |", "|---|---|---|---|"]
    for b, start in enumerate(range(0, len(frozen), block)):
        cells = []
        for ok in (frozen, online):
            part = ok[start:start + block]
            lo, hi = wilson_interval(int(part.sum()), len(part))
            cells.append(f"{part.mean():.1%} ({lo:.1%}-{hi:.1%})")
        out.append(f"| {start + 1}-{start + len(frozen[start:start + block])} | {cells[0]} | {cells[1]} | "
                   f"{sizes[b]:,} |")
    cells = []
    for ok in (frozen, online):
        lo, hi = wilson_interval(int(ok.sum()), len(ok))
        cells.append(f"**{ok.mean():.1%}** ({lo:.1%}-{hi:.1%})")
    out.append(f"| all {len(frozen)} | {cells[0]} | {cells[1]} | |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan")
    ap.add_argument("--suite", default="unseen", choices=("lattice", "unseen", "outside_map", "robustness"))
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--block", type=int, default=100)
    ap.add_argument("--out", default=str(Path(__file__).with_name("online_growth.md")))
    a = ap.parse_args(argv)
    jobs = [(a.plan, a.suite, a.seed, a.episodes, a.block, online) for online in (False, True)]
    with ProcessPoolExecutor(2) as ex:
        (frozen, _), (online, sizes) = ex.map(_run, jobs)
    plan = load_plan(a.plan)
    text = (f"## Online filter growth on the reactive rung (plan `{plan.plan_id[:8]}`, {a.suite} suite, seed "
            f"{a.seed})\n\nThe same episodes in the same order; the online policy learns across the whole run. "
            f"Printed by `bench/online_growth.py`.\n\n{table(frozen, online, sizes, a.block)}\n")
    print(text)
    Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
