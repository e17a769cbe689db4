"""The reactive rung lever by lever, on tuning seeds: each change alone against the chosen setting.

    .venv/bin/python bench/reactive_levers.py PLAN_DIR [--seed 100] [--episodes 300] [--out bench/reactive_levers.md]

Every row runs the same episodes (the validation suites of ``pipeline.validation_steps.make_suites``
with suite seed ``--seed``, which must be a tuning seed, :data:`bench.tuning.TUNING_SEEDS`):
``--episodes`` unseen and outside-map starts and ``--episodes / 6`` per robustness subset. A row is
the ``reactive`` rung of :mod:`rplan.physics.ablation` with the plan's own execution parameters and
one change (or the rung named). 95% Wilson intervals. Writes Markdown to stdout and ``--out``.
"""

from __future__ import annotations

import argparse
import copy
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace


from pipeline.validation_steps import make_suites
from rplan.lattice.world import World
from rplan.physics.ablation import Variant
from rplan.physics.metrics import summarise
from rplan.physics.params import PhysicsParams
from tuning import TUNING_SEEDS  # bench/tuning.py, beside this script
from rplan.physics.runs import run_chunk
from rplan.plan.io import load_plan

SUITES = ("unseen", "outside_map", "robustness")
#: (row, rung, execution overrides after the rung's, plan execution change, selection angle weight, rules)
LEVERS = (
    ("reactive (chosen: box weight 0.5, min turn 10 deg, min forward 10 px)", "reactive", {}, {}, None),
    ("target frame: the robot's own (= raw_completion)", "raw_completion", {}, {}, None),
    ("box weight 0 (goal exact)", "reactive", {}, {"box_weight": 0.0}, None),
    ("box weight 1 (box exact)", "reactive", {}, {"box_weight": 1.0}, None),
    ("min turn 0 deg", "reactive", {}, {"min_turn_deg": 0.0}, None),
    ("min turn 20 deg", "reactive", {}, {"min_turn_deg": 20.0}, None),
    ("min forward 0 px", "reactive", {}, {"min_forward_px": 0.0}, None),
    ("min forward 20 px", "reactive", {}, {"min_forward_px": 20.0}, None),
    ("selection angle weight 2 px/deg (eq. 2 only)", "reactive", {}, {}, 2.0),
    ("+ both rewriting rules (a different rung, not the plan's own)", "reactive",
     {"no_reversal": "forward", "blocked_alternative": True}, {}, None),
    ("paper_execution (tick-time decisions, no targets)", "paper_execution", {}, {}, None),
)


def _row(job) -> dict:
    plan_dir, seed, episodes, (name, rung_name, ov, pe, aw) = job
    plan = load_plan(plan_dir)
    if aw is not None:  # the selection metric only: the plan's filters are untouched
        plan = copy.copy(plan)
        plan.params = {**plan.params, "angle_weight": float(aw)}
    if pe:  # the plan's own execution changed, the plan otherwise as it is
        plan = copy.copy(plan)
        plan.params = {**plan.params, "execution": {**plan.params["execution"], **pe}}
    agent, params = Variant(name, "rung", plan_dir, rung_name).make(PhysicsParams(), plan=plan)
    params = replace(params, executor=replace(params.executor, **ov))  # the lever's, after the rung's
    vspec = SimpleNamespace(seed=seed, lattice=0, unseen=episodes, outside_map=episodes, robustness=episodes // 6)
    suites = make_suites(vspec, World(120, 80, 20, 2))
    t = time.perf_counter()
    metrics, _ = run_chunk(suites, range(len(suites)), agent, params, seed)
    return {"name": name, "summary": summarise(metrics, by=("suite",)), "seconds": time.perf_counter() - t}


def _cell(s: dict) -> str:
    lo, hi = s["success_ci95"]
    return f"{s['success_rate']:.1%} ({lo:.1%}-{hi:.1%})"


def table(rows: list[dict]) -> str:
    head = "| lever (one change) | " + " | ".join(f"{s} (n)" for s in SUITES) + " |"
    out = [head, "|---|" + "---|" * len(SUITES)]
    for r in rows:
        cells = [f"{_cell(r['summary'][s])} ({r['summary'][s]['n']})" for s in SUITES]
        out.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).with_name("reactive_levers.md")))
    a = ap.parse_args(argv)
    if a.seed not in TUNING_SEEDS:
        raise SystemExit(f"reactive_levers: seed {a.seed} is not a tuning seed ({TUNING_SEEDS})")
    jobs = [(a.plan, a.seed, a.episodes, lever) for lever in LEVERS]
    with ProcessPoolExecutor(a.workers) as ex:
        rows = list(ex.map(_row, jobs))
    plan = load_plan(a.plan)
    text = (f"## Reactive rung, lever by lever (plan `{plan.plan_id[:8]}`, tuning seed {a.seed})\n\n"
            f"Each row changes one thing against the first; success with its 95% Wilson interval and the "
            f"episodes per suite. Printed by `bench/reactive_levers.py`.\n\n{table(rows)}\n")
    print(text)
    Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
