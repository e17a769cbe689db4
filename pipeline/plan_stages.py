"""Plan stages: back-tracking, consolidation (radius rule and scikit-learn
variants), the lattice closed-loop check, and the plan artefacts.

Layout::

    plans/<plan_id>/                 plan.json, filters.parquet, manifest.json (one per variant)
    plans/<default plan_id>/comparison.parquet    variants side by side (in the default plan)
    plans/sets/<set_id>.json         which plans one build made: preset, dataset, variants -> plan ids

``set_id`` hashes every input of these stages (dataset id, the spec's plan
section, angle weight, stage version): an unchanged nightly run finds it and
reuses the plans; a changed radius gives a new set from back-tracking on.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan import artefact, backtrack, closedloop, configurations, consolidation, dataset
from rplan import catalog
from rplan import plan as planmod
from rplan import policy as pol

from .spec import Spec

PLAN_STAGE_VERSION = "1"
DEFAULT_VARIANT = "radius"


def plan_set_key(spec: Spec, dataset_id: str) -> dict:
    return {"dataset_id": dataset_id, "plan": spec.section("plan")["plan"], "angle_weight": spec.angle_weight,
            "world": spec.section("world")["world"], "stage_version": PLAN_STAGE_VERSION}


def plan_set_id(spec: Spec, dataset_id: str) -> str:
    return artefact.content_hash(plan_set_key(spec, dataset_id))


def sets_dir(root: Path) -> Path:
    return root / "plans" / "sets"


def read_set(f: Path) -> dict:
    """A plan-set file, parsed and checked for shape; one-line ``ValueError`` naming it otherwise."""
    try:
        s = json.loads(f.read_text())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as e:
        raise ValueError(f"{f}: unreadable plan set ({_first_line(e)}; delete it to rebuild the plans)") from None
    ok = isinstance(s, dict) and isinstance(s.get("variants"), dict) and s.get("default") in s["variants"].values()
    if not ok or not all(isinstance(v, str) and v for v in s["variants"].values()):
        raise ValueError(f"{f}: not a plan set (needs 'variants' naming plan ids and a 'default' among them)")
    return s


def _first_line(e: Exception) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def load_set(root: Path, set_id: str) -> dict | None:
    """The plan set ``set_id`` if it can be reused, ``None`` if it must be built.

    A set with a plan directory gone is rebuilt (the missing plans only); a
    plan directory that is there but damaged (any file's size or SHA-256 off
    its manifest, extra or missing files, no manifest) is a one-line
    ``ValueError`` naming the file: it is never rebuilt over.
    """
    f = sets_dir(root) / f"{set_id}.json"
    if not f.is_file():
        return None
    s = read_set(f)
    dirs = [root / "plans" / pid for pid in s["variants"].values()]
    for d in dirs:
        if d.exists():
            artefact.check(d)
    return s if all(d.exists() for d in dirs) else None


def _variant_params(spec: Spec) -> dict[str, consolidation.ConsolidationParams]:
    base = consolidation.ConsolidationParams(**{"angle_weight": spec.angle_weight, **spec.plan.consolidation})
    out = {DEFAULT_VARIANT: base}
    for v in spec.plan.variants:
        out[v] = replace(base, method=v)
    return out


def _closed_loop_configs(spec: Spec) -> pd.DataFrame:
    world = spec.world.build()
    return configurations.enumerate_all(world)


def build_plan_set(spec: Spec, dataset_dir: Path, root: Path, log=print) -> dict:
    """Back-track, consolidate every variant, check closed loop, save plans and the set."""
    t0 = time.perf_counter()
    world = spec.world.build()
    dataset_id = dataset_dir.name
    set_id = plan_set_id(spec, dataset_id)
    tr = dataset.read_table(dataset_dir, "transitions")
    bt = backtrack.backtrack(tr, backtrack.BacktrackParams(**spec.plan.backtrack))
    del tr
    log(f"back-tracking: {bt.summary()['sbms']} SBMs, {len(bt.dbms()):,} DBMs ({bt.seconds:.1f} s)")
    before = bt.dbms()
    # States inside each behaviour run, offered to the run's DBM filter (see rplan.plan.make_plan).
    interior = bt.interior_states(world) if spec.plan.interior_states else None
    cl_params = closedloop.ClosedLoopParams(**spec.plan.closed_loop)
    cl_configs = _closed_loop_configs(spec)
    if cl_params.sample is not None and cl_params.sample < len(cl_configs):
        rng = np.random.default_rng(cl_params.seed)
        cl_configs = cl_configs.iloc[np.sort(rng.choice(len(cl_configs), size=cl_params.sample, replace=False))]
        cl_params = replace(cl_params, sample=None)
    optimal = closedloop.optimal_outcomes(world, cl_configs, spec.angle_weight)
    provenance = {"preset": spec.name, "spec": spec.model_dump(mode="json"), "spec_hash": spec.spec_hash(),
                  "dataset_id": dataset_id, "code_version": artefact.code_version(), "plan_set": set_id}
    plans: dict[str, planmod.Plan] = {}
    rows = []
    leader_counts = None
    for name, prm in _variant_params(spec).items():
        t = time.perf_counter()
        kw = {}
        if prm.method == "kmeans":
            if leader_counts is None:
                lc = consolidation.consolidate(before, replace(prm, method="leader"))
                leader_counts = {(int(r.sbm), int(r.behaviour_code)): int(r.clusters)
                                 for r in lc.group_seconds.itertuples(index=False)}
            kw["n_clusters"] = leader_counts
        use_interior = interior if prm.prototypes == "condensed" else None
        cons = consolidation.consolidate(before, prm, interior=use_interior, **kw)
        build_s = time.perf_counter() - t
        p = planmod.build_plan(bt, cons, {**provenance, "variant": name, "method": prm.method},
                               angle_weight=spec.angle_weight)
        p.params["interior_states"] = use_interior is not None
        p.summary["interior_states"] = int(0 if use_interior is None else len(use_interior))
        p._id = None
        plans[name] = p
        policies = {name: pol.FilterPolicy(pol.PolicyParams(**spec.plan.policy)).fit(p)}
        if name == DEFAULT_VARIANT:
            policies["context"] = pol.ContextPolicy(pol.ContextParams(**spec.plan.context),
                                                   pol.PolicyParams(**spec.plan.policy)).fit(p)
        for pname, policy in policies.items():
            res = closedloop.run(policy, world, cl_configs, cl_params, optimal=optimal).summary()
            rows.append({
                "variant": pname, "method": prm.method if pname != "context" else "leader+context",
                "plan_id": p.plan_id, "rho": prm.rho, "cap": prm.cap, "dbms": int(len(cons.dbms)),
                "filter_states": int(len(cons.prototypes)),
                "max_filter_diameter": float(cons.dbms.diameter.max()) if len(cons.dbms) else 0.0,
                "behaviour_purity": closedloop.behaviour_purity(policy, before),
                "build_s": round(build_s, 3), "closed_loop_n": res["configurations"],
                "closed_loop_success": res["success_rate"], "cost_ratio_mean": res["cost_ratio_mean"],
                "dead_ends": res["dead_ends"], "loops": res["loops"],
            })
        log(f"variant {name}: {len(cons.dbms):,} DBMs, closed-loop success {rows[-1]['closed_loop_success']:.4f}")
    comparison = pd.DataFrame(rows)
    plan_ids = {}
    for name, p in plans.items():
        final = root / "plans" / p.plan_id
        plan_ids[name] = p.plan_id
        if final.exists():  # the same plan from another set: reuse it once it checks out
            artefact.check(final)
            continue
        with artefact.building(final) as tmp:
            planmod.save_plan(p, tmp)
            if name == DEFAULT_VARIANT:
                pq.write_table(pa.Table.from_pandas(comparison, preserve_index=False), tmp / "comparison.parquet")
            artefact.publish(tmp, final, {"kind": "plan", "plan_id": p.plan_id, "variant": name,
                                          "preset": spec.name, "dataset_id": dataset_id, "plan_set": set_id,
                                          "code_version": artefact.code_version(),
                                          "rows": {"dbms": int(len(p.dbms)), "filter_states": int(len(p.prototypes))},
                                          "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    s = {"set_id": set_id, "preset": spec.name, "dataset_id": dataset_id, "default": plan_ids[DEFAULT_VARIANT],
         "variants": plan_ids, "key": plan_set_key(spec, dataset_id),
         "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "seconds": round(time.perf_counter() - t0, 2),
         "backtrack": planmod._jsonable(bt.summary()) if hasattr(planmod, "_jsonable") else {},
         "comparison": comparison.to_dict(orient="records")}
    sets_dir(root).mkdir(parents=True, exist_ok=True)
    artefact.write_json(sets_dir(root) / f"{set_id}.json", s)
    return s


def latest_set(root: Path, preset: str) -> dict | None:
    """The newest plan set of ``preset`` (:func:`rplan.catalog.latest_set`, shared with the dashboard)."""
    return catalog.latest_set(root, preset)


def resolve_plan_set(root: Path, ref: str, preset: str) -> dict:
    """A plan set from ``latest``, a plan id, a unique prefix or a plan directory.

    A single plan (not a whole set) validates as its own default variant. A
    plan directory outside ``root/plans`` is used where it is: the set's
    ``dir`` names it, ``default`` is its plan id. The plan is loaded (and so
    checked) here, before any work.
    """
    if ref == "latest":
        s = latest_set(root, preset)
        if s is None:
            raise ValueError(f"no plan of preset {preset!r} under {root / 'plans'} (run 'rplan build --spec {preset}')")
        return s
    d = resolve_plan_dir(root, ref)
    pid = planmod.load_plan(d).plan_id  # a damaged plan fails here, not in a worker
    if d.parent.resolve() != (root / "plans").resolve():
        m = artefact.read_manifest(d) if (d / artefact.MANIFEST).exists() else {}
        return {"set_id": None, "preset": m.get("preset", preset), "default": pid, "variants": {DEFAULT_VARIANT: pid},
                "dir": str(d.resolve())}
    m = artefact.read_manifest(d)
    sid = m.get("plan_set")
    s = load_set(root, sid) if sid else None
    if s is not None and s["default"] == d.name:
        return s
    return {"set_id": None, "preset": m.get("preset", preset), "default": d.name, "variants": {DEFAULT_VARIANT: d.name}}


def resolve_plan_dir(root: Path, ref: str) -> Path:
    """A plan directory from a path, a plan id or a unique prefix of one under ``root/plans``."""
    p = Path(ref)
    if p.is_dir():
        if not (p / planmod.PLAN_FILE).is_file():
            raise ValueError(f"{ref}: not a plan directory (no {planmod.PLAN_FILE})")
        return p
    if not ref or "/" in ref or "\\" in ref or ref.startswith("."):
        raise ValueError(f"{ref or repr(ref)}: no such plan directory")
    base = root / "plans"
    hits = [d for d in base.iterdir() if d.is_dir() and d.name.startswith(ref) and d.name != "sets"
            and not d.name.startswith(artefact.TMP_PREFIX)] if base.is_dir() else []
    if not hits:
        raise ValueError(f"unknown plan {ref!r} (no such directory, and no plan id under {base} starts with it)")
    if len(hits) > 1:
        raise ValueError(f"plan prefix {ref!r} is ambiguous ({len(hits)} plans match)")
    return hits[0]
