"""Growth rules lever by lever: each rule alone on tuning seeds, then the chosen one confirmed on held-out seeds.

    .venv/bin/python bench/growth_levers.py PLAN_DIR --stage tuning [--rules literal,success_gated,...]
        [--train-episodes 2000] [--train-seed 0] [--eval-seed 1] [--eval-episodes 300] [--batch 64]
        [--novelty D] [--cap N] [--label NAME] [--workers 2] [--json bench/growth_levers.json] [--out bench/growth_levers.md]
    .venv/bin/python bench/growth_levers.py PLAN_DIR --stage held-out --rules RULE --eval-seed 1000 ...
    .venv/bin/python bench/growth_levers.py --report    # the Markdown from the JSON only

Each run grows the plan at PLAN_DIR by each rule (:func:`rplan.physics.training.grow`, the function the
``grow`` stage calls) over ``--train-episodes`` training episodes (unseen and outside_map in turn,
training seed ``--train-seed``, a tuning seed), then runs the grown plan *frozen*, as the artefact the
stage publishes (``to_plan`` then a fresh ``FilterPolicy``), on the reactive rung beside the parent,
on ``--eval-episodes`` of the unseen and of the outside_map suite drawn with ``--eval-seed``
(``pipeline.validation_steps.make_suites``; the same episodes for every row). Tuning rows use seeds
below 1000, a held-out row seeds from 1000 (refused otherwise). Every rate with its 95% Wilson
interval; the rows are kept in ``--json`` (one per plan, rule and stage, a rerun replaces its row) and
the Markdown is rebuilt from all of them.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(HERE.parent))

from pipeline.children import die_with_parent  # noqa: E402
from pipeline.validation_steps import make_suites  # noqa: E402
from rplan.lattice.world import World  # noqa: E402
from rplan.physics import training  # noqa: E402
from rplan.physics.ablation import Variant  # noqa: E402
from rplan.physics.metrics import wilson_interval  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.physics.runs import run_chunk  # noqa: E402
from rplan.plan.growth import GROWTH_RULES, REPORT_SEEDS, TUNING_SEEDS, growth_rule  # noqa: E402
from rplan.plan.io import load_plan  # noqa: E402

SUITES = ("unseen", "outside_map")
CHUNK = 50  # evaluation episodes per worker job


def eval_chunk(job: tuple) -> pd.DataFrame:
    """The reactive rung of ``plan`` (frozen) on the episodes at ``positions``."""
    plan, configs, positions, seed = job
    agent, params = Variant("growth", "rung", "", training.TRAINING_RUNG).make(PhysicsParams(), plan=plan)
    metrics, _ = run_chunk(configs, positions, agent, params, seed)
    return metrics


def eval_metrics(plan, configs: pd.DataFrame, seed: int, ex) -> pd.DataFrame:
    """The metrics rows of ``plan`` frozen on every episode of ``configs`` (in their order)."""
    jobs = [(plan, configs, list(range(i, min(i + CHUNK, len(configs)))), seed) for i in range(0, len(configs), CHUNK)]
    return pd.concat(list(ex.map(eval_chunk, jobs)), ignore_index=True)


def evaluate(plan, configs: pd.DataFrame, seed: int, ex, metrics: pd.DataFrame | None = None) -> dict:
    """Success per suite of ``plan`` frozen: successes, episodes, rate and its 95% interval (of
    ``metrics`` if given, the rows :func:`eval_metrics` returns)."""
    m = eval_metrics(plan, configs, seed, ex) if metrics is None else metrics
    out = {}
    for suite in SUITES:
        ok = m[m.suite == suite].success
        k, n = int(ok.sum()), int(len(ok))
        out[suite] = {"k": k, "n": n, "rate": k / n if n else None, "ci95": list(wilson_interval(k, n))}
    return out


def eval_suites(seed: int, n: int, world: World) -> pd.DataFrame:
    return make_suites(SimpleNamespace(seed=seed, lattice=0, unseen=n, outside_map=n, robustness=0), world)


def grow_row(plan, name: str, a, ex) -> tuple[dict, object]:
    """Grow ``plan`` by rule ``name`` (with the run's overrides); the row's training figures and the grown plan."""
    rule = growth_rule(name)
    if a.novelty is not None:
        rule = replace(rule, novelty=a.novelty)
    if a.cap is not None:
        rule = replace(rule, cap=a.cap)
    configs = training.training_suite(list(SUITES), a.train_episodes, a.train_seed)
    t0 = time.perf_counter()
    res = training.grow(plan, rule, configs, PhysicsParams(), np.random.default_rng([a.train_seed, 4]),
                        batch=a.batch, block=a.block, workers=a.workers, map_fn=ex.map)
    seconds = time.perf_counter() - t0
    grown = res.policy.to_plan(plan, provenance={"growth": {"rule": name, "bench": "growth_levers"}})
    row = {"rule": a.label or name, "novelty": rule.novelty, "cap": rule.cap, "batch": a.batch if rule.batched else 1,
           **run_figures(plan, grown, res, a, seconds)}
    return row, grown


def run_figures(plan, grown, res, a, seconds: float) -> dict:
    """What every growth bench row records of one training run (``res``: :func:`training.grow`'s result)."""
    return {"train_episodes": a.train_episodes, "train_seed": a.train_seed, "candidates": res.candidates,
            "added": int(len(grown.prototypes) - len(plan.prototypes)), "filter_states": int(len(grown.prototypes)),
            "train_success": float(res.episodes.success.mean()), "seconds": round(seconds, 1),
            "episodes_per_min": round(60 * a.train_episodes / seconds, 1),
            "curve": res.curve.to_dict(orient="list"), "grown_plan_id": grown.plan_id}


def cell(s: dict | None) -> str:
    if not s or not s.get("n"):
        return "-"
    lo, hi = s["ci95"]
    return f"{100 * s['rate']:.1f} ({100 * lo:.1f}-{100 * hi:.1f})"


def pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def report(rows: list[dict]) -> str:
    out = ["## Growth rules, lever by lever", "",
           "Printed by `bench/growth_levers.py`. Each plan grown over the training episodes named in its row "
           "(unseen and outside_map in turn, a tuning seed), then run frozen as the `grow` stage publishes it "
           "(reactive rung), beside its parent on the same episodes. Success in percent with its 95% Wilson "
           "interval; `train` is the success over the training episodes themselves (learning on).", ""]
    for stage in ("tuning", "held-out"):
        part = [r for r in rows if r["stage"] == stage]
        if not part:
            continue
        out += [f"### {stage} seeds", "",
                "| parent | rule | eval seed | episodes / suite | train episodes | added states | filter states | "
                "train | unseen | outside the map | training episodes/min |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in part:
            out.append(f"| `{r['parent'][:8]}` ({r['parent_states']} states) | {r['rule']} | {r['eval_seed']} | "
                       f"{r['eval_episodes']} | {r.get('train_episodes', 0):,} | {r.get('added', 0):,} | "
                       f"{r.get('filter_states', r['parent_states']):,} | "
                       f"{pct(r.get('train_success'))} | "
                       f"{cell(r['eval'].get('unseen'))} | {cell(r['eval'].get('outside_map'))} | "
                       f"{r.get('episodes_per_min', '-')} |")
        out.append("")
    curves = [r for r in rows if r.get("curve")]
    if curves:
        out += ["### Learning curves (training success per block, %)", ""]
        for r in curves:
            c = r["curve"]
            pts = ", ".join(f"{100 * x:.0f}" for x in c["rate"])
            out.append(f"* `{r['parent'][:8]}` {r['rule']} ({r['stage']}): {pts} "
                       f"(blocks of {c['episodes'][0]}; filter states at the end {c['filter_states'][-1]:,})")
        out.append("")
    return "\n".join(out)


def merge_rows(path: Path, new: list[dict]) -> list[dict]:
    rows = json.loads(path.read_text()) if path.is_file() else []
    key = lambda r: (r["parent"], r["rule"], r["stage"], r["eval_seed"], r.get("train_episodes", 0))  # noqa: E731
    keys = {key(r) for r in new}
    return [r for r in rows if key(r) not in keys] + new


def prepare(a) -> tuple[object, pd.DataFrame, dict]:
    """The plan at ``a.plan``, the run's evaluation episodes and the fields every row of the run shares."""
    plan = load_plan(a.plan)
    configs = eval_suites(a.eval_seed, a.eval_episodes, World(120, 80, 20, 2))
    base = {"parent": plan.plan_id, "parent_states": int(len(plan.prototypes)), "stage": a.stage,
            "eval_seed": a.eval_seed, "eval_episodes": a.eval_episodes}
    return plan, configs, base


def pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=die_with_parent)


def parent_rows(plan, configs: pd.DataFrame, base: dict, a, ex, detail=None) -> list[dict]:
    """The parent, frozen, on the run's episodes (``--parent-row``), or no row; ``detail(plan, metrics)``:
    more of the row, from the episodes' metrics rows."""
    if not a.parent_row:
        return []
    m = eval_metrics(plan, configs, a.eval_seed, ex)
    row = {**base, "rule": "frozen parent", "eval": evaluate(plan, configs, a.eval_seed, ex, m),
           **(detail(plan, m) if detail else {})}
    print(row, flush=True)
    return [row]


def write_rows(a, rows: list[dict], report_fn) -> int:
    """Merge ``rows`` into ``a.json``, rebuild ``a.out`` from all its rows by ``report_fn``, print it."""
    if rows:
        Path(a.json).write_text(json.dumps(merge_rows(Path(a.json), rows), indent=1) + "\n")
    text = report_fn(json.loads(Path(a.json).read_text()))
    Path(a.out).write_text(text + "\n")
    print(text)
    return 0


def parser(doc: str, name: str, rules: str, eval_episodes: int, batch: int, block: int) -> argparse.ArgumentParser:
    """The options a growth bench shares (``name``: its JSON and Markdown outputs in bench/)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("plan", nargs="?")
    ap.add_argument("--stage", choices=("tuning", "held-out"), default="tuning")
    ap.add_argument("--rules", default=rules)
    ap.add_argument("--train-episodes", type=int, default=2000)
    ap.add_argument("--train-seed", type=int, default=0)
    ap.add_argument("--eval-seed", type=int, default=1)
    ap.add_argument("--eval-episodes", type=int, default=eval_episodes)
    ap.add_argument("--batch", type=int, default=batch)
    ap.add_argument("--block", type=int, default=block)
    ap.add_argument("--cap", type=int, default=None, help="override the rule's per-filter cap (states)")
    ap.add_argument("--label", default=None, help="the row's rule name (default: the rule's)")
    ap.add_argument("--parent-row", action="store_true", help="also the parent, frozen, on the same episodes")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=str(HERE / f"{name}.json"))
    ap.add_argument("--out", default=str(HERE / f"{name}.md"))
    ap.add_argument("--report", action="store_true", help="only rebuild the Markdown from --json")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "growth_levers", ",".join(r for r in GROWTH_RULES if r != "search_labelled"), 300, 64, 100)
    ap.add_argument("--novelty", type=float, default=None, help="override the rules' novelty gate (D, px)")
    a = ap.parse_args(argv)
    rows: list[dict] = []
    if not a.report:
        seeds = TUNING_SEEDS if a.stage == "tuning" else REPORT_SEEDS
        if a.eval_seed not in seeds or a.train_seed not in TUNING_SEEDS:
            ap.error(f"--stage {a.stage}: --eval-seed must be in {seeds}, --train-seed a tuning seed")
        plan, configs, base = prepare(a)
        with pool(a.workers) as ex:
            rows = parent_rows(plan, configs, base, a, ex)
            for name in [r for r in a.rules.split(",") if r]:
                row, grown = grow_row(plan, name, a, ex)
                rows.append({**base, **row, "eval": evaluate(grown, configs, a.eval_seed, ex)})
                print({k: v for k, v in rows[-1].items() if k != "curve"}, flush=True)
    return write_rows(a, rows, report)


if __name__ == "__main__":
    raise SystemExit(main())
