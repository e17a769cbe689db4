"""Small real artefacts for the dashboard's tests and its README screenshot.

* :func:`make_dataset` builds a transitions dataset with the pipeline's own
  stage functions (enumerate, search, extract, A* audit, publish), no Prefect.
* :func:`make_plan` back-tracks and consolidates it (:mod:`rplan.backtrack`,
  :mod:`rplan.consolidation`) and writes ``plans/<plan_id[:16]>/`` with
  :func:`rplan.plan.save_plan` (+ a ``manifest.json``).
* :func:`make_validation` replays the plan (a :class:`rplan.policy.FilterPolicy`)
  and the open-loop lattice plan in pymunk (:func:`rplan.validation.run_suite`)
  and writes ``validation/<plan_id>/<run_id>/`` in the assumed run format
  (``suites.parquet``, ``metrics.parquet``, ``summary.json``, ``manifest.json``,
  ``traces/<variant>/<config_index>.parquet``, as ``pipeline.validation_stages`` describes).

The validation writer is a stand-in until the pipeline's validation stage is
wired; the dashboard reads either (see :mod:`dashboards.data`).
"""

from __future__ import annotations

import json
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pandas as pd



def _iso(t: datetime) -> str:
    return t.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def make_dataset(root: Path, preset: str = "paper-sample", mode: str = "paper-sample", astar_audit: int = 20,
                 world: dict | None = None) -> Path:
    """A complete transitions dataset under ``root/transitions`` (reused if there)."""
    from pipeline import stages
    from pipeline.spec import Spec
    from rplan import artefact

    spec = Spec.model_validate({"name": preset, "configurations": {"mode": mode}, "world": world or {},
                                "search": {"astar_audit": astar_audit}})
    final = Path(root) / "transitions" / spec.dataset_id()
    if artefact.is_complete(final):
        return final
    t0 = time.perf_counter()
    with artefact.building(final) as st:
        chunks = stages.stage_enumerate(spec, st)
        searched = [stages.stage_search(spec, st, c) for c in chunks]
        extracted = [stages.stage_extract(spec, st, c) for c in chunks]
        audit = stages.stage_audit(spec, st)
        stages.stage_publish(spec, st, final, extracted, searched, audit, t0)
    return final


def build_real_plan(dataset_dir: Path, rho: float = 40.0, method: str = "leader"):
    """Back-track and consolidate a dataset with rplan's own code: a :class:`rplan.plan.Plan`."""
    from rplan import artefact, backtrack, consolidation, dataset
    from rplan import plan as planmod

    m = artefact.read_manifest(dataset_dir)
    tr = dataset.read_table(dataset_dir, "transitions")
    r = backtrack.backtrack(tr)
    aw = float(m.get("dataset_key", {}).get("angle_weight") or 20 / 45)
    cons = consolidation.consolidate(r.dbms(), consolidation.ConsolidationParams(rho=rho, angle_weight=aw,
                                                                                 method=method))
    prov = {"preset": m["spec"]["name"], "spec_hash": m.get("spec_hash"), "dataset_id": m["dataset_id"],
            "code_version": artefact.code_version(), "method": method}
    return planmod.build_plan(r, cons, prov, angle_weight=aw)


def make_plan(root: Path, dataset_dir: Path, created: datetime | None = None, rho: float = 40.0,
              method: str = "leader"):
    """Back-track + consolidate ``dataset_dir``, write ``plans/<plan_id[:16]>/``; returns ``(plan_dir, plan)``."""
    from rplan import artefact
    from rplan import plan as planmod

    plan = build_real_plan(dataset_dir, rho, method)
    final = Path(root) / "plans" / plan.plan_id[:16]
    if artefact.is_complete(final):
        return final, plan
    created = created or datetime.now(timezone.utc)
    with artefact.building(final) as st:
        planmod.save_plan(plan, st, created_at=_iso(created))
        artefact.publish(st, final, {"kind": "plan", "plan_id": plan.plan_id, "dataset_id": plan.provenance["dataset_id"],
                                     "spec": {"name": plan.provenance["preset"]},
                                     "code_version": artefact.code_version(), "created": _iso(created)})
    return final, plan


def _open_loop_policies(cf: pd.DataFrame, world=None):
    """The lattice optimum replayed open loop, for lattice-suite rows (None elsewhere)."""
    from rplan import search
    from rplan.simulation import OpenLoopPolicy
    from rplan.world import World

    world = world or World()
    cell = world.cell
    rows = []
    for pos, r in cf.iterrows():
        ok = all(abs(r[c] / cell - round(r[c] / cell)) < 1e-9 for c in ("robot_x", "robot_y", "box_x", "box_y",
                                                                        "goal_x", "goal_y"))
        if not ok or abs(r.heading_deg / 45 - round(r.heading_deg / 45)) > 1e-9:
            continue
        rows.append({"pos": pos, "robot_i": round(r.robot_x / cell), "robot_j": round(r.robot_y / cell),
                     "heading": round(r.heading_deg / 45) % 8, "box_i": round(r.box_x / cell),
                     "box_j": round(r.box_y / cell), "goal_i": round(r.goal_x / cell), "goal_j": round(r.goal_y / cell)})
    out = {}
    if not rows:
        return out
    lc = pd.DataFrame(rows)
    lc["config_id"] = np.arange(len(lc))
    for p in search.solve(world, lc):
        for n, cid in enumerate(p.config_ids):
            _, acts = p.path(n)
            r = lc.iloc[int(cid)]
            out[int(r.pos)] = OpenLoopPolicy(acts.tolist(), initial_heading_deg=float(r.heading) * 45.0)
    return out


def make_validation(root: Path, plan_dir: Path, plan, n_lattice: int = 6, n_unseen: int = 6, n_outside: int = 0,
                    seed: int = 0, open_loop: bool = True, started: datetime | None = None,
                    run_id: str | None = None, policy_kind: str = "filter") -> Path:
    """Simulate the plan (and the open-loop baseline on lattice rows); write one run."""
    from rplan import artefact, validation
    from rplan.policy import ContextPolicy, FilterPolicy
    from rplan.simulation import PhysicsParams

    rng = np.random.default_rng(seed)
    parts = [validation.lattice_suite(rng, n_lattice), validation.unseen_suite(rng, n_unseen)]
    if n_outside:
        parts.append(validation.outside_map_suite(rng, n_outside, n_outside))
    cf = pd.concat(parts, ignore_index=True)
    cf.insert(0, "config_index", np.arange(len(cf), dtype=np.int64))
    started = started or datetime.now(timezone.utc)
    t0 = time.perf_counter()
    pol = (ContextPolicy() if policy_kind == "context" else FilterPolicy()).fit(plan)
    m, traces = validation.run_suite(cf, pol, seed=seed, record_trace_for=True)
    m["variant"] = "radius"
    metrics = [m]
    all_traces = {("radius", k): v for k, v in traces.items()}
    if open_loop:
        ol = _open_loop_policies(cf)
        rows = []
        for pos, p in sorted(ol.items()):
            mm, tt = validation.run_chunk(cf, [pos], p, seed=seed, record_trace_for=True)
            rows.append(mm)
            all_traces.update({("open_loop", k): v for k, v in tt.items()})
        if rows:
            mo = pd.concat(rows, ignore_index=True)
            mo["variant"] = "open_loop"
            metrics.append(mo)
    met = pd.concat(metrics, ignore_index=True)
    finished = started + timedelta(seconds=max(1.0, time.perf_counter() - t0))
    run_id = run_id or artefact.content_hash({"plan": plan.plan_id, "seed": seed, "t": _iso(started)}, 12)
    final = Path(root) / "validation" / Path(plan_dir).name / run_id
    with artefact.building(final) as st:
        cf.to_parquet(st / "suites.parquet", index=False)
        met.to_parquet(st / "metrics.parquet", index=False)
        for (v, ci) in sorted(all_traces):
            row = met[(met.variant == v) & (met.config_index == ci)]
            if row.empty:
                continue
            # keep traces of every failure and of a few successes (as the validation stage does)
            if bool(row.success.iloc[0]) and ci % 3:
                continue
            d = st / "traces" / v
            d.mkdir(parents=True, exist_ok=True)
            all_traces[(v, ci)].to_parquet(d / f"{ci}.parquet", index=False)
        summary = {
            "run_id": run_id, "plan_id": plan.plan_id, "preset": plan.provenance.get("preset"),
            "spec": {"name": plan.provenance.get("preset"), "suites": {"lattice": n_lattice, "unseen": n_unseen,
                                                                        "outside_map": 2 * n_outside}},
            "seeds": {"suites": seed, "episodes": seed}, "code_version": artefact.code_version(),
            "started": _iso(started), "finished": _iso(finished),
            "physics": PhysicsParams().to_dict(),
            "variants": {v: validation.summarise(g) for v, g in met.groupby("variant")},
            "suites": validation.summarise(met[met.variant == "radius"]),
            "stand_in": True,
        }
        artefact.write_json(st / "summary.json", json.loads(json.dumps(summary, default=float)))
        artefact.publish(st, final, {"kind": "validation-run", "run_id": run_id, "plan_id": plan.plan_id,
                                     "created": _iso(finished), "stand_in": True})
    return final


def make_demo(root: Path, preset: str = "paper-sample", mode: str = "paper-sample", runs: int = 2,
              n_lattice: int = 6, n_unseen: int = 6, n_outside: int = 0, dataset_dir: Path | None = None,
              start: datetime | None = None) -> dict:
    """Dataset + plan + ``runs`` validation runs (a day apart, different seeds) under ``root``."""
    start = start or datetime(2026, 1, 1, 2, 0, tzinfo=timezone.utc)
    ds = dataset_dir or make_dataset(root, preset, mode)
    plan_dir, plan = make_plan(root, ds, created=start - timedelta(hours=1))
    out = {"dataset": ds, "plan": plan_dir, "runs": []}
    for i in range(runs):
        out["runs"].append(make_validation(root, plan_dir, plan, n_lattice, n_unseen, n_outside, seed=i,
                                           open_loop=(i == runs - 1), started=start + timedelta(days=i)))
    return out
