"""Issue 27: the levers ``bench/outside_failures.py``'s classification points at, each alone, for the full plan outside the map.

    .venv/bin/python bench/outside_levers.py PARENT_DIR --lever baseline --grown GROWN_DIR [--eval-seed 1]
        [--eval-episodes 200] [--workers 2] [--json bench/outside_levers.json] [--out bench/outside_levers.md]
    .venv/bin/python bench/outside_levers.py PARENT_DIR --lever reversal_guard --grown GROWN_DIR ...
    .venv/bin/python bench/outside_levers.py PARENT_DIR --lever failure_searched [--train-episodes 200] ...
    .venv/bin/python bench/outside_levers.py --report

Every row is run frozen on the reactive rung (as ``bench/growth_targets.py`` evaluates a grown plan)
on ``--eval-episodes`` unseen and outside_map starts of ``--eval-seed`` (``make_suites``: the episodes
of growth_targets' rows of that seed and size). The levers (:data:`LEVERS`):

* ``baseline`` -- ``GROWN_DIR`` (the plan ``rplan grow --spec paper`` grew from ``PARENT_DIR``) as it is;
* ``reversal_guard`` -- ``GROWN_DIR`` with the executor's reversal guard on (``no_reversal = "forward"``:
  a turn that would undo the previous turn runs a forward instead; the reactive rung has it off). The
  classification finds robots turning left and right in place far from the box;
* ``redecide`` -- ``GROWN_DIR`` with the plan consulted again every 10 control ticks while a forward
  runs (``redecide_ticks = 10``; the reactive rung decides only when a behaviour has completed). The
  classification finds single forwards driving a couple of hundred px to a target laid far from the
  robot (the nearest filter state far away);
* ``frozen_parent``, ``frozen_parent_reversal_guard`` -- ``PARENT_DIR`` not grown, without and with the
  guard (what the executor change does to the full plan itself);
* ``spec_regrown`` -- a control: ``PARENT_DIR`` grown again by this script with rule (c) and the spec's
  ``[growth]`` table, as ``failure_searched`` is (the same filter states as ``GROWN_DIR`` if the two
  growth paths agree);
* ``failure_searched`` -- ``PARENT_DIR`` grown again with the ``paper`` spec's ``[growth]`` table
  (rule (c), no cap, outside_map twice in three, 200 episodes, batch 50, seed 0), but in a training
  episode that failed *every* decision state is answered by search, not only those beyond the covering
  radius (:func:`failure_searches`, :func:`failure_labeller`): the classification's ``choice``
  failures decide near filter states that answer another behaviour than the search.

Tuning seeds only for choosing (``--eval-seed`` < 1000); a held-out row (seed >= 1000) is the one
confirmation of a lever that beat the baseline. Success with its 95% Wilson interval; rows kept in
``--json`` (a rerun replaces its row).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(HERE.parent))

from bench.growth_levers import CHUNK, cell, eval_suites, evaluate, pct, pool  # noqa: E402
from bench.outside_failures import GUARD, rung_params, search_state  # noqa: E402
from rplan.lattice.world import World  # noqa: E402
from rplan.physics import training  # noqa: E402
from rplan.physics.ablation import fit_policy  # noqa: E402
from rplan.physics.agents import PlanAgent  # noqa: E402
from rplan.physics.metrics import wilson_interval  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.physics.runs import run_chunk  # noqa: E402
from rplan.plan.growth import NO_CAP, REPORT_SEEDS, EpisodeDecisions, growth_rule  # noqa: E402
from rplan.plan.io import load_plan, save_plan  # noqa: E402
from rplan.plan.search_label import SearchLabelParams, episode_labeller, episode_searches, label_by_search  # noqa: E402

#: The ``paper`` spec's ``[growth]`` table (pipeline/specs/paper.toml), which ``failure_searched`` reruns.
SPEC_SUITES = ("outside_map", "outside_map", "unseen")
SPEC_EPISODES, SPEC_BATCH, SPEC_SEED, SPEC_BLOCK = 200, 50, 0, 100
#: Issue 27's target for the full plan grown, outside the map (``bench/growth_targets.py``'s TARGETS).
TARGET = 0.95
#: lever -> (what it changes, the reactive rung's execution overrides, the plan it runs: ``grown``
#: (``--grown``), ``parent`` (``PLAN_DIR`` frozen), or the name of the rule it grows ``PLAN_DIR`` by).
LEVERS = {"baseline": ("the grown plan as `rplan grow --spec paper` publishes it", {}, "grown"),
          "reversal_guard": ("executor: the reversal guard on (no_reversal = forward)", GUARD,
                             "grown"),
          "redecide": ("executor: the plan consulted again every 10 control ticks of a forward (redecide_ticks = 10)",
                       {"redecide_ticks": 10}, "grown"),
          "failure_searched": ("growth: every decision of a failed training episode searched", {}, "failures"),
          "spec_regrown": ("control: the spec's growth rerun by this script (rule (c) as `rplan grow`)", {}, "spec"),
          "frozen_parent": ("the full plan, not grown", {}, "parent"),
          "frozen_parent_reversal_guard": ("the full plan, not grown, with the reversal guard on",
                                           GUARD, "parent")}
#: Rule (c) with the failure-directed labeller (module docstring).
FAILURE_SEARCHED = replace(growth_rule("search_labelled").with_cap(NO_CAP), name="search_labelled_failures",
                           labeller="bench.outside_levers:failure_labeller",
                           preparer="bench.outside_levers:failure_searches")


def failure_searches(policy, ep: EpisodeDecisions) -> dict:
    """Rule (c)'s preparer, and in a failed episode the search of every decision state (in its worker)."""
    if ep.success:
        return episode_searches(policy, ep)
    return {s.tobytes(): search_state(s, float(policy.angle_weight_))
            for s in np.asarray(ep.states, dtype=float)}


def failure_labeller(policy, ep: EpisodeDecisions, rng: np.random.Generator) -> EpisodeDecisions | None:
    """Rule (c)'s labels; in a failed episode those of every decision state (covering radius -1)."""
    if ep.success:
        return episode_labeller(policy, ep, rng)
    labels = label_by_search(policy, ep.states, SearchLabelParams(), -1.0, ep.prepared)
    if not len(labels):
        return None
    return EpisodeDecisions(ep.episode, ep.success, np.asarray(ep.ticks)[labels.source], labels.states,
                            labels.dbm_index, labels.target_index, np.asarray(ep.distance)[labels.source])


def eval_chunk(job: tuple) -> pd.DataFrame:
    """The reactive rung with ``overrides`` of ``plan`` (frozen) on the episodes at ``positions``."""
    plan, configs, positions, seed, overrides = job
    policy = fit_policy(plan)
    return run_chunk(configs, positions, PlanAgent(policy), rung_params(policy, overrides), seed)[0]


def eval_rows(plan, configs: pd.DataFrame, seed: int, ex, overrides: dict) -> dict:
    jobs = [(plan, configs, list(range(i, min(i + CHUNK, len(configs)))), seed, overrides)
            for i in range(0, len(configs), CHUNK)]
    m = pd.concat(list(ex.map(eval_chunk, jobs)), ignore_index=True)
    out = evaluate(plan, configs, seed, ex, m)
    for suite in out:  # decisions the executor's rewriting rules changed (the reversal guard's and the other's)
        s = m[m.suite == suite]
        out[suite]["rewritten"] = [int(s.prov_reversal_guard.sum() + s.prov_blocked_alternative.sum()),
                                   int(s.decisions.sum())]
    return out


def grow_lever(parent, a, ex) -> tuple[object, dict]:
    """``PLAN_DIR`` grown by the lever's rule with the spec's ``[growth]`` table; the plan and its training figures."""
    rule = FAILURE_SEARCHED if LEVERS[a.lever][2] == "failures" else growth_rule("search_labelled").with_cap(NO_CAP)
    configs = training.training_suite(list(SPEC_SUITES), a.train_episodes, SPEC_SEED)
    t0 = time.perf_counter()
    res = training.grow(parent, rule, configs, PhysicsParams(), np.random.default_rng([SPEC_SEED, 4]),
                        batch=SPEC_BATCH, block=SPEC_BLOCK, workers=a.workers, map_fn=ex.map)
    seconds = time.perf_counter() - t0
    grown = res.policy.to_plan(parent, provenance={"growth": {"rule": rule.name,
                                                              "bench": "outside_levers"}})
    if a.save_dir:
        save_plan(grown, Path(a.save_dir) / f"{a.lever}-{a.train_episodes}")
    return grown, {"train_episodes": a.train_episodes, "train_success": float(res.episodes.success.mean()),
                   "episodes_per_min": round(60 * a.train_episodes / seconds, 1)}


def run(a) -> dict:
    what, overrides, source = LEVERS[a.lever]
    parent = load_plan(a.plan)
    configs = eval_suites(a.eval_seed, a.eval_episodes, World(120, 80, 20, 2))
    with pool(a.workers) as ex:
        if source == "parent":
            plan, train = parent, {"train_episodes": 0}
        elif source == "grown":
            plan, train = load_plan(a.grown), {"train_episodes": SPEC_EPISODES}
        elif a.grown_from:
            plan, train = load_plan(a.grown_from), {}
        else:
            plan, train = grow_lever(parent, a, ex)
        if source != "parent" and plan.provenance.get("parent_plan_id") != parent.plan_id:
            raise SystemExit(f"outside_levers: the plan was not grown from {parent.plan_id[:12]}")
        ev = eval_rows(plan, configs, a.eval_seed, ex, overrides)
    row = {"lever": a.lever, "what": what, "parent": parent.plan_id, "plan": plan.plan_id,
           "filter_states": int(len(plan.prototypes)), "stage": "held-out" if a.eval_seed in REPORT_SEEDS else "tuning",
           "eval_seed": a.eval_seed, "eval_episodes": a.eval_episodes, "eval": ev, **train}
    print(row, flush=True)
    return row


def report(rows: list[dict]) -> str:
    out = ["## Levers for the full plan outside the map, each alone", "",
           "Printed by `bench/outside_levers.py`: each lever alone against the grown full plan "
           "(`rplan grow --spec paper`), frozen on the reactive rung, on the same episodes per seed. Success in "
           "percent with its 95% Wilson interval.", ""]
    order = {name: i for i, name in enumerate(LEVERS)}
    parents = list(dict.fromkeys(r["parent"] for r in rows))
    rows = sorted(rows, key=lambda r: (parents.index(r["parent"]), order.get(r["lever"], len(order)), r["eval_seed"]))
    by_stage = {stage: [r for r in rows if r["stage"] == stage] for stage in ("tuning", "held-out")}
    out += [x for stage, part in by_stage.items() if part for x in (f"### {stage} seeds", "", *lever_table(part))]
    out += pooled([r for r in rows if r["stage"] == "tuning"]) + verdicts([r for r in rows if r["stage"] == "held-out"])
    return "\n".join(out)


def lever_table(rows: list[dict]) -> list[str]:
    out = ["| parent | lever | what it changes | plan | filter states | eval seed | episodes / suite | train | unseen | "
           "outside the map | decisions rewritten (unseen; outside) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    out += [f"| `{r['parent'][:8]}` | {r['lever']} | {r['what']} | `{r['plan'][:8]}` | {r['filter_states']:,} | {r['eval_seed']} | "
            f"{r['eval_episodes']} | {pct(r.get('train_success'))} | {cell(r['eval']['unseen'])} | "
            f"{cell(r['eval']['outside_map'])} | {rewritten(r['eval'])} |" for r in rows]
    return out + [""]


def rewritten(ev: dict) -> str:
    """The share of decisions the executor's rewriting rules changed, per suite (``-``: not counted)."""
    parts = [ev[s].get("rewritten") for s in ("unseen", "outside_map")]
    if any(p is None for p in parts):
        return "-"
    return "; ".join(f"{k:,} of {n:,} ({100 * k / max(n, 1):.1f}%)" for k, n in parts)


def pooled(rows: list[dict]) -> list[str]:
    """Each lever's successes summed over the tuning seeds it ran on (same episodes per seed for every lever)."""
    out = ["### tuning seeds pooled", "", "| parent | lever | eval seeds | episodes / suite | unseen | outside the map |",
           "|---|---|---|---|---|---|"]
    for parent, lever in dict.fromkeys((r["parent"], r["lever"]) for r in rows):
        part = [r for r in rows if (r["parent"], r["lever"]) == (parent, lever)]
        cells = []
        for suite in ("unseen", "outside_map"):
            k, n = sum(r["eval"][suite]["k"] for r in part), sum(r["eval"][suite]["n"] for r in part)
            cells.append(cell({"k": k, "n": n, "rate": k / n, "ci95": list(wilson_interval(k, n))}))
        out.append(f"| `{parent[:8]}` | {lever} | {', '.join(str(r['eval_seed']) for r in part)} | "
                   f"{'+'.join(str(r['eval_episodes']) for r in part)} | {cells[0]} | {cells[1]} |")
    return out + [""] if len(rows) else []


def verdicts(rows: list[dict]) -> list[str]:
    """The issue's target (the full plan grown, outside the map, >= 95%) against each held-out row."""
    if not rows:
        return []
    out = ["### Target on held-out seeds: the full plan grown, outside the map, >= 95%", "",
           "| lever | eval seed | outside the map | verdict |", "|---|---|---|---|"]
    for r in rows:
        e = r["eval"]["outside_map"]
        gap = 100 * (e["rate"] - TARGET)
        out.append(f"| {r['lever']} | {r['eval_seed']} | {cell(e)} | "
                   f"{'met' if gap >= 0 else 'missed'} by {abs(gap):.1f} points |")
    return out + [""]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan", nargs="?", help="the parent plan (the full plan)")
    ap.add_argument("--lever", choices=tuple(LEVERS), default="baseline")
    ap.add_argument("--grown", default=None, help="the plan `rplan grow --spec paper` grew from PLAN")
    ap.add_argument("--grown-from", default=None, help="a growth lever's plan saved by an earlier run (--save-dir)")
    ap.add_argument("--save-dir", default=None)
    ap.add_argument("--train-episodes", type=int, default=SPEC_EPISODES)
    ap.add_argument("--eval-seed", type=int, default=1)
    ap.add_argument("--eval-episodes", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=str(HERE / "outside_levers.json"))
    ap.add_argument("--out", default=str(HERE / "outside_levers.md"))
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args(argv)
    path = Path(a.json)
    rows = json.loads(path.read_text()) if path.is_file() else []
    if not a.report:
        if LEVERS[a.lever][2] == "grown" and not a.grown:
            ap.error(f"--lever {a.lever} needs --grown")
        row = run(a)
        key = lambda r: (r["parent"], r["lever"], r["eval_seed"], r["eval_episodes"])  # noqa: E731
        rows = [r for r in rows if key(r) != key(row)] + [row]
        path.write_text(json.dumps(rows, indent=1) + "\n")
    text = report(rows)
    Path(a.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
