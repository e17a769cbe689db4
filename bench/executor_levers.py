"""The executor's corrections lever by lever (tuning seeds), then the behaviour-faithful rung on held-out seeds.

    nice -n 10 .venv/bin/python bench/executor_levers.py PLAN_DIR [--tuning-seed 100] [--tuning-episodes 300] \
        [--seed 1000] [--episodes 1000] [--outside 300] [--robustness 50] [--workers 2]

Part 1 (tuning seed ``--tuning-seed``, :data:`bench.tuning.TUNING_SEEDS`; ``--tuning-episodes``
unseen starts): the ``reactive`` rung with the plan's own execution parameters and one correction of
:class:`rplan.physics.controller.Executor` switched off per row (an ``ExecutionParams`` override), all of
them off (the ``behaviour_faithful`` rung), and that rung with one correction back. Part 2 (held-out
seed ``--seed``): ``reactive``, ``behaviour_faithful`` and ``raw_completion`` on the same episodes
(``--episodes`` unseen, ``--outside`` outside-map, ``--robustness`` per robustness subset). Every row:
success with its 95% Wilson interval, and where its motion went (:mod:`rplan.physics.motion`).
Writes Markdown to stdout and ``bench/executor_levers.md``, the summaries to ``bench/executor_levers.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pandas as pd

from pipeline.validation_steps import make_suites
from rplan.lattice.world import World
from rplan.physics.ablation import Variant
from rplan.physics.metrics import summarise
from rplan.physics.motion import CORRECTION_KINDS, MOTION_KINDS, PRIMITIVE_KINDS
from rplan.physics.params import PhysicsParams
from tuning import TUNING_SEEDS  # bench/tuning.py, beside this script
from rplan.physics.runs import run_chunk
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.io import load_plan
from rplan.plan.plan_params import PolicyParams

OUT = Path(__file__).with_name("executor_levers.md")
PAPER_WORLD = World(120, 80, 20, 2)
CHUNK = 100
#: (row, rung, execution overrides after the rung's)
LEVERS = (
    ("reactive (every correction on)", "reactive", {}),
    ("no heading correction inside a forward", "reactive", {"heading_correction": False}),
    ("no reverse drive", "reactive", {"reverse_drive": False}),
    ("no get-behind manoeuvre", "reactive", {"get_behind": False}),
    ("no detour", "reactive", {"detour": False}),
    ("no back-off after a push", "reactive", {"push_backoff": "none"}),
    ("the target only ends a behaviour (all off: behaviour_faithful)", "behaviour_faithful", {}),
    ("behaviour_faithful + heading correction", "behaviour_faithful", {"heading_correction": True}),
    ("behaviour_faithful + get-behind", "behaviour_faithful", {"get_behind": True}),
    ("behaviour_faithful + heading correction + get-behind", "behaviour_faithful",
     {"heading_correction": True, "get_behind": True}),
)
HELD_OUT = (("reactive", "reactive", {}), ("behaviour_faithful", "behaviour_faithful", {}),
            ("raw_completion", "raw_completion", {}))
_CACHE: dict = {}


def suites_frame(seed: int, unseen: int, outside: int, robustness: int) -> pd.DataFrame:
    vspec = SimpleNamespace(seed=seed, lattice=0, unseen=unseen, outside_map=outside, robustness=robustness)
    return make_suites(vspec, PAPER_WORLD)


def _chunk(job) -> pd.DataFrame:
    """One chunk of one row's episodes (``job``: plan dir, row, suite sizes, seed, positions)."""
    plan_dir, (name, rung_name, ov), sizes, seed, positions = job
    if plan_dir not in _CACHE:
        plan = load_plan(plan_dir)
        _CACHE.clear()
        _CACHE[plan_dir] = (plan, FilterPolicy(PolicyParams()).fit(plan))
    plan, policy = _CACHE[plan_dir]
    agent, params = Variant(name, "rung", plan_dir, rung_name).make(PhysicsParams(), plan=policy)
    params = replace(params, executor=replace(params.executor, **ov))  # the row's, after the rung's
    m, _ = run_chunk(suites_frame(seed, *sizes), positions, agent, params, seed)
    m.insert(0, "row", name)
    return m


def run_rows(plan_dir: str, rows, sizes: tuple[int, int, int], seed: int, workers: int) -> pd.DataFrame:
    """Every row of ``rows`` on the same episodes, in chunks over a process pool."""
    n = len(suites_frame(seed, *sizes))
    jobs = [(plan_dir, row, sizes, seed, range(i, min(n, i + CHUNK))) for row in rows for i in range(0, n, CHUNK)]
    with ProcessPoolExecutor(workers) as ex:
        parts = list(ex.map(_chunk, jobs))
    return pd.concat(parts, ignore_index=True)


def pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def success_cell(s: dict) -> str:
    lo, hi = s["success_ci95"]
    return f"{100 * s['success_rate']:.1f}% ({100 * lo:.1f}-{100 * hi:.1f})"


def _motion_cells(s: dict) -> list[str]:
    mo = s["motion"]
    corr = sum(mo["tick_shares"][k] or 0.0 for k in CORRECTION_KINDS)
    return [pct(corr), *(pct(mo["tick_shares"][k]) for k in CORRECTION_KINDS),
            *(pct(mo["forwards_with"][k]) for k in ("heading", "reverse", "get_behind"))]


MOTION_HEAD = ["ticks on corrections", *(f"ticks {k}" for k in CORRECTION_KINDS),
               "forwards with heading", "forwards with reverse", "forwards with get-behind"]


def md_table(head: list[str], body: list[list[str]]) -> str:
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head),
                      *("| " + " | ".join(r) + " |" for r in body)])


def lever_table(summ: dict, rows) -> str:
    body = [[name, str(summ[name]["n"]), success_cell(summ[name]), *_motion_cells(summ[name])] for name, _, _ in rows]
    return md_table(["lever", "n", "success (95% CI)", *MOTION_HEAD], body)


def held_out_table(summ: dict, rows, suites: list[str]) -> str:
    body = [[name, *(f"{success_cell(summ[f'{name}/{s}'])} ({summ[f'{name}/{s}']['n']})" for s in suites)]
            for name, _, _ in rows]
    return md_table(["rung", *(f"{s} (n)" for s in suites)], body)


def motion_table(summ: dict, rows, suites: list[str]) -> str:
    """Share of ticks and of the robot's path per motion kind, per rung and suite."""
    body = []
    for name, _, _ in rows:
        for s in suites:
            mo = summ[f"{name}/{s}"]["motion"]
            body.append([name, s, *(f"{pct(mo['tick_shares'][k])} / {pct(mo['dist_shares'][k])}"
                                    for k in MOTION_KINDS)])
    return md_table(["rung", "suite", *MOTION_KINDS], body)


def report(plan_id: str, a, lev: dict, held: dict, suites: list[str]) -> str:
    prim = ", ".join(PRIMITIVE_KINDS)
    return "\n".join([
        f"## Executor levers (plan `{plan_id[:8]}`, tuning seed {a.tuning_seed}, unseen starts)", "",
        "The reactive rung with one executor correction off per row, then all off (the `behaviour_faithful` "
        "rung) and that rung with corrections back. Success with its 95% Wilson interval; the share of all "
        "ticks each correction took; the share of forward behaviours that contained one. Printed by "
        "`bench/executor_levers.py`.", "", lever_table(lev, LEVERS), "",
        f"## Behaviour-faithful rung on held-out seeds (plan `{plan_id[:8]}`, seed {a.seed})", "",
        "The same episodes and per-episode seeds for every row; success (95% Wilson interval) (episodes).", "",
        held_out_table(held, HELD_OUT, suites), "",
        f"## Where the motion went, per rung and suite (plan `{plan_id[:8]}`, seed {a.seed})", "",
        f"Share of all ticks / share of the robot's path per motion kind: the named primitives ({prim}), the "
        "executor's corrections, and idle (decision ticks, standing still).", "",
        motion_table(held, HELD_OUT, suites), ""])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan")
    ap.add_argument("--tuning-seed", type=int, default=100)
    ap.add_argument("--tuning-episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--outside", type=int, default=300)
    ap.add_argument("--robustness", type=int, default=50, help="episodes per robustness subset")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args(argv)
    if a.tuning_seed not in TUNING_SEEDS:
        raise SystemExit(f"executor_levers: --tuning-seed {a.tuning_seed} is not a tuning seed ({TUNING_SEEDS})")
    if a.seed < TUNING_SEEDS.stop:  # reported figures: seeds 1000 and above
        raise SystemExit(f"executor_levers: --seed {a.seed} is a tuning seed; report on held-out seeds (>= 1000)")
    if not Path(a.plan, "plan.json").is_file():
        raise SystemExit(f"executor_levers: {a.plan} is not a plan directory (no plan.json)")
    t = time.perf_counter()
    lev_m = run_rows(a.plan, LEVERS, (a.tuning_episodes, 0, 0), a.tuning_seed, a.workers)
    held_m = run_rows(a.plan, HELD_OUT, (a.episodes, a.outside, a.robustness), a.seed, a.workers)
    lev, held = summarise(lev_m, by=("row",)), summarise(held_m, by=("row", "suite"))
    suites = list(dict.fromkeys(held_m.suite))
    text = report(load_plan(a.plan).plan_id, a, lev, held, suites)
    print(text)
    Path(a.out).write_text(text)
    Path(a.out).with_suffix(".json").write_text(json.dumps(
        {"plan": a.plan, "tuning_seed": a.tuning_seed, "seed": a.seed, "levers": lev, "held_out": held,
         "seconds": time.perf_counter() - t}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
