"""The plan stage, whichever engine runs it (no Prefect here): back-tracking, consolidation (radius
rule and scikit-learn variants), the lattice closed-loop check, and the plan artefacts.
:func:`pipeline.build_steps.build_stages` imports this module only for a build that makes plans.

Layout::

    plans/<plan_id>/                 plan.json, filters.parquet, manifest.json (one per variant)
    plans/<default plan_id>/comparison.parquet    variants side by side (in the default plan)
    plans/sets/<set_id>.json         which plans one build made: preset, dataset, variants -> plan ids

``set_id`` hashes every input of these stages (dataset id, the spec's plan
section, angle weight, stage version): an unchanged nightly run finds it and
reuses the plans; a changed radius gives a new set from back-tracking on.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan import plan as planmod
from rplan.lattice import configurations
from rplan.physics import integrity
from rplan.plan import backtrack_stream, closedloop
from rplan.plan import build as pbuild
from rplan.plan.io import resolve_plan_dir
from rplan.plan.plan_params import BacktrackParams, ClosedLoopParams, ConsolidationParams, ContextParams, PolicyParams
from rplan.store import artefact, jsonio, staging
from rplan.store.catalog import COMPARISON, Catalog, latest_set
from rplan.store.set_files import DEFAULT_VARIANT, read_plan_set

from . import plan_pool
from .engines import Engine
from .progress import progress
from .spec import Spec

PLAN_STAGE_VERSION = "3"  # 2: a plan carries its execution parameters (params["execution"]); 3: and its cell


def plan_set_key(spec: Spec, dataset_id: str) -> dict:
    return {"dataset_id": dataset_id, "plan": spec.section("plan")["plan"], "angle_weight": spec.angle_weight,
            "world": spec.section("world")["world"], "stage_version": PLAN_STAGE_VERSION}


def plan_set_id(spec: Spec, dataset_id: str) -> str:
    return jsonio.content_hash(plan_set_key(spec, dataset_id))


def load_set(root: Path, set_id: str) -> dict | None:
    """The plan set ``set_id`` if it can be reused, ``None`` if it must be built.

    A set with a plan directory gone is rebuilt (the missing plans only); a
    plan directory that is there but damaged (any file's size or SHA-256 off
    its manifest, extra or missing files, no manifest) is a one-line
    ``ValueError`` naming the file: it is never rebuilt over.
    """
    f = Catalog(root).set_file(set_id)
    if not f.is_file():
        return None
    s = read_plan_set(f)
    dirs = [Catalog(root).plan_dir(pid) for pid in s["variants"].values()]
    for d in dirs:
        if d.exists():
            integrity.check(d)
    return s if all(d.exists() for d in dirs) else None


def _closed_loop_configs(spec: Spec, world) -> tuple[ClosedLoopParams, pd.DataFrame]:
    """The variants' lattice closed loop: its parameters and a seeded sample of every configuration of the world."""
    cl_params = ClosedLoopParams(**spec.plan.closed_loop)
    configs = configurations.enumerate_all(world)
    if cl_params.sample is not None and cl_params.sample < len(configs):
        configs = configurations.subsample(configs, cl_params.sample, np.random.default_rng(cl_params.seed))
        cl_params = replace(cl_params, sample=None)
    return cl_params, configs


def _comparison(spec: Spec, world, optimal: pd.DataFrame | None = None) -> pbuild.Comparison:
    """How the variants are compared; ``optimal``: the sample's :func:`rplan.plan.closedloop.optimal_outcomes`
    if already known."""
    cl_params, configs = _closed_loop_configs(spec, world)
    if optimal is None:
        optimal = closedloop.optimal_outcomes(world, configs, spec.angle_weight)
    return pbuild.Comparison(world, configs, cl_params, optimal, PolicyParams(**spec.plan.policy),
                             ContextParams(**spec.plan.context))


def plan_provenance(spec: Spec, dataset_id: str, set_id: str) -> dict:
    """What a plan records of where it came from. Only the spec sections the plan depends on enter
    it (and so its id): a change to, say, the validation section gives the same plans."""
    return {"preset": spec.name, "spec": spec.section("world", "configurations", "search", "extract", "plan"),
            "dataset_id": dataset_id, "code_version": artefact.code_version(), "plan_set": set_id}


def _save_plan(root: Path, spec: Spec, name: str, p: planmod.Plan, set_id: str, dataset_id: str,
               comparison: pd.DataFrame | None) -> None:
    final = Catalog(root).plan_dir(p.plan_id)
    if final.exists():  # the same plan from another set: reuse it once it checks out
        integrity.check(final)
        return
    with staging.building(final) as tmp:
        planmod.save_plan(p, tmp)
        if comparison is not None:
            pq.write_table(pa.Table.from_pandas(comparison, preserve_index=False), tmp / COMPARISON)
        artefact.publish(tmp, final, {"kind": "plan", "plan_id": p.plan_id, "variant": name,
                                      "preset": spec.name, "dataset_id": dataset_id, "plan_set": set_id,
                                      "code_version": artefact.code_version(),
                                      "rows": {"dbms": int(len(p.dbms)), "filter_states": int(len(p.prototypes))},
                                      "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})


def build_plan_set(spec: Spec, dataset_dir: str | Path, root: str | Path, log=print) -> dict:
    """Back-track, consolidate every variant, compare them in closed loop, save the plans and the set.

    The variants run side by side on ``runner.workers`` processes (:mod:`pipeline.plan_pool`, started
    first so that they are ready after back-tracking); the plans are those of one after the other."""
    t0 = time.perf_counter()
    dataset_dir, root = Path(dataset_dir), Path(root)
    world = spec.world.build()
    dataset_id = dataset_dir.name
    set_id = plan_set_id(spec, dataset_id)
    with plan_pool.variant_pool(plan_pool.plan_workers(spec)) as pool:
        # the closed loop's optimal outcomes (dataset-independent) on a spawned process meanwhile
        optimal = pool.submit(closedloop.optimal_outcomes, world, _closed_loop_configs(spec, world)[1],
                              spec.angle_weight)
        # streamed by goal partition: the transitions table is never held whole (issue 12)
        bt = backtrack_stream.backtrack_dataset(dataset_dir, BacktrackParams(**spec.plan.backtrack))
        log(f"back-tracking: {bt.summary()['sbms']} SBMs, {len(bt.dbms()):,} DBMs ({bt.seconds:.1f} s)")
        # States inside each behaviour run, offered to the run's DBM filter (see rplan.plan.build.make_plan).
        interior = bt.interior_states(world) if spec.plan.interior_states else None
        base = ConsolidationParams(**{"angle_weight": spec.angle_weight, **spec.plan.consolidation})
        variants = pbuild.variant_params(base, spec.plan.variants, DEFAULT_VARIANT)
        cmp = _comparison(spec, world, optimal.result())
        with progress(len(variants), "plan variants (consolidation + closed loop)", unit="variants",
                              log=log) as advance:
            plans, comparison, seconds = pbuild.build_variants(
                bt, variants, DEFAULT_VARIANT, cmp, plan_provenance(spec, dataset_id, set_id), spec.angle_weight,
                interior, log, map_fn=lambda fn, items: pool.map(fn, items, on_done=advance),
                execution=spec.plan_execution)
    for name, p in plans.items():
        _save_plan(root, spec, name, p, set_id, dataset_id, comparison if name == DEFAULT_VARIANT else None)
    plan_ids = {name: p.plan_id for name, p in plans.items()}
    s = {"set_id": set_id, "preset": spec.name, "dataset_id": dataset_id, "default": plan_ids[DEFAULT_VARIANT],
         "variants": plan_ids, "key": plan_set_key(spec, dataset_id),
         "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "seconds": round(time.perf_counter() - t0, 2),
         "consolidation_seconds": seconds, "backtrack": planmod.jsonable(bt.summary()),
         "comparison": comparison.to_dict(orient="records")}
    f = Catalog(root).set_file(set_id)
    f.parent.mkdir(parents=True, exist_ok=True)
    artefact.write_sealed(f, s)
    return s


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
            raise ValueError(Catalog(root).no_set_message(preset))
        return s
    d = resolve_plan_dir(root, ref)
    pid = planmod.load_plan(d).plan_id  # a damaged plan fails here, not in a worker
    if d.parent.resolve() != Catalog(root).plans_root.resolve():
        m = artefact.read_manifest(d) if (d / artefact.MANIFEST).exists() else {}
        return {"set_id": None, "preset": m.get("preset", preset), "default": pid, "variants": {DEFAULT_VARIANT: pid},
                "dir": str(d.resolve())}
    m = artefact.read_manifest(d)
    sid = m.get("plan_set")
    s = load_set(root, sid) if sid else None
    if s is not None and s["default"] == d.name:
        return s
    return {"set_id": None, "preset": m.get("preset", preset), "default": d.name, "variants": {DEFAULT_VARIANT: d.name}}


def plan_stage(engine: Engine, spec: Spec, dataset_dir: str, root: str) -> dict:
    set_id = plan_set_id(spec, Path(dataset_dir).name)
    s = load_set(Path(root), set_id)
    if s is not None:
        engine.info("plans %s: reused (set %s, inputs unchanged)", s["default"][:12], set_id)
        return s
    s = engine.plan(spec, dataset_dir, root)
    engine.info("plans: %s", ", ".join(f"{k} {v[:12]}" for k, v in s["variants"].items()))
    return s
