"""The behaviour-faithful rung, lever by lever (tuning seeds), then the chosen combination once on held-out seeds.

    nice -n 10 .venv/bin/python bench/faithful_levers.py PLAN_DIR [--tuning-seed 100] [--tuning-episodes 200] \
        [--seed 1000] [--episodes 500] [--outside 150] [--workers 2] [--skip-held-out]

Part 1 (tuning seed ``--tuning-seed``, ``--tuning-episodes`` unseen starts): the ``behaviour_faithful`` rung
(every executor correction off) with one lever that keeps it faithful per row, the plan deciding more
(``redecide_ticks``: the plan consulted again every N control ticks while a behaviour runs) or the winning
filter state saying more precisely when a forward ends (``forward_end = "bearing"``), then their
combination; a row with the reversal guard (a rule rewriting the plan's choice, so not plan-made) is kept
for reference. Part 2 (held-out seed ``--seed``, the same episodes for every row): the rung the tuning rows chose
(:data:`CHOSEN`), beside ``reactive``, ``behaviour_faithful`` and ``raw_completion`` as
``bench/executor_levers.py`` measured them on these episodes (read from its JSON record). Every row: success with its
95% Wilson interval, the decisions per episode and the share of plan-made decisions, and where the motion
went (:mod:`rplan.physics.motion`). Writes Markdown to stdout and ``bench/faithful_levers.md``, the
summaries to ``bench/faithful_levers.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from executor_levers import pct, success_cell, md_table, held_out_table, motion_table, run_rows  # bench/, beside this
from rplan.physics.metrics import summarise
from rplan.physics.motion import CORRECTION_KINDS
from rplan.plan.io import load_plan
from tuning import TUNING_SEEDS  # bench/tuning.py, beside this script

OUT = Path(__file__).with_name("faithful_levers.md")
BF = "behaviour_faithful"
#: (row, rung, execution overrides after the rung's)
#: The combination: the levers that did not lose alone on tuning seeds ((1) at 5 ticks, (3)).
COMBINED = {"redecide_ticks": 5, "forward_end": "bearing"}
#: The rung the tuning rows chose: (1) alone at 5 ticks (the combination lost to it).
CHOSEN = "behaviour_faithful_redecide"
LEVERS = (
    ("behaviour_faithful (no lever)", BF, {}),
    ("(1) re-decide every 5 ticks, during any behaviour", BF, {"redecide_ticks": 5, "redecide_in": "any"}),
    ("(1) re-decide every 2 ticks during a forward", BF, {"redecide_ticks": 2}),
    ("(1) re-decide every 5 ticks during a forward", BF, {"redecide_ticks": 5}),
    ("(1) re-decide every 10 ticks during a forward", BF, {"redecide_ticks": 10}),
    ("(1) every 5 ticks, a turn begun while still rolling (it curves: not faithful; reference)", BF,
     {"redecide_ticks": 5, "redecide_brake": False}),
    ("(2) a turn ends at the box's recorded bearing", BF, {"turn_end": "bearing"}),
    ("(3) a forward ends at the box's recorded bearing", BF, {"forward_end": "bearing"}),
    ("(3') a forward ends at the box's recorded distance", BF, {"forward_end": "distance"}),
    ("(1) every 5 ticks + (3): combined", BF, COMBINED),
    ("reversal guard (a rule, not plan-made; reference)", BF, {"no_reversal": "forward"}),
)
HELD_OUT = (("reactive", "reactive", {}), (BF, BF, {}), (CHOSEN, CHOSEN, {}),
            ("raw_completion", "raw_completion", {}))


def lever_table(summ: dict, rows) -> str:
    body = []
    for name, _, _ in rows:
        s = summ[name]
        corr = sum(s["motion"]["tick_shares"][k] or 0.0 for k in CORRECTION_KINDS)
        body.append([name, str(s["n"]), success_cell(s), str(s["decisions_per_episode_median"]),
                     pct(s["plan_decision_share"]), pct(corr), str(s["failures"] or "-")])
    return md_table(["lever", "n", "success (95% CI)", "decisions / episode (median)", "plan-made decisions",
                   "ticks on corrections", "failures"], body)


def _executor_levers_rows(a, plan_id: str) -> dict:
    """The held-out rows of ``reactive``, ``behaviour_faithful`` and ``raw_completion`` as
    ``bench/executor_levers.py`` measured them: the same episodes and per-episode seeds (suite draws and
    ``config_index`` depend only on the seed and the suite sizes, checked here), and code that runs those rungs
    unchanged (the new levers default off)."""
    path = Path(__file__).with_name("executor_levers.json")
    ex = json.loads(path.read_text())
    held = ex["held_out"]
    sizes = {s: held[f"{BF}/{s}"]["n"] for s in ("unseen", "outside_map")}
    if ex["seed"] != a.seed or sizes != {"unseen": a.episodes, "outside_map": a.outside} or plan_id[:8] not in ex["plan"]:
        raise SystemExit(f"faithful_levers: {path.name} holds seed {ex['seed']}, {sizes}, plan {ex['plan']}: "
                         f"not the episodes asked for (seed {a.seed}, {a.episodes} unseen, {a.outside} outside_map)")
    return {k: v for k, v in held.items() if k.split("/")[0] in {r[0] for r in HELD_OUT} and
            k.split("/")[1] in sizes}


def report(rec: dict) -> str:
    out = []
    if "tuning" in rec:
        t = rec["tuning"]
        out += [f"## Behaviour-faithful levers (plan `{t['plan_id'][:8]}`, tuning seed {t['seed']}, unseen starts)", "",
                "The `behaviour_faithful` rung with one lever per row (every executor correction stays off), then the "
                "combination; success with its 95% Wilson interval. Printed by `bench/faithful_levers.py`.", "",
                lever_table(t["summaries"], LEVERS), ""]
    if "held_out" in rec:
        h = rec["held_out"]
        out += [f"## Behaviour-faithful levers on held-out seeds (plan `{h['plan_id'][:8]}`, seed {h['seed']})", "",
                "The same episodes and per-episode seeds for every row; success (95% Wilson interval) (episodes).", "",
                held_out_table(h["summaries"], HELD_OUT, h["suites"]), "",
                f"Where the motion went (share of ticks / share of the robot's path), seed {h['seed']}:", "",
                motion_table(h["summaries"], HELD_OUT, h["suites"]), ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan")
    ap.add_argument("--part", choices=("tuning", "held_out"), required=True,
                    help="tuning: the lever rows; held_out: the confirmation (kept beside the other part's record)")
    ap.add_argument("--tuning-seed", type=int, default=100)
    ap.add_argument("--tuning-episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--outside", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default="", help="tuning: re-run only the rows whose name contains this, keep the rest")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args(argv)
    if a.tuning_seed not in TUNING_SEEDS:
        raise SystemExit(f"faithful_levers: --tuning-seed {a.tuning_seed} is not a tuning seed ({TUNING_SEEDS})")
    if a.seed < TUNING_SEEDS.stop:
        raise SystemExit(f"faithful_levers: --seed {a.seed} is a tuning seed; report on held-out seeds (>= 1000)")
    if not Path(a.plan, "plan.json").is_file():
        raise SystemExit(f"faithful_levers: {a.plan} is not a plan directory (no plan.json)")
    jpath = Path(a.out).with_suffix(".json")
    rec = json.loads(jpath.read_text()) if jpath.is_file() else {}
    t = time.perf_counter()
    plan_id = load_plan(a.plan).plan_id
    if a.part == "tuning":
        rows = tuple(r for r in LEVERS if a.only in r[0])
        m = run_rows(a.plan, rows, (a.tuning_episodes, 0, 0), a.tuning_seed, a.workers)
        kept = rec.get("tuning", {}).get("summaries", {}) if a.only else {}
        rec["tuning"] = {"plan": a.plan, "plan_id": plan_id, "seed": a.tuning_seed,
                         "summaries": {**kept, **summarise(m, by=("row",))}}
    else:
        m = run_rows(a.plan, HELD_OUT[2:3], (a.episodes, a.outside, 0), a.seed, a.workers)
        summ = summarise(m, by=("row", "suite"))
        rec["held_out"] = {"plan": a.plan, "plan_id": plan_id, "seed": a.seed, "suites": list(dict.fromkeys(m.suite)),
                           "summaries": {**_executor_levers_rows(a, plan_id), **summ}}
    rec[a.part]["seconds"] = time.perf_counter() - t
    text = report(rec)
    print(text)
    Path(a.out).write_text(text)
    jpath.write_text(json.dumps(rec, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
