"""Issue 27's growth targets: the levers one at a time on tuning seeds, with a checkpoint curve, then held-out.

    .venv/bin/python bench/growth_targets.py PLAN_DIR --stage tuning --rules search_labelled --cap 100000
        [--label NAME] [--train-episodes 2000] [--train-suites unseen,outside_map] [--train-seed 0]
        [--eval-seed 1] [--eval-episodes 200] [--batch 50] [--checkpoint-every 200] [--parent-row]
        [--save-dir DIR] [--workers 2] [--json bench/growth_targets.json] [--out bench/growth_targets.md]
    .venv/bin/python bench/growth_targets.py PLAN_DIR --stage held-out --grown GROWN_PLAN_DIR --label NAME
        --eval-seed 1000 --eval-episodes 300 [--parent-row]
    .venv/bin/python bench/growth_targets.py --merge RUN.json ...    # other runs' rows into --json
    .venv/bin/python bench/growth_targets.py --report    # the Markdown from the JSON only

A tuning run grows the plan at PLAN_DIR by one rule (:func:`rplan.physics.training.grow`, the function
the ``grow`` stage calls; ``--cap`` overrides the rule's per-filter cap) over ``--train-episodes``
training episodes of ``--train-suites`` in turn (a suite named twice takes two turns: the mix lever;
:func:`rplan.physics.training.training_suite`), and evaluates, frozen (``to_plan``, then a fresh
policy on the reactive rung, as the stage publishes it), the snapshot of the growing policy after
every ``--checkpoint-every`` training episodes on one fixed evaluation set (``--eval-episodes`` of
the unseen and of the outside_map suite, ``--eval-seed``): the checkpoint curve, whose points are
all judged on the same episodes, unlike the training success per block (the blocks' draws differ).
A snapshot is the policy a batch starts from (it has learnt every episode before it), so
``--checkpoint-every`` must be a multiple of ``--batch`` and the run needs ``--workers`` >= 2.

``search_gated`` is success gating combined with rule (c): the decision states of an episode that
reached the goal join their filters (as ``success_gated``), and the states rule (c)'s search labels
join in every episode (:func:`gated_search_labeller`).

A held-out row evaluates a grown plan saved by a tuning run (``--save-dir``; growth is deterministic,
so it is the plan that run grew) on seeds from 1000, beside its parent on the same episodes. Every
rate with its 95% Wilson interval; rows are kept in ``--json`` (a rerun replaces its row). The
Markdown ends with the targets met and missed by the held-out rows (:data:`TARGETS`) and where each
evaluated plan's episodes failed (:func:`where_failed`).
"""

from __future__ import annotations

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

from bench.growth_levers import (  # noqa: E402
    SUITES,
    cell,
    eval_metrics,
    merge_rows,
    pct,
    evaluate,
    parent_rows,
    parser,
    pool,
    prepare,
    run_figures,
    write_rows,
)
from rplan.lattice.cspace import STATE_COLUMNS, features, pairwise_distance  # noqa: E402
from rplan.physics import training  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.plan.growth import (  # noqa: E402
    REPORT_SEEDS,
    TUNING_SEEDS,
    EpisodeDecisions,
    GrowthRule,
    growth_rule,
)
from rplan.plan.io import load_plan, save_plan  # noqa: E402
from rplan.plan.search_label import episode_labeller  # noqa: E402

#: The bench's own rule: success gating combined with rule (c).
GATED_SEARCH = GrowthRule("search_gated", "labelled", "success-gated decision states, and rule (c)'s searched "
                          "states in every episode", batched=True,
                          labeller="bench.growth_targets:gated_search_labeller")


def gated_search_labeller(policy, ep: EpisodeDecisions, rng: np.random.Generator) -> EpisodeDecisions | None:
    """Rule (c)'s labels of ``ep``, and, if ``ep`` reached the goal, its own decision states too."""
    found = episode_labeller(policy, ep, rng)
    if not ep.success:
        return found
    if found is None:
        return ep
    cat = lambda f: np.concatenate([np.asarray(getattr(ep, f)), np.asarray(getattr(found, f))])  # noqa: E731
    return EpisodeDecisions(ep.episode, True, cat("ticks"), cat("states"), cat("dbm_index"), cat("target_index"),
                            cat("distance"))


def rule_of(name: str, cap: int | None) -> GrowthRule:
    rule = GATED_SEARCH if name == GATED_SEARCH.name else growth_rule(name)
    return rule if cap is None else replace(rule, cap=cap)


class Snapshots:
    """A ``map_fn`` for :func:`training.grow` that hands ``on_snapshot(n, plan)`` the policy each batch
    starts from, as a plan, when the batch starts at a multiple of ``every`` episodes (the jobs carry
    that policy); the seconds spent there are kept apart from the training's."""

    def __init__(self, map_fn, parent, every: int, on_snapshot) -> None:
        self.map_fn, self.parent, self.every, self.on_snapshot = map_fn, parent, every, on_snapshot
        self.seen: set[int] = set()
        self.seconds = 0.0

    def __call__(self, fn, jobs):
        jobs = list(jobs)
        policy, start = jobs[0][0], int(jobs[0][2]["config_index"].iat[0])  # a job: (policy, rule, rows, ...)
        if start % self.every == 0 and start not in self.seen:
            self.seen.add(start)
            t0 = time.perf_counter()
            self.on_snapshot(start, policy.to_plan(self.parent, provenance={"growth": {"bench": "growth_targets"}}))
            self.seconds += time.perf_counter() - t0
        return self.map_fn(fn, jobs)


def grow_run(plan, a, ex, on_snapshot) -> tuple[dict, object]:
    """Grow ``plan`` by the run's rule, handing each snapshot to ``on_snapshot``; the row's training
    figures and the grown plan."""
    rule = rule_of(a.rules, a.cap)
    suites = [s for s in a.train_suites.split(",") if s]
    configs = training.training_suite(suites, a.train_episodes, a.train_seed)
    snaps = Snapshots(ex.map, plan, a.checkpoint_every, on_snapshot)
    t0 = time.perf_counter()
    res = training.grow(plan, rule, configs, PhysicsParams(), np.random.default_rng([a.train_seed, 4]),
                        batch=a.batch, block=a.block, workers=a.workers, map_fn=snaps)
    seconds = time.perf_counter() - t0 - snaps.seconds
    grown = res.policy.to_plan(plan, provenance={"growth": {"rule": rule.name, "bench": "growth_targets"}})
    row = {"rule": a.label or rule.name, "cap": rule.cap, "batch": a.batch, "train_suites": suites,
           **run_figures(plan, grown, res, a, seconds)}
    return row, grown


def tuning(plan, configs, base: dict, a, ex) -> list[dict]:
    """The run's rows: the parent (``--parent-row``) and the grown plan with its checkpoints. Each
    checkpoint is evaluated, saved (``--save-dir``) and written to ``--json`` as it comes (a row
    ``partial`` until the run ends), so a run stopped early keeps its curve."""
    rows = parent_rows(plan, configs, base, a, ex, detail(configs))
    label = a.label or rule_of(a.rules, a.cap).name
    partial = {**base, "rule": label, "train_episodes": a.train_episodes, "partial": True, "checkpoints": []}

    def checkpoint(n: int, snap) -> None:
        m = eval_metrics(snap, configs, a.eval_seed, ex)
        ev = evaluate(snap, configs, a.eval_seed, ex, m)
        partial["checkpoints"].append({"episodes": n, "filter_states": int(len(snap.prototypes)), "eval": ev,
                                       "plan_id": snap.plan_id})
        partial.update(eval=ev, filter_states=int(len(snap.prototypes)), where=where_failed(snap, configs, m))
        print(partial["checkpoints"][-1], flush=True)
        if a.save_dir:
            save_plan(snap, Path(a.save_dir) / f"{label}-{n}")
        Path(a.json).write_text(json.dumps(merge_rows(Path(a.json), rows + [partial]), indent=1) + "\n")

    row, grown = grow_run(plan, a, ex, checkpoint)
    print({k: v for k, v in row.items() if k != "curve"}, flush=True)
    checkpoint(a.train_episodes, grown)
    partial.pop("partial")
    return rows + [{**partial, **row}]


def where_failed(plan, configs: pd.DataFrame, m: pd.DataFrame) -> dict:
    """Where the episodes of ``m`` (the rows of ``configs`` in order) failed, per suite: successes and
    episodes per subset, failures by reason, and the start against ``plan``'s filter states: ``beyond``
    (successes, episodes) of the starts whose box is farther from the goal than in every filter state
    (d_bg above the plan's largest), and the median D from the start to its nearest filter state."""
    proto = plan.prototypes[list(STATE_COLUMNS)].to_numpy(float)
    c = configs.reset_index(drop=True)
    start = features(c[["robot_x", "robot_y"]].to_numpy(float), c["heading_deg"].to_numpy(float),
                     c[["box_x", "box_y"]].to_numpy(float), c[["goal_x", "goal_y"]].to_numpy(float))
    near = np.concatenate([pairwise_distance(start[i:i + 100], proto, plan.angle_weight).min(axis=1)
                           for i in range(0, len(start), 100)])
    beyond, ok = start[:, 4] > proto[:, 4].max(), m["success"].to_numpy(bool)
    out: dict = {"d_bg_max": float(proto[:, 4].max())}
    for suite in SUITES:
        s = (m["suite"] == suite).to_numpy()
        subsets = {str(k): [int((ok & s & sub).sum()), int((s & sub).sum())]
                   for k, sub in ((k, (m["subset"] == k).to_numpy()) for k in sorted(set(m["subset"][s])))}
        fails = m["failure"][s & ~ok].value_counts()
        out[suite] = {"subsets": subsets, "failures": {str(r): int(n) for r, n in fails.items()},
                      "beyond": [int((ok & s & beyond).sum()), int((s & beyond).sum())],
                      "start_D_median": {"failed": float(np.median(near[s & ~ok])) if (s & ~ok).any() else None,
                                         "reached": float(np.median(near[s & ok])) if (s & ok).any() else None}}
    return out


def detail(configs: pd.DataFrame):
    """:func:`parent_rows`'s ``detail``: the row's :func:`where_failed`."""
    return lambda p, m: {"where": where_failed(p, configs, m)}


def held_out(plan, configs, base: dict, a, ex, known: list[dict]) -> list[dict]:
    rows = parent_rows(plan, configs, base, a, ex, detail(configs))
    if not a.grown:
        return rows
    grown = load_plan(a.grown)
    if grown.provenance.get("parent_plan_id") != plan.plan_id:
        raise SystemExit(f"growth_targets: {a.grown} was not grown from {plan.plan_id[:12]}")
    grew = next((r for r in known if r.get("grown_plan_id") == grown.plan_id and r["stage"] == "tuning"), {})
    for r in (r for r in known if not grew and r["stage"] == "tuning"):
        at = [c["episodes"] for c in r.get("checkpoints", []) if c.get("plan_id") == grown.plan_id]
        grew = {**r, "train_episodes": at[0], "train_success": None, "episodes_per_min": None,
                "added": None} if at else grew  # a checkpoint: the run's figures are of its end
    grew = grew or _from_manifest(a.grown, grown)  # a plan `rplan grow` published: its manifest says how
    keep = ("cap", "batch", "train_suites", "train_episodes", "train_seed", "added", "filter_states",
            "train_success", "episodes_per_min", "grown_plan_id")
    row = {**base, **{k: grew[k] for k in keep if k in grew}, "rule": a.label,
           "filter_states": int(len(grown.prototypes)), "grown_plan_id": grown.plan_id}
    m = eval_metrics(grown, configs, a.eval_seed, ex)
    row.update(eval=evaluate(grown, configs, a.eval_seed, ex, m), where=where_failed(grown, configs, m))
    print(row, flush=True)
    return rows + [row]


def _from_manifest(plan_dir: str, grown) -> dict:
    """The training figures of a grown plan the ``grow`` stage published (its manifest and provenance)."""
    m = json.loads((Path(plan_dir) / "manifest.json").read_text())
    t, g = m.get("training", {}), grown.provenance.get("growth", {})
    g = g if isinstance(g, dict) else {}
    spec = g.get("key", {}).get("growth", {})
    return {"train_episodes": t.get("episodes"), "train_success": t["successes"] / t["episodes"] if t else None,
            "episodes_per_min": t.get("episodes_per_min"), "added": m.get("rows", {}).get("added_states"),
            "train_suites": spec.get("suites"),
            "cap": spec.get("cap"), "batch": spec.get("batch"), "train_seed": spec.get("seed")}


def _table(rows: list[dict]) -> list[str]:
    out = ["| parent | rule | training suites | eval seed | episodes / suite | train episodes | filter states | "
           "train | unseen | outside the map | training episodes/min |", "|---" * 11 + "|"]
    for r in rows:
        rule = r["rule"] + (f" (stopped at {r['checkpoints'][-1]['episodes']:,})" if r.get("partial") else "")
        out.append(f"| `{r['parent'][:8]}` ({r['parent_states']:,} states) | {rule} | "
                   f"{'+'.join(r.get('train_suites', [])) or '-'} | {r['eval_seed']} | {r['eval_episodes']} | "
                   f"{r.get('train_episodes', 0):,} | {r.get('filter_states', r['parent_states']):,} | "
                   f"{pct(r.get('train_success'))} | {cell(r['eval'].get('unseen'))} | "
                   f"{cell(r['eval'].get('outside_map'))} | {r.get('episodes_per_min') or '-'} |")
    return out + [""]


def _checkpoint_table(r: dict) -> list[str]:
    out = [f"#### `{r['parent'][:8]}` {r['rule']}: checkpoints (eval seed {r['eval_seed']}, "
           f"{r['eval_episodes']} episodes per suite, the same for every point)", "",
           "| training episodes | filter states | unseen | outside the map |", "|---|---|---|---|"]
    for c in r["checkpoints"]:
        out.append(f"| {c['episodes']:,} | {c['filter_states']:,} | {cell(c['eval'].get('unseen'))} | "
                   f"{cell(c['eval'].get('outside_map'))} |")
    c = r.get("curve")
    if not c:
        return out + ["", f"Stopped after the checkpoint at {r['checkpoints'][-1]['episodes']:,} of "
                          f"{r['train_episodes']:,} training episodes.", ""]
    pts = ", ".join(f"{100 * x:.0f}" for x in c["rate"])
    return out + ["", f"Training success per block of {c['episodes'][0]} (learning on, each block its own "
                      f"draw): {pts}.", ""]


def _where_lines(r: dict) -> list[str]:
    w = r["where"]
    out = [f"* `{r['parent'][:8]}` {r['rule']} ({r['stage']}, seed {r['eval_seed']}; largest box-goal distance "
           f"d_bg of its {r.get('filter_states', r['parent_states']):,} filter states {w['d_bg_max']:.1f} px):"]
    for suite in SUITES:
        s = w[suite]
        sub = ", ".join(f"{k} {ok}/{n}" for k, (ok, n) in s["subsets"].items())
        why = ", ".join(f"{k} {n}" for k, n in s["failures"].items()) or "none"
        med = s["start_D_median"]
        fmt = lambda x: "-" if x is None else f"{x:.1f}"  # noqa: E731
        out.append(f"  {suite}: {sub}; failures by reason: {why}; starts with d_bg beyond every filter state: "
                   f"{s['beyond'][1] - s['beyond'][0]} failed of {s['beyond'][1]}; median D from the start to the "
                   f"nearest filter state {fmt(med['failed'])} (failed) against {fmt(med['reached'])} (reached)")
    return out


#: The growth targets on held-out seeds: (which parent, suite, the least success; ``None``: no worse
#: than the frozen parent on the same episodes, within the grown plan's interval). A parent of at most
#: ``PAPER_SIZE`` filter states is the paper-size plan (the paper's 24 configurations hold 60), any
#: larger one the full plan.
TARGETS = (("paper-size", "unseen", 0.95), ("paper-size", "outside_map", 0.90),
           ("full", "outside_map", 0.95), ("full", "unseen", None))
PAPER_SIZE = 100


def _verdict(r: dict, suite: str, least: float | None, frozen: dict | None) -> tuple[str, str]:
    """(the target's text, met or missed by how much) of grown row ``r``."""
    e = r["eval"][suite]
    if least is not None:
        gap = 100 * (e["rate"] - least)
        return f">= {100 * least:.0f}%", f"met by {gap:.1f} points" if gap >= 0 else f"missed by {-gap:.1f} points"
    if frozen is None:
        return "no worse than frozen", "no frozen row"
    f = frozen["eval"][suite]["rate"]
    ok = e["ci95"][1] >= f
    return (f"no worse than frozen ({100 * f:.1f}%)",
            f"{'met' if ok else 'missed'}: {100 * (e['rate'] - f):+.1f} points, the interval "
            f"{'reaching' if ok else 'below'} the frozen figure")


def _targets(rows: list[dict]) -> list[str]:
    held = [r for r in rows if r["stage"] == "held-out"]
    out = ["| plan | suite | target | grown plan | training episodes | figure | verdict |", "|---" * 7 + "|"]
    for r in (r for r in held if r["rule"] != "frozen parent"):
        kind = "paper-size" if r["parent_states"] <= PAPER_SIZE else "full"
        frozen = next((f for f in held if f["rule"] == "frozen parent" and f["parent"] == r["parent"]
                       and f["eval_seed"] == r["eval_seed"]), None)
        for plan, suite, least in (t for t in TARGETS if t[0] == kind):
            want, verdict = _verdict(r, suite, least, frozen)
            out.append(f"| {plan} (`{r['parent'][:8]}`) | {suite} | {want} | `{r['grown_plan_id'][:8]}` "
                       f"({r['filter_states']:,} states) | {r.get('train_episodes', 0):,} | "
                       f"{cell(r['eval'][suite])} | {verdict} |")
    return out + [""]


def report(rows: list[dict]) -> str:
    out = ["## Growth targets: levers on tuning seeds, checkpoint curves, held-out confirmation", "",
           "Printed by `bench/growth_targets.py`. Each grown plan is run frozen as the `grow` stage publishes "
           "it (reactive rung), beside its parent on the same episodes. Success in percent with its 95% Wilson "
           "interval; `train` is the success over the training episodes themselves (learning on).", ""]
    for stage in ("tuning", "held-out"):
        part = [r for r in rows if r["stage"] == stage]
        if part:
            out += [f"### {stage} seeds", "", *_table(part)]
    if any(r["stage"] == "held-out" and r["rule"] != "frozen parent" for r in rows):
        out += ["### Targets", "", *_targets(rows)]
    where = [r for r in rows if r.get("where")]
    if where:
        out += ["### Where the episodes failed", "", *[x for r in where for x in _where_lines(r)], ""]
    curves = [r for r in rows if r.get("checkpoints")]
    if curves:
        out += ["### Checkpoint curves: the frozen snapshot after n training episodes, one fixed evaluation set",
                ""]
        for r in curves:
            out += _checkpoint_table(r)
    return "\n".join(out)


def _check(a, ap) -> None:
    seeds = TUNING_SEEDS if a.stage == "tuning" else REPORT_SEEDS
    if a.eval_seed not in seeds or a.train_seed not in TUNING_SEEDS:
        ap.error(f"--stage {a.stage}: --eval-seed must be in {seeds}, --train-seed a tuning seed")
    if a.stage == "held-out" and not ((a.grown and a.label) or a.parent_row):
        ap.error("--stage held-out needs --grown and --label, or --parent-row")
    if a.stage == "tuning" and (a.checkpoint_every % a.batch or a.workers < 2 or "," in a.rules):
        ap.error("--stage tuning: one rule, --checkpoint-every a multiple of --batch, --workers >= 2")


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "growth_targets", "search_labelled", 200, 50, 200)
    ap.add_argument("--train-suites", default="unseen,outside_map")
    ap.add_argument("--checkpoint-every", type=int, default=200)
    ap.add_argument("--grown", default=None, help="held-out: the grown plan's directory (from --save-dir)")
    ap.add_argument("--save-dir", default=None, help="tuning: save the grown plan here, under its label")
    ap.add_argument("--merge", nargs="+", default=None, help="add the rows of these JSON files (other runs' "
                    "--json) to --json, then the Markdown")
    a = ap.parse_args(argv)
    rows: list[dict] = [r for f in a.merge or [] for r in json.loads(Path(f).read_text())]
    if not a.report and not a.merge:
        _check(a, ap)
        plan, configs, base = prepare(a)
        known = json.loads(Path(a.json).read_text()) if Path(a.json).is_file() else []
        with pool(a.workers) as ex:
            rows = tuning(plan, configs, base, a, ex) if a.stage == "tuning" else held_out(plan, configs, base, a,
                                                                                           ex, known)
    return write_rows(a, rows, report)

if __name__ == "__main__":
    raise SystemExit(main())
