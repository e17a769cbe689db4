"""Generalisation and plan size: plans from N sampled configurations of the paper map, judged outside each sample.

    .venv/bin/python bench/generalisation.py [--sizes paper,100,324,1000,3237,all] [--episodes 500]
        [--lattice-episodes 200] [--outside-episodes 200] [--lattice-test 10000] [--seed 1000]
        [--workers 2] [--quick] [--out bench/generalisation.md] [--json bench/generalisation.json]

For each size a plan set is built in memory the way ``rplan build --spec paper`` builds one (the
``paper`` preset's world, search and plan sections; ``configurations.mode = "sample"`` with ``n``
and seed :data:`SAMPLE_SEED`, ``paper-sample`` for ``paper``, ``all`` for ``all``): one exact
search and one transitions table per size, back-tracked once, then consolidated once per variant
(:data:`VARIANTS`: the radius rule and the scikit-learn KMeans, agglomerative and DBSCAN). Each
plan is then judged

* in the lattice world (:mod:`rplan.plan.closedloop`, no physics) on ``--lattice-test``
  configurations drawn (seed ``--seed``) from the full population minus every training sample
  of :data:`DEFAULT_SIZES` and ``--sizes`` except ``all`` (so the same held-out configurations
  for every row), and on its own training configurations (in-sample; at most ``--lattice-test``);
* in physics, the ``reactive`` rung of :mod:`rplan.physics.ablation` with the plan's own
  execution parameters, on the same episodes for every plan (suite seed and episode seeds
  ``--seed``): ``--episodes`` of the ``unseen`` suite (continuous starts, never on the lattice,
  so in no sample), ``--outside-episodes`` of ``outside_map`` and ``--lattice-episodes`` of the
  ``lattice`` suite drawn without the configurations excluded above.

Reported seeds must be >= 1000 (:data:`bench.tuning.TUNING_SEEDS` are for tuning).
Nothing is written but ``--out`` (Markdown, also printed) and ``--json`` (raw figures).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(HERE.parent))

from pipeline.children import die_with_parent  # noqa: E402
from pipeline.spec import load_spec  # noqa: E402
from pipeline.validation_steps import make_suites  # noqa: E402
from rplan.lattice import configurations, search, transitions  # noqa: E402
from rplan.lattice.world import HEADING_DEG, World  # noqa: E402
from rplan.physics.suites import lattice_suite  # noqa: E402
from rplan.physics.ablation import Variant  # noqa: E402
from rplan.physics.metrics import summarise, wilson_interval  # noqa: E402
from bench.tuning import TUNING_SEEDS  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.physics.runs import run_chunk  # noqa: E402
from rplan.plan import backtrack as bt  # noqa: E402
from rplan.plan import build as pbuild  # noqa: E402
from rplan.plan import closedloop  # noqa: E402
from rplan.plan.filter_policy import FilterPolicy  # noqa: E402
from rplan.plan.model import PAPER_TABLE1, frame_markdown  # noqa: E402
from rplan.plan.paper_sample import paper_sample_configs  # noqa: E402
from rplan.plan.plan_params import (  # noqa: E402
    DEFAULT_VARIANTS,
    BacktrackParams,
    ClosedLoopParams,
    ConsolidationParams,
    PolicyParams,
)

PRESET = "paper"
DEFAULT_SIZES = ("paper", "100", "324", "1000", "3237", "all")
QUICK_SIZES = ("paper", "100")
VARIANTS = ("radius", *DEFAULT_VARIANTS)
DEFAULT_VARIANT = "radius"
#: Seed of the training samples (``configurations.mode = "sample"``, ``seed = 0``): fixed, any value would do.
SAMPLE_SEED = 0
RUNG = "reactive"
PHYSICS_SUITES = ("unseen", "lattice", "outside_map")
CHUNK = 100  # episodes per physics job
#: The targets of issue 21 item 3.
TARGET_SIZE, TARGET_LATTICE, TARGET_REACTIVE, TARGET_DBMS, TARGET_POINTS = "100", 0.97, 0.85, 500, 0.05


# --- configurations --------------------------------------------------------------------------
def size_label(size: str) -> str:
    if size in ("paper", "all"):
        return {"paper": "paper's 24", "all": "all"}[size]
    return f"{int(size):,}"


def training_configs(world: World, size: str) -> pd.DataFrame:
    """The configurations a size's plan is built from (as the pipeline's ``configurations`` section)."""
    if size == "paper":
        return paper_sample_configs(world)
    if size == "all":
        return configurations.enumerate_all(world)
    return configurations.sample(world, int(size), np.random.default_rng(SAMPLE_SEED))


def excluded_ids(world: World, sizes) -> np.ndarray:
    """Config ids of every finite training sample among ``sizes`` (``all`` excludes nothing: it is everything)."""
    parts = [training_configs(world, s).config_id.to_numpy() for s in sizes if s != "all"]
    return np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)


def held_out(population: pd.DataFrame, excluded: np.ndarray, n: int, seed: int) -> pd.DataFrame:
    """``n`` configurations drawn (seed ``seed``) from ``population`` minus ``excluded`` config ids."""
    rest = population[~population.config_id.isin(excluded)]
    return configurations.subsample(rest, n, np.random.default_rng(seed)).reset_index(drop=True)


def lattice_suite_ids(world: World, suite: pd.DataFrame) -> np.ndarray:
    """Config ids (:func:`rplan.lattice.configurations.config_ids`) of lattice-suite rows."""
    df = pd.DataFrame({
        "robot_i": np.rint(suite.robot_x / world.cell), "robot_j": np.rint(suite.robot_y / world.cell),
        "heading": np.mod(np.rint(suite.heading_deg / HEADING_DEG), 8),
        "box_i": np.rint(suite.box_x / world.cell), "box_j": np.rint(suite.box_y / world.cell),
        "goal_i": np.rint(suite.goal_x / world.cell), "goal_j": np.rint(suite.goal_y / world.cell),
    }).astype(np.int64)
    return configurations.config_ids(world, df)


def lattice_held_out(world: World, n: int, excluded: np.ndarray, seed: int) -> tuple[pd.DataFrame, np.ndarray]:
    """``n`` rows of :func:`rplan.physics.suites.lattice_suite` (rng ``[seed, 1]``) whose configuration is
    not in ``excluded``: a seeded draw of the population in random order, excluded rows dropped, the first
    ``n`` kept (the draw grows until there are enough). Returns the rows and their config ids."""
    bounds = (0.0, 0.0, float(world.width_px), float(world.height_px))
    total = configurations.population_size(world)
    if n == 0:
        return lattice_suite(np.random.default_rng([seed, 1]), 0, world.cell, bounds), np.zeros(0, np.int64)
    k = min(total, int(n * 1.1) + 64)
    while True:
        s = lattice_suite(np.random.default_rng([seed, 1]), k, world.cell, bounds)
        ids = lattice_suite_ids(world, s)
        keep = ~np.isin(ids, excluded)
        if keep.sum() >= n or k == total:
            pos = np.flatnonzero(keep)[:n]
            if len(pos) < n:
                raise ValueError(f"lattice suite: only {len(pos)} configurations outside the samples, {n} asked")
            return s.iloc[pos].reset_index(drop=True), ids[pos]
        k = min(total, 2 * k)


def physics_suites(world: World, seed: int, unseen: int, outside: int, lattice: int,
                   excluded: np.ndarray) -> tuple[pd.DataFrame, np.ndarray]:
    """Every physics episode in one frame (``config_index`` = row): ``make_suites`` (seed ``seed``) for unseen
    and outside_map, then the held-out lattice rows; and the lattice rows' config ids."""
    parts = []
    if unseen or outside:
        vspec = SimpleNamespace(seed=seed, lattice=0, unseen=unseen, outside_map=outside, robustness=0)
        parts.append(make_suites(vspec, world).drop(columns="config_index"))
    lat, lat_ids = lattice_held_out(world, lattice, excluded, seed)
    parts.append(lat)
    df = pd.concat(parts, ignore_index=True)
    df.insert(0, "config_index", np.arange(len(df), dtype=np.int64))
    return df, lat_ids


# --- plans (one worker job per size) ---------------------------------------------------------------
def _optimal(parts) -> pd.DataFrame:
    """:func:`rplan.plan.closedloop.optimal_outcomes` from paths already solved."""
    return pd.DataFrame({"config_id": np.concatenate([p.config_ids for p in parts]),
                         "optimal_steps": np.concatenate([p.steps for p in parts]),
                         "optimal_cost": np.concatenate([p.cost for p in parts])})


def _closed_loop(policy, world: World, configs: pd.DataFrame, optimal: pd.DataFrame) -> dict:
    s = closedloop.run(policy, world, configs, ClosedLoopParams(), optimal=optimal).summary()
    n, k = int(s["configurations"]), int(s["successes"])
    return {"n": n, "successes": k, "success_rate": k / n if n else None, "ci95": list(wilson_interval(k, n)),
            "dead_ends": s["dead_ends"], "loops": s["loops"], "timeouts": s["timeouts"],
            "cost_ratio_mean": s["cost_ratio_mean"]}


def build_size(job: dict) -> dict:
    """A size's dataset, back-tracking and every variant's plan, with its lattice closed loops."""
    t0 = time.perf_counter()
    spec = load_spec(PRESET)
    world = spec.world.build()
    aw = spec.angle_weight
    size, test, test_opt = job["size"], job["test"], job["test_optimal"]
    train = training_configs(world, size)
    s = spec.search
    parts = search.solve(world, train, s.solver, aw, s.tie_tolerance, s.heuristic, s.max_expansions)
    # Rows in (config_id, segment) order, as the pipeline's dataset reads: back-tracking numbers DBMs in row order
    tr = pd.concat([transitions.transitions_table(p).to_pandas() for p in parts], ignore_index=True)
    tr = tr.sort_values(["config_id", "segment"], kind="stable").reset_index(drop=True)
    t_data = time.perf_counter() - t0
    r = bt.backtrack(tr, BacktrackParams(**spec.plan.backtrack))
    interior = r.interior_states(world) if spec.plan.interior_states else None
    n_transitions = len(tr)
    del tr
    t_bt = time.perf_counter() - t0 - t_data
    base = ConsolidationParams(**{"angle_weight": aw, **spec.plan.consolidation})
    variants = pbuild.variant_params(base, [v for v in VARIANTS if v != DEFAULT_VARIANT], DEFAULT_VARIANT)
    train_opt = _optimal(parts)
    ins = train if len(train) <= job["in_sample_max"] else configurations.subsample(
        train, job["in_sample_max"], np.random.default_rng([job["seed"], 2])).reset_index(drop=True)
    before = r.dbms()
    prov = {"preset": PRESET, "configurations": size, "sample_seed": SAMPLE_SEED, "bench": "generalisation"}
    out = {"size": size, "training": int(len(train)), "transitions": int(n_transitions),
           "sbms": int(r.summary()["sbms"]), "dbms_before": int(len(before)),
           "training_ids": train.config_id.to_numpy().tolist() if size != "all" else None,
           "dataset_seconds": round(t_data, 2), "backtrack_seconds": round(t_bt, 2), "variants": {}}
    for name in VARIANTS:
        t = time.perf_counter()
        v = pbuild.consolidate_variant(before, name, variants[name], interior)
        plan = pbuild.variant_plan(r, v, prov, aw, 0 if interior is None else len(interior), spec.plan_execution)
        t_cons = time.perf_counter() - t
        policy = FilterPolicy(PolicyParams(**spec.plan.policy)).fit(plan)
        out["variants"][name] = {
            "plan": plan, "plan_id": plan.plan_id, "dbms_after": int(len(plan.dbms)),
            "filter_states": int(len(plan.prototypes)), "consolidation_seconds": round(t_cons, 2),
            "lattice_in_sample": _closed_loop(policy, world, ins, train_opt),
            # nothing is outside the ``all`` sample: every held-out configuration is one it was built from
            "lattice_held_out": _closed_loop(policy, world, test, test_opt) if len(test) and size != "all" else None,
            "seconds": round(time.perf_counter() - t, 2),
        }
    out["seconds"] = round(time.perf_counter() - t0, 2)
    return out


# --- physics (one worker job per plan and chunk of episodes) ------------------------------------
def physics_chunk(job: dict) -> pd.DataFrame:
    """The ``reactive`` rung of one plan on the episodes at ``positions`` of ``suites``."""
    agent, params = Variant(RUNG, "rung", "", RUNG).make(PhysicsParams(), plan=job["plan"])
    metrics, _ = run_chunk(job["suites"], job["positions"], agent, params, job["seed"])
    return metrics


def _init_worker() -> None:
    die_with_parent()
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def run_all(sizes, test, test_opt, suites, seed: int, workers: int, in_sample_max: int, log) -> tuple[dict, dict]:
    """Every size's plans, then every plan's physics chunks, on ``workers`` processes: a plan's
    episodes start as soon as its size is built. Returns (builds by size, metrics by (size, variant))."""
    builds: dict = {}
    metrics: dict = {}
    ctx = multiprocessing.get_context("spawn")
    order = sorted(sizes, key=lambda s: s != "all")  # the longest build first
    positions = np.arange(len(suites))
    chunks = [positions[i:i + CHUNK].tolist() for i in range(0, len(positions), CHUNK)]
    n_phys = len(sizes) * len(VARIANTS) * len(chunks)
    done_phys = 0
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max(1, workers), mp_context=ctx, initializer=_init_worker) as ex:
        pending = {ex.submit(build_size, {"size": s, "test": test, "test_optimal": test_opt, "seed": seed,
                                          "in_sample_max": in_sample_max}): ("build", s) for s in order}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                kind, key = pending.pop(f)
                res = f.result()
                if kind == "build":
                    builds[key] = res
                    log(f"[{time.perf_counter() - t0:6.0f} s] built {size_label(key)} ({res['seconds']:.0f} s): "
                        + ", ".join(f"{v} {d['dbms_after']:,} DBMs" for v, d in res["variants"].items()))
                    for v, d in res["variants"].items():
                        metrics[(key, v)] = []
                        for c in chunks:
                            job = {"plan": d["plan"], "suites": suites, "positions": c, "seed": seed}
                            pending[ex.submit(physics_chunk, job)] = ("physics", (key, v))
                else:
                    metrics[key].append(res)
                    done_phys += 1
                    if done_phys % max(1, n_phys // 10) == 0 or done_phys == n_phys:
                        log(f"[{time.perf_counter() - t0:6.0f} s] physics {done_phys}/{n_phys} chunks")
    return builds, {k: pd.concat(v, ignore_index=True) if v else pd.DataFrame() for k, v in metrics.items()}


# --- report -------------------------------------------------------------------------------------------
def _pct(x) -> str:
    return "—" if x is None else f"{100 * x:.1f}"


def _cell(s: dict | None, mark: str = "") -> str:
    if s is None or not s.get("n"):
        return "—"
    lo, hi = s["ci95"]
    return f"{_pct(s['success_rate'])} ({_pct(lo)}–{_pct(hi)}){mark}"


def _physics_summary(m: pd.DataFrame) -> dict:
    out = {}
    if m.empty:
        return out
    for suite, s in summarise(m, by=("suite",)).items():
        out[suite] = {"n": s["n"], "successes": s["successes"], "success_rate": s["success_rate"],
                      "ci95": list(s["success_ci95"]), "failures": s["failures"]}
    return out


def collect(builds: dict, metrics: dict, sizes) -> list[dict]:
    """One row per (size, variant), in ``sizes`` then :data:`VARIANTS` order."""
    rows = []
    for s in sizes:
        b = builds[s]
        for v in VARIANTS:
            d = b["variants"][v]
            rows.append({"size": s, "training": b["training"], "variant": v, "plan_id": d["plan_id"],
                         "sbms": b["sbms"], "dbms_before": b["dbms_before"], "dbms_after": d["dbms_after"],
                         "filter_states": d["filter_states"], "lattice_in_sample": d["lattice_in_sample"],
                         "lattice_held_out": d["lattice_held_out"], "physics": _physics_summary(metrics[(s, v)]),
                         "table1": d["plan"].table1_frame(), "lattice_physics_in_sample": s == "all"})
    return rows


def _rate(r: dict, suite: str = "unseen") -> float:
    s = r["physics"].get(suite)
    return s["success_rate"] if s and s["n"] else float("nan")


def curve_table(rows: list[dict], sizes) -> str:
    head = ["training configurations"] + [f"{v}: {c}" for v in VARIANTS for c in ("DBMs", "lattice held-out",
                                                                                  "reactive unseen")]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by = {(r["size"], r["variant"]): r for r in rows}
    for s in sizes:
        cells = [size_label(s)]
        for v in VARIANTS:
            r = by[(s, v)]
            cells += [f"{r['dbms_after']:,}", _cell(r["lattice_held_out"]), _cell(r["physics"].get("unseen"))]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def metric_table(rows: list[dict], sizes, get, mark_all: str = "") -> str:
    head = ["training configurations"] + list(VARIANTS)
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by = {(r["size"], r["variant"]): r for r in rows}
    for s in sizes:
        out.append("| " + " | ".join([size_label(s)] + [_cell(get(by[(s, v)]), mark_all if s == "all" else "")
                                                       for v in VARIANTS]) + " |")
    return "\n".join(out)


def dbms_table(rows: list[dict], sizes) -> str:
    head = ["training configurations", "transitions", "SBMs", "DBMs before"] + [f"{v} DBMs (filter states)"
                                                                               for v in VARIANTS]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by = {(r["size"], r["variant"]): r for r in rows}
    for s in sizes:
        r0 = by[(s, VARIANTS[0])]
        out.append("| " + " | ".join([f"{size_label(s)} ({r0['training']:,})", f"{r0['transitions']:,}",
                                      str(r0["sbms"]), f"{r0['dbms_before']:,}"]
                                     + [f"{by[(s, v)]['dbms_after']:,} ({by[(s, v)]['filter_states']:,})"
                                        for v in VARIANTS]) + " |")
    return "\n".join(out)


def size_curve(rows: list[dict]) -> str:
    out = ["| DBMs after consolidation | filter states | training configurations | variant | reactive unseen | "
           "lattice held-out |", "|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["dbms_after"], VARIANTS.index(r["variant"]))):
        out.append(f"| {r['dbms_after']:,} | {r['filter_states']:,} | {size_label(r['size'])} | {r['variant']} | "
                   f"{_cell(r['physics'].get('unseen'))} | {_cell(r['lattice_held_out'])} |")
    return "\n".join(out)


def failures_table(rows: list[dict], sizes) -> str:
    """The lattice held-out closed loop's failures by kind (:mod:`rplan.plan.closedloop`)."""
    head = ["training configurations"] + list(VARIANTS)
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by = {(r["size"], r["variant"]): r for r in rows}
    for s in sizes:
        cells = [size_label(s)]
        for v in VARIANTS:
            h = by[(s, v)]["lattice_held_out"]
            cells.append("—" if h is None else f"{h['dead_ends']:,} / {h['loops']:,} / {h['timeouts']:,}")
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def best_and_smallest(rows: list[dict]) -> tuple[dict, dict, float]:
    """The best reactive (unseen) row and the smallest plan (fewest DBMs) within 5 points of it."""
    ok = [r for r in rows if np.isfinite(_rate(r))]
    best = max(ok, key=lambda r: (_rate(r), -r["dbms_after"]))
    floor = _rate(best) - TARGET_POINTS
    near = [r for r in ok if _rate(r) >= floor - 1e-12]
    return best, min(near, key=lambda r: (r["dbms_after"], -_rate(r))), floor


def _name(r: dict) -> str:
    return f"{size_label(r['size'])} / {r['variant']} ({r['dbms_after']:,} DBMs)"


def _verdict(x: float, target: float) -> str:
    if not np.isfinite(x):
        return "—"
    return f"{'met' if x >= target - 1e-12 else 'missed'} by {100 * abs(x - target):.1f} points"


def targets(rows: list[dict]) -> str:
    """Issue 21's targets, met or missed and by how much, per variant."""
    out = ["| target | plan | figure | verdict |", "|---|---|---|---|"]
    by = {(r["size"], r["variant"]): r for r in rows}
    for what, get, goal in (("lattice held-out", lambda r: r["lattice_held_out"], TARGET_LATTICE),
                            ("reactive unseen", lambda r: r["physics"].get("unseen"), TARGET_REACTIVE)):
        for v in VARIANTS:
            r = by.get((TARGET_SIZE, v))
            fig = get(r) if r else None
            x = fig["success_rate"] if fig and fig.get("n") else float("nan")
            out.append(f"| {what} >= {_pct(goal)}% from {int(TARGET_SIZE):,} configurations | "
                       f"{_name(r) if r else f'{TARGET_SIZE} / {v}: not run'} | {_cell(fig)} | {_verdict(x, goal)} |")
    best, _, floor = best_and_smallest(rows)
    what = f"<= {TARGET_DBMS} DBMs and reactive unseen >= {_pct(floor)}%"
    for v in VARIANTS:
        small = [r for r in rows if r["variant"] == v and r["dbms_after"] <= TARGET_DBMS and np.isfinite(_rate(r))]
        if not small:
            out.append(f"| {what} | {v}: no plan of <= {TARGET_DBMS} DBMs | — | missed |")
            continue
        top = max(small, key=lambda r: (_rate(r), -r["dbms_after"]))
        out.append(f"| {what} | {_name(top)} | {_cell(top['physics'].get('unseen'))} | {_verdict(_rate(top), floor)} |")
    return (f"The best reactive unseen success is {_name(best)}'s {_pct(_rate(best))}%; within "
            f"{100 * TARGET_POINTS:.0f} points of it is >= {_pct(floor)}%. Per variant, its best plan from "
            f"{int(TARGET_SIZE):,} configurations and its best plan of <= {TARGET_DBMS} DBMs:\n\n" + "\n".join(out))


def report(rows: list[dict], sizes, meta: dict) -> str:
    n_test = meta["lattice_test"]
    ep = meta["episodes"]
    best, smallest, floor = best_and_smallest(rows)
    t1 = smallest["table1"]
    paper_total = sum(PAPER_TABLE1)
    lead = (
        f"## Generalisation and plan size (paper map, {meta['population']:,} configurations)\n\n"
        f"Printed by `bench/generalisation.py` ({meta['command']}; {meta['seconds']:.0f} s on {meta['workers']} "
        f"processes). Each row is a plan set built in memory as `rplan build --spec {PRESET}` builds one, from "
        f"the training configurations named in its first column: the paper's own 24 (`paper-sample`), a sample "
        f"of N (`configurations.mode = \"sample\"`, seed {SAMPLE_SEED}) or all of them; one transitions table "
        f"per row, back-tracked once and consolidated by each variant (radius rule, KMeans, agglomerative, "
        f"DBSCAN). Every figure is a success rate in percent with its 95% Wilson interval.\n\n"
        f"* **lattice held-out** -- the lattice closed loop (`rplan.plan.closedloop`: the nearest filter's "
        f"behaviour applied one lattice step at a time, no physics) from {n_test:,} configurations drawn "
        f"(seed {meta['seed']}) from the population minus every training sample of the sizes "
        f"{', '.join(size_label(s) for s in meta['excluded_sizes'])} ({meta['excluded']:,} configurations "
        f"excluded), the same for every row: configurations the plan was not built from. Nothing is outside "
        f"the `all` sample, so its cell is empty.\n"
        f"* **lattice in-sample** -- the same closed loop from the row's own training configurations "
        f"(at most {n_test:,}, a seeded draw for `all`): a lookup of what the plan was built from.\n"
        f"* **reactive unseen** -- physics (pymunk): the `{RUNG}` rung of `rplan.physics.ablation` (raw 6-D "
        f"perception, the nearest filter at each behaviour's completion, no rewriting rule, each behaviour a "
        f"closed loop to its DBM's target) on {ep['unseen']:,} episodes of the `unseen` suite (suite and episode "
        f"seed {meta['seed']}): continuous starts inside the map, off the lattice, so in no training sample. The "
        f"same episodes for every plan. This is the generalisation figure.\n"
        f"* **reactive lattice held-out** -- the same rung on {ep['lattice']:,} episodes of the `lattice` suite "
        f"(lattice starts) drawn without the excluded configurations above; for `all` every one is a training "
        f"configuration (marked †).\n"
        f"* **reactive outside_map** -- the same rung on {ep['outside_map']:,} episodes of the `outside_map` "
        f"suite (robot, or robot and box, starting beyond the map).\n"
    )
    parts = [lead,
             "### Generalisation curve: DBMs, lattice held-out and reactive unseen, variants side by side\n",
             curve_table(rows, sizes), "",
             "### Lattice closed loop in-sample (training configurations)\n",
             metric_table(rows, sizes, lambda r: r["lattice_in_sample"]), "",
             "### Lattice closed loop held-out: failures (dead ends / loops / timeouts)\n",
             f"Of the {n_test:,} held-out configurations: a dead end is a behaviour that would take robot or box "
             f"out of the lattice world, a loop a revisited world state (certain for a memoryless policy), a "
             f"timeout more than 3x the optimal steps + 20.\n",
             failures_table(rows, sizes), "",
             "### Reactive rung, lattice suite held-out († in-sample: every configuration is in the `all` sample)\n",
             metric_table(rows, sizes, lambda r: r["physics"].get("lattice"), mark_all=" †"), "",
             "### Reactive rung, outside_map suite\n",
             metric_table(rows, sizes, lambda r: r["physics"].get("outside_map")), "",
             "### Plans: transitions, SBMs, DBMs before and after consolidation (filter states)\n",
             dbms_table(rows, sizes), "",
             "### Plan-size curve: DBMs after consolidation against reactive success (unseen), every plan\n",
             "Filter states are what the nearest filter compares a perceived state with (condensed prototypes: "
             "every variant keeps the states at which it would otherwise decide differently from the "
             "unconsolidated plan); DBMs count the behaviour modules they are grouped into.\n",
             size_curve(rows), "",
             f"### Table 1 beside the paper's: the smallest plan within {100 * TARGET_POINTS:.0f} points of the "
             f"best reactive success\n",
             f"Best reactive (unseen): {_name(best)}, {_pct(_rate(best))}%; within {100 * TARGET_POINTS:.0f} points "
             f"(>= {_pct(floor)}%), the fewest DBMs: {_name(smallest)}, {_pct(_rate(smallest))}% (plan "
             f"`{smallest['plan_id'][:12]}`). The paper: {len(PAPER_TABLE1)} SBMs, {paper_total} DBMs.\n",
             frame_markdown(t1), "",
             *_paper_scale(rows),
             "### Targets\n", targets(rows), ""]
    return "\n".join(parts)


def _paper_scale(rows: list[dict]) -> list[str]:
    """Table 1 of the paper-scale plan (the paper's 24 configurations, radius rule), when it was built."""
    r = next((r for r in rows if r["size"] == "paper" and r["variant"] == DEFAULT_VARIANT), None)
    if r is None:
        return []
    return [f"At the paper's own scale ({_name(r)}, reactive unseen {_pct(_rate(r))}%, plan "
            f"`{r['plan_id'][:12]}`):\n", frame_markdown(r["table1"]), ""]


def jsonable_rows(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        d = {k: v for k, v in r.items() if k != "table1"}
        d["table1"] = r["table1"].to_dict()
        out.append(d)
    return out


def _json_default(x):
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON: {type(x).__name__}")


def parse_sizes(text: str) -> list[str]:
    sizes = [s.strip() for s in text.split(",") if s.strip()]
    for s in sizes:
        if s not in ("paper", "all") and not (s.isdigit() and int(s) > 0):
            raise SystemExit(f"generalisation: size {s!r} is not 'paper', 'all' or a positive integer")
    if len(set(sizes)) != len(sizes):
        raise SystemExit("generalisation: a size is repeated")
    return sizes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(DEFAULT_SIZES),
                    help="training sizes: 'paper' (the paper's 24), N, or 'all' (comma-separated)")
    ap.add_argument("--episodes", type=int, default=500, help="unseen-suite episodes per plan")
    ap.add_argument("--lattice-episodes", type=int, default=200, help="held-out lattice-suite episodes per plan")
    ap.add_argument("--outside-episodes", type=int, default=200, help="outside_map episodes per plan")
    ap.add_argument("--lattice-test", type=int, default=10_000, help="held-out configurations of the lattice closed loop")
    ap.add_argument("--seed", type=int, default=1000, help="test draws and episodes (>= 1000: not a tuning seed)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true",
                    help=f"sizes {','.join(QUICK_SIZES)}, 12 + 6 + 6 episodes, 300 held-out configurations (for the test)")
    ap.add_argument("--out", default=str(HERE / "generalisation.md"))
    ap.add_argument("--json", default=str(HERE / "generalisation.json"), help="raw figures ('' for none)")
    a = ap.parse_args(argv)
    if a.quick:
        a.sizes, a.episodes, a.lattice_episodes, a.outside_episodes, a.lattice_test = (
            ",".join(QUICK_SIZES), 12, 6, 6, 300)
    sizes = parse_sizes(a.sizes)
    if a.seed in TUNING_SEEDS:
        raise SystemExit(f"generalisation: seed {a.seed} is a tuning seed ({TUNING_SEEDS}); reported figures use >= 1000")
    if min(a.episodes, a.lattice_episodes, a.outside_episodes, a.lattice_test) < 0:
        raise SystemExit("generalisation: episode and test counts must be >= 0")
    if a.episodes == 0:
        raise SystemExit("generalisation: --episodes must be > 0 (the reactive unseen figure is the curve)")
    t0 = time.perf_counter()
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    spec = load_spec(PRESET)
    world = spec.world.build()
    population = configurations.enumerate_all(world)
    excl_sizes = [s for s in dict.fromkeys([*DEFAULT_SIZES, *sizes]) if s != "all"]
    excluded = excluded_ids(world, excl_sizes)
    test = held_out(population, excluded, a.lattice_test, a.seed)
    log(f"lattice held-out: {len(test):,} configurations outside {len(excluded):,} sampled ones; solving them")
    test_opt = closedloop.optimal_outcomes(world, test, spec.angle_weight) if len(test) else None
    suites, lat_ids = physics_suites(world, a.seed, a.episodes, a.outside_episodes, a.lattice_episodes, excluded)
    log(f"physics: {len(suites):,} episodes per plan ({suites.suite.value_counts().to_dict()}), "
        f"{len(sizes) * len(VARIANTS)} plans, {a.workers} workers")
    builds, metrics = run_all(sizes, test, test_opt, suites, a.seed, a.workers, a.lattice_test, log)
    rows = collect(builds, metrics, sizes)
    for r in rows:
        r["transitions"] = builds[r["size"]]["transitions"]
    args = sys.argv[1:] if argv is None else list(argv)
    meta = {"command": "`python bench/generalisation.py" + "".join(f" {x}" for x in args) + "`", "seconds": time.perf_counter() - t0, "workers": a.workers,
            "lattice_test": int(len(test)), "seed": a.seed, "sample_seed": SAMPLE_SEED,
            "population": int(len(population)), "excluded": int(len(excluded)), "excluded_sizes": excl_sizes,
            "episodes": {"unseen": a.episodes, "lattice": a.lattice_episodes, "outside_map": a.outside_episodes}}
    text = report(rows, sizes, meta)
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    if a.json:
        raw = {"meta": meta, "sizes": sizes, "variants": list(VARIANTS),
               "held_out_lattice_ids": test.config_id.to_numpy().tolist(),
               "physics_lattice_ids": lat_ids.tolist(),
               "builds": {s: {k: v for k, v in b.items() if k != "variants"} | {
                   "variants": {v: {k: x for k, x in d.items() if k != "plan"} for v, d in b["variants"].items()}}
                   for s, b in builds.items()},
               "rows": jsonable_rows(rows)}
        Path(a.json).write_text(json.dumps(raw, indent=1, default=_json_default) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
