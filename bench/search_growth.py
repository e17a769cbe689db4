"""Growth rule (c), search-labelled, on the paper-size plan: frozen against grown, unseen and outside the map.

    .venv/bin/python bench/search_growth.py [--train-episodes 2000] [--train-seed 0] [--eval-seed 1]
        [--eval-unseen 200] [--eval-outside 200] [--quantile 1.0] [--block 250] [--parent DIR] [--plan-out DIR]
        [--out bench/search_growth.md] [--json bench/search_growth.json]
    .venv/bin/python bench/search_growth.py --confirm GROWN_DIR --parent PARENT_DIR --eval-seed 1000
        [--eval-unseen 500] [--eval-outside 200] [--out bench/search_growth_heldout.md]

The plan: the paper's 24 configurations (``paper-sample``), back-tracked and consolidated by the
radius rule exactly as ``bench/generalisation.py`` builds its ``paper`` row (8 SBMs, 50 DBMs before
consolidation). Training: ``--train-episodes`` episodes drawn by ``make_suites`` (suite seed
``--train-seed``), half ``unseen``, half ``outside_map``, interleaved, run in order through the
``reactive`` rung; after each episode its decision states (the perceived 6-D states at which the
plan chose) go through :func:`rplan.plan.search_label.label_by_search` with the covering radius of
the *parent* plan (quantile ``--quantile`` of its nearest-neighbour distances), and what it labels
joins the policy (``FilterPolicy.partial_fit`` when the policy has it, else the plan is refitted
with the new filter states, each its own target: the same policy). Evaluation: the frozen parent
and the grown plan, each frozen, on the same ``--eval-unseen`` + ``--eval-outside`` episodes
(suite and episode seed ``--eval-seed``), every ``--block`` training episodes (the learning curve).

Tuning seeds (0-999) choose the rule's parameters; ``--eval-seed`` >= 1000 is the held-out confirmation.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(HERE.parent))

from bench.generalisation import DEFAULT_VARIANT, build_size  # noqa: E402
from pipeline.validation_steps import make_suites  # noqa: E402
from rplan.lattice.cspace import STATE_COLUMNS  # noqa: E402
from rplan.lattice.world import World  # noqa: E402
from rplan.physics.ablation import Variant  # noqa: E402
from rplan.physics.metrics import wilson_interval  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.physics.runs import run_chunk  # noqa: E402
from rplan.plan.filter_policy import FilterPolicy  # noqa: E402
from rplan.plan.io import load_plan, save_plan  # noqa: E402
from rplan.plan.model import Plan  # noqa: E402
from rplan.plan.plan_params import PolicyParams  # noqa: E402
from rplan.plan.search_label import SearchLabelParams, covering_radius, label_by_search  # noqa: E402

RUNG = "reactive"
SUITES = ("unseen", "outside_map")


def paper_plan(saved: str = "") -> Plan:
    """The paper-size plan of ``bench/generalisation.py`` (its ``paper`` row, radius rule); ``saved``: a
    directory it was saved in, instead of building it."""
    if saved:
        return load_plan(saved)
    b = build_size({"size": "paper", "test": pd.DataFrame(), "test_optimal": None, "seed": 1000, "in_sample_max": 24})
    return b["variants"][DEFAULT_VARIANT]["plan"]


def episodes(seed: int, unseen: int, outside: int, interleave: bool = False) -> pd.DataFrame:
    df = make_suites(SimpleNamespace(seed=seed, lattice=0, unseen=unseen, outside_map=outside, robustness=0), World())
    if interleave:  # alternate the suites, so every block of training holds both
        key = df.groupby("suite").cumcount() * 2 + (df.suite == "outside_map")
        df = df.iloc[np.argsort(key.to_numpy(), kind="stable")].reset_index(drop=True)
    return df


def extended_plan(plan: Plan, policy: FilterPolicy, states: np.ndarray, dbm_index: np.ndarray) -> Plan:
    """``plan`` with ``states`` added to the DBMs ``dbm_index`` (rows of ``policy.dbm_sbm_``), support 0."""
    add = pd.DataFrame(states, columns=list(STATE_COLUMNS))
    add.insert(0, "sbm", policy.dbm_sbm_[dbm_index])
    add.insert(1, "dbm", policy.dbm_dbm_[dbm_index])
    add.insert(2, "support", 0)
    protos = pd.concat([plan.prototypes, add], ignore_index=True)
    dbms = plan.dbms.copy()
    dbms["n_prototypes"] = protos.groupby(["sbm", "dbm"]).size().reindex(
        pd.MultiIndex.from_frame(dbms[["sbm", "dbm"]])).fillna(0).astype(np.int64).to_numpy()
    prov = dict(plan.provenance, parent_plan_id=plan.plan_id, growth_rule="search_labelled")
    return Plan(dbms=dbms, prototypes=protos, params=plan.params, provenance=prov, table1=plan.table1.copy(),
                summary=dict(plan.summary, prototypes=int(len(protos))), stats=dict(plan.stats))


#: No per-filter cap on the growing policy: caps and forgetting are rule (d)'s, measured beside it.
NO_CAP = 10**9


class Grower:
    """The growing policy: ``partial_fit`` where the policy has it (uncapped), else a refit on the extended plan."""

    def __init__(self, plan: Plan) -> None:
        self.parent = plan
        self.plan = plan
        self.policy = FilterPolicy(PolicyParams(online_cap=NO_CAP)).fit(plan)
        self.added: list[tuple[np.ndarray, np.ndarray]] = []

    def add(self, states: np.ndarray, dbm_index: np.ndarray, target_index: np.ndarray) -> None:
        if not len(states):
            return
        self.added.append((states, dbm_index))
        if hasattr(self.policy, "partial_fit"):
            self.policy.partial_fit(states, dbm_index, target_index)
            return
        self.plan = extended_plan(self.plan, self.policy, states, dbm_index)
        self.policy = FilterPolicy(PolicyParams()).fit(self.plan)

    def grown_plan(self) -> Plan:
        if not self.added:
            return self.parent
        s = np.concatenate([a[0] for a in self.added])
        g = np.concatenate([a[1] for a in self.added])
        return extended_plan(self.parent, FilterPolicy(PolicyParams()).fit(self.parent), s, g)


def evaluate(plan: Plan, suites: pd.DataFrame, seed: int) -> pd.DataFrame:
    agent, params = Variant(RUNG, "rung", "", RUNG).make(PhysicsParams(), plan)
    m, _ = run_chunk(suites, range(len(suites)), agent, params, seed)
    return m


def summary(m: pd.DataFrame) -> dict:
    out = {}
    for suite in SUITES:
        ok = m.success[m.suite == suite].to_numpy(bool)
        lo, hi = wilson_interval(int(ok.sum()), len(ok))
        out[suite] = {"n": int(len(ok)), "successes": int(ok.sum()), "success_rate": float(ok.mean()) if len(ok) else None,
                      "ci95": [lo, hi]}
    return out


def train(grower: Grower, suites: pd.DataFrame, seed: int, lp: SearchLabelParams, radius: float, block: int,
          checkpoint, log, rows: list[dict]) -> None:
    """Run the training episodes in order, growing after each (one row each appended to ``rows``);
    ``checkpoint(n)`` every ``block``."""
    variant = Variant(RUNG, "rung", "", RUNG)
    for pos in range(len(suites)):
        agent, params = variant.make(PhysicsParams(), grower.policy)
        m, traces = run_chunk(suites, [pos], agent, params, seed, record_trace_for=True)
        tr = next(iter(traces.values()))
        t = time.perf_counter()
        labels = label_by_search(grower.policy, tr.loc[tr.decision, list(STATE_COLUMNS)].to_numpy(), lp, radius)
        grower.add(labels.states, labels.dbm_index, labels.target_index)
        rows.append({"episode": pos, "suite": suites.suite.iloc[pos], "success": bool(m.success.iloc[0]),
                     "decisions": int(tr.decision.sum()), "searched": int(labels.info.searched.sum()),
                     "solved": int((labels.info.status == "solved").sum()), "added": int(len(labels)),
                     "label_seconds": time.perf_counter() - t,
                     "filter_states": int(len(grower.parent.prototypes) + sum(len(a[0]) for a in grower.added))})
        if (pos + 1) % block == 0 or pos + 1 == len(suites):
            log(f"trained {pos + 1}/{len(suites)}: {rows[-1]['filter_states']:,} filter states")
            checkpoint(pos + 1)


# --- report ---------------------------------------------------------------------------------------------
def _cell(s: dict) -> str:
    lo, hi = s["ci95"]
    return f"{100 * s['success_rate']:.1f} ({100 * lo:.1f}–{100 * hi:.1f})"


def curve_table(curve: list[dict]) -> str:
    out = ["| training episodes | filter states | unseen | outside the map |", "|---|---|---|---|"]
    for c in curve:
        out.append(f"| {c['trained']:,} | {c['filter_states']:,} | {_cell(c['eval']['unseen'])} | "
                   f"{_cell(c['eval']['outside_map'])} |")
    return "\n".join(out)


def training_table(rows: list[dict], block: int) -> str:
    out = ["| training episodes | success while training | searched states | added states | search s / episode |",
           "|---|---|---|---|---|"]
    for a in range(0, len(rows), block):
        part = rows[a:a + block]
        k = sum(r["success"] for r in part)
        lo, hi = wilson_interval(k, len(part))
        out.append(f"| {a + 1}-{a + len(part)} | {100 * k / len(part):.1f} ({100 * lo:.1f}–{100 * hi:.1f}) | "
                   f"{sum(r['searched'] for r in part):,} | {sum(r['added'] for r in part):,} | "
                   f"{np.mean([r['label_seconds'] for r in part]):.2f} |")
    return "\n".join(out)


def report(meta: dict, curve: list[dict], rows: list[dict]) -> str:
    return "\n".join([
        f"## Growth rule (c), search-labelled, on the paper-size plan (plan `{meta['plan_id'][:12]}`)\n",
        f"Printed by `bench/search_growth.py` ({meta['command']}; {meta['seconds']:.0f} s). The paper's 24 "
        f"configurations ({meta['sbms']} SBMs, {meta['dbms_before']} DBMs before consolidation, {meta['dbms']} after, {meta['filter_states']} "
        f"filter states), the `{RUNG}` rung. Covering radius: quantile {meta['quantile']} of the plan's "
        f"nearest-neighbour distances, D = {meta['radius']:.1f}; local world margin {meta['margin_cells']} cells, "
        f"at most {meta['max_cells']} lattice points; solver `{meta['solver']}`. Training: "
        f"{meta['trained']:,} of {meta['train_episodes']:,} episodes run, suite seed {meta['train_seed']} (unseen and outside_map "
        f"interleaved); the policy grew by {meta['grow_mechanism']}. Evaluation: each plan frozen, the same "
        f"{meta['eval_unseen']} unseen + {meta['eval_outside']} outside_map episodes, suite and episode seed "
        f"{meta['eval_seed']} ({'held-out' if meta['eval_seed'] >= 1000 else 'tuning'}). Success in percent, "
        f"95% Wilson intervals; row 0 is the frozen parent.\n",
        "### Frozen plan against the grown plan, by training episodes\n", curve_table(curve), "",
        "### While training (the growing policy's own episodes)\n", training_table(rows, meta["block"]), ""])


def write(meta: dict, curve: list[dict], rows: list[dict], a) -> None:
    if a.out:
        Path(a.out).write_text(report(meta, curve, rows))
    if a.json:
        Path(a.json).write_text(json.dumps({"meta": meta, "curve": curve, "training": rows}, indent=1) + "\n")


def _evaluate_job(job) -> pd.DataFrame:
    plan_dir, seed, unseen, outside = job
    return evaluate(load_plan(plan_dir), episodes(seed, unseen, outside), seed)


def confirm(a) -> int:
    """``--confirm``: the parent and the grown plan, frozen, on the same held-out episodes (two processes)."""
    if a.eval_seed < 1000:
        raise SystemExit("search_growth: --confirm reports figures: --eval-seed must be >= 1000")
    try:
        grown, parent = load_plan(a.confirm), paper_plan(a.parent)
    except (OSError, ValueError) as e:
        raise SystemExit(f"search_growth: {e}") from None
    if not a.parent or grown.provenance.get("parent_plan_id") != parent.plan_id:
        raise SystemExit("search_growth: --confirm needs --parent, the plan the grown plan was grown from")
    t0 = time.perf_counter()
    jobs = [(d, a.eval_seed, a.eval_unseen, a.eval_outside) for d in (a.parent, a.confirm)]
    with ProcessPoolExecutor(2) as ex:
        frozen, grown_m = (summary(m) for m in ex.map(_evaluate_job, jobs))
    out = [f"## Held-out confirmation: the frozen paper-size plan against the plan grown by rule (c)\n",
           f"Printed by `bench/search_growth.py --confirm` ({time.perf_counter() - t0:.0f} s): parent "
           f"`{parent.plan_id[:12]}` ({len(parent.prototypes)} filter states) and grown `{grown.plan_id[:12]}` "
           f"({len(grown.prototypes):,} filter states), each frozen, the `{RUNG}` rung, the same {a.eval_unseen} unseen "
           f"+ {a.eval_outside} outside_map episodes (suite and episode seed {a.eval_seed}: held-out). Success in "
           f"percent, 95% Wilson intervals.\n",
           "| plan | filter states | unseen | outside the map |", "|---|---|---|---|",
           f"| frozen (paper's 24 configurations) | {len(parent.prototypes)} | {_cell(frozen['unseen'])} | "
           f"{_cell(frozen['outside_map'])} |",
           f"| grown, rule (c) | {len(grown.prototypes):,} | {_cell(grown_m['unseen'])} | {_cell(grown_m['outside_map'])} |", ""]
    text = "\n".join(out)
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train-episodes", type=int, default=2000)
    ap.add_argument("--train-seed", type=int, default=0)
    ap.add_argument("--eval-seed", type=int, default=1)
    ap.add_argument("--eval-unseen", type=int, default=200)
    ap.add_argument("--eval-outside", type=int, default=200)
    ap.add_argument("--quantile", type=float, default=1.0, help="covering radius: quantile of nearest-neighbour D")
    ap.add_argument("--block", type=int, default=500, help="training episodes between evaluations")
    ap.add_argument("--parent", default="", help="the paper-size plan as saved by a run's --plan-out (trained-0), "
                    "instead of building it")
    ap.add_argument("--plan-out", default="", help="directory to save the grown plan in ('' for none)")
    ap.add_argument("--out", default=str(HERE / "search_growth.md"))
    ap.add_argument("--json", default=str(HERE / "search_growth.json"))
    ap.add_argument("--confirm", default="", help="a grown plan's directory: evaluate it and --parent only")
    a = ap.parse_args(argv)
    if a.confirm:
        return confirm(a)
    if not 4 <= a.train_episodes <= 2000 or a.block <= 0 or a.eval_unseen <= 0 or a.eval_outside < 2:
        raise SystemExit("search_growth: need 4..2000 training episodes, a positive block, --eval-unseen >= 1 and "
                         "--eval-outside >= 2 (each outside-map subset needs a start)")
    if a.train_seed >= 1000 or a.train_seed == a.eval_seed:
        raise SystemExit("search_growth: train on a tuning seed (0-999) other than the evaluation seed")
    try:
        lp = SearchLabelParams(radius_quantile=a.quantile)
    except ValueError as e:
        raise SystemExit(f"search_growth: {e}") from None
    t0 = time.perf_counter()
    log = lambda msg: print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", file=sys.stderr, flush=True)  # noqa: E731
    plan = paper_plan(a.parent)
    dbms_before = int(plan.table1.dbms_before.sum())
    grower = Grower(plan)
    radius = covering_radius(grower.policy, lp)
    log(f"plan {plan.plan_id[:12]}: {len(plan.prototypes)} filter states, covering radius {radius:.1f}")
    held = episodes(a.eval_seed, a.eval_unseen, a.eval_outside)
    curve: list[dict] = []
    args = sys.argv[1:] if argv is None else list(argv)
    meta = {"command": "`python bench/search_growth.py" + "".join(f" {x}" for x in args) + "`",
            "plan_id": plan.plan_id, "sbms": int(plan.dbms.sbm.nunique()), "dbms_before": dbms_before,
            "dbms": int(len(plan.dbms)), "filter_states": int(len(plan.prototypes)), "quantile": a.quantile,
            "radius": radius, "margin_cells": lp.margin_cells, "max_cells": lp.max_cells, "solver": lp.solver,
            "train_episodes": a.train_episodes, "train_seed": a.train_seed, "eval_seed": a.eval_seed,
            "eval_unseen": a.eval_unseen, "eval_outside": a.eval_outside, "block": a.block,
            "grow_mechanism": "`FilterPolicy.partial_fit`" if hasattr(grower.policy, "partial_fit")
            else "refitting the plan extended with the labelled states (no `partial_fit` on this branch yet)"}
    rows: list[dict] = []

    def checkpoint(n: int) -> None:
        """Evaluate the grown plan frozen; write the report so far (and the plan, with ``--plan-out``)."""
        g = grower.grown_plan()
        curve.append({"trained": n, "filter_states": int(len(g.prototypes)), "plan_id": g.plan_id,
                      "eval": summary(evaluate(g, held, a.eval_seed))})
        log(f"evaluated after {n}: " + ", ".join(f"{s} {_cell(v)}" for s, v in curve[-1]["eval"].items()))
        if a.plan_out:
            save_plan(g, Path(a.plan_out) / f"trained-{n}")
        write(dict(meta, seconds=time.perf_counter() - t0, trained=n), curve, rows, a)

    checkpoint(0)
    half = a.train_episodes // 2
    train(grower, episodes(a.train_seed, a.train_episodes - half, half, interleave=True), a.train_seed, lp,
          radius, a.block, checkpoint, log, rows)
    print(report(dict(meta, seconds=time.perf_counter() - t0, trained=len(rows)), curve, rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
