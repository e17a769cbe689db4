"""The stages after the dataset, whichever engine runs them: the plan set and its validation (no Prefect here).

:func:`pipeline.build_steps.build_stages` imports this module only for a build that makes plans;
the engines are :mod:`pipeline.build_steps`'s.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from rplan.physics.ablation import Variant
from rplan.physics.rungs import RUNGS
from rplan.store import artefact
from rplan.store.catalog import SUITES, SUMMARY, Catalog
from rplan.store.staging import building, clean_stale

from . import plan_stages, validation_stages
from .engines import Engine
from .data_dir import data_root
from .spec import Spec, load_spec

VALIDATION_STAGE_VERSION = "3"  # 2: the context policy runs the shared subset; 3: the reactive rung beside the default


def plan(spec: Spec, dataset_dir: str, root: str, log: Callable[..., None]) -> dict:
    return plan_stages.build_plan_set(spec, Path(dataset_dir), Path(root), log=log)


def prepare_validation(staging: str, suites_file: str | None, spec: Spec, suite: str | None) -> int:
    world = spec.world.build()
    vspec = spec.validation
    if suites_file:
        suites = validation_stages.user_suite(suites_file, world, vspec.physics_params, max_rows=vspec.max_episodes)
    else:
        suites = validation_stages.make_suites(vspec, world)
        if suite:
            suites = suites[suites.suite == suite].reset_index(drop=True)
            if suites.empty:
                raise ValueError(f"unknown suite {suite!r} (suites: lattice, unseen, outside_map, robustness)")
            suites["config_index"] = range(len(suites))
    validation_stages.prepare(Path(staging), suites)
    return int(len(suites))


def plan_stage(engine: Engine, spec: Spec, dataset_dir: str, root: str) -> dict:
    set_id = plan_stages.plan_set_id(spec, Path(dataset_dir).name)
    s = plan_stages.load_set(Path(root), set_id)
    if s is not None:
        engine.info("plans %s: reused (set %s, inputs unchanged)", s["default"][:12], set_id)
        return s
    s = engine.plan(spec, dataset_dir, root)
    engine.info("plans: %s", ", ".join(f"{k} {v[:12]}" for k, v in s["variants"].items()))
    return s


def validation_variants(spec: Spec, plan_set: dict, root_p: Path, ablation: bool) -> list[Variant]:
    """The ablation rungs (``ablation``), else the default plan, its context policy, the variants and
    the fair open loop."""
    vspec, plans = spec.validation, dict(plan_set["variants"])
    world = spec.world.build()
    cat = Catalog(root_p)
    plan_dir = plan_set.get("dir") or str(cat.plan_dir(plans[plan_stages.DEFAULT_VARIANT]))
    if ablation:
        return validation_stages.ablation_variants(plan_dir, world, spec.angle_weight)
    # the rungs of their own (Rung.default_build) on every episode first, the shared-subset ones last
    own = validation_stages.default_build_rungs(plan_dir, world, spec.angle_weight, vspec.open_loop)
    variants = [v for v in own if v.main]
    variants.append(Variant(plan_stages.DEFAULT_VARIANT, "plan", plan_dir, policy="filter", main=True))
    if vspec.context_policy:
        # a comparison like the variants: the seeded shared subset (variant_fraction), as the README says
        variants.append(Variant("context", "plan", plan_dir, policy="context", main=False))
    for name, pid in plans.items():
        if name != plan_stages.DEFAULT_VARIANT:
            variants.append(Variant(name, "plan", str(cat.plan_dir(pid)), policy="filter", main=False))
    return variants + [v for v in own if not v.main]


def _variant_plan_id(variant: Variant, plans: dict) -> str:
    """The plan a variant runs ("" for the oracle rungs, which use none)."""
    if variant.kind == "rung" and not variant.uses_plan:
        return ""
    return plans.get(variant.name, plans[plan_stages.DEFAULT_VARIANT])


def _validation_key(spec: Spec, plans: dict, suite: str | None, configs: str | None, ablation: bool) -> str:
    return artefact.content_hash({
        "plans": plans, "validation": spec.section("validation")["validation"], "world": spec.section("world")["world"],
        "suite": suite, "configs": artefact.file_hash(configs) if configs else None, "ablation": bool(ablation),
        "stage_version": VALIDATION_STAGE_VERSION, "code": artefact.code_version()})


def _reusable_run(engine: Engine, base: Path, key: str) -> dict | None:
    if not base.is_dir():
        return None
    for d in sorted(base.iterdir(), reverse=True):
        if artefact.is_complete(d) and artefact.read_manifest(d).get("key") == key:
            artefact.check(d)  # a damaged run fails naming the file, never reused
            engine.info("validation %s: reused (inputs unchanged)", d.name)
            return {"run_dir": str(d), **artefact.read_manifest(d)}
    return None


def validation_stage(engine: Engine, spec: Spec, plan_set: dict, root: str, runner_kind: str,
                     dask_address: str | None = None, suite: str | None = None, configs: str | None = None,
                     reuse: bool = True, out: str | None = None, ablation: bool | None = None) -> dict:
    """Validate the default plan, its context policy, the variants and the fair open loop; or, with
    ``ablation`` (default: the spec's ``validation.ablation``), every rung of the ablation ladder."""
    vspec = spec.validation
    ablation = vspec.ablation if ablation is None else bool(ablation)
    plans = dict(plan_set["variants"])
    key = _validation_key(spec, plans, suite, configs, ablation)
    base = Catalog(Path(root)).runs_dir(plan_set["default"])
    if reuse and out is None and (done := _reusable_run(engine, base, key)) is not None:
        return done
    clean_stale(base)
    run_id = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + "-" + key[:8]
    final = Path(out) if out else base / run_id
    if final.exists():
        raise ValueError(f"{final}: a validation run is already there (runs are never overwritten)")
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    t0 = time.perf_counter()
    variants = validation_variants(spec, plan_set, Path(root), ablation)
    with building(final) as staging:
        n = engine.prepare_validation(str(staging), configs, spec, suite)
        suites = pd.read_parquet(staging / SUITES)
        tasks = validation_stages.plan_tasks(suites, variants, vspec)
        traces = validation_stages.trace_sample(suites, vspec.trace_sample, vspec.seed)
        runs = sum(len(idx) for _, idx in tasks)
        kind = "processes" if runner_kind == "threads" and runs > vspec.inline_episodes else runner_kind
        engine.info("validation: %d episodes x %d variants in %d tasks%s", n, len(variants), len(tasks),
                    " (in this process)" if kind == "threads" else "")
        done = engine.validate_episodes(kind, vspec.workers, dask_address, str(staging), tasks, vspec, traces)
        plan_ids = {v.name: _variant_plan_id(v, plans) for v in variants}
        manifest = {"kind": "validation-run", "run_id": final.name, "key": key, "preset": spec.name,
                    "plan_id": plan_set["default"], "plan_set": plan_set.get("set_id"), "plan_ids": plan_ids,
                    "validation_spec": spec.section("validation")["validation"], "seed": vspec.seed,
                    "suite": suite, "configs": configs, "ablation": ablation, "spec_hash": spec.spec_hash(),
                    "code_version": artefact.code_version(), "started": started,
                    "episodes_run": int(sum(d["episodes"] for d in done)),
                    "seconds": round(time.perf_counter() - t0, 2)}
        extra = {"ablation": ablation, "rungs": [r.describe() for r in RUNGS] if ablation else None}
        out_dir = validation_stages.publish(staging, final, manifest, plan_ids, extra)
    engine.info("validation %s: written (%.1f s)", out_dir.name, time.perf_counter() - t0)
    return {"run_dir": str(out_dir), **artefact.read_manifest(out_dir)}


def validate(engine: Engine, plan: str, preset: str, spec: str | None, overrides: dict | None, suite: str | None,
             configs: str | None, out: str | None, data_dir: str | None, runner: str | None,
             ablation: bool | None) -> tuple[dict, dict]:
    """A new validation run of an existing plan: (the run's result, the default variant's suite metrics)."""
    root = data_root(data_dir)
    s = load_spec(spec or preset, overrides or {})
    plan_set = plan_stages.resolve_plan_set(root, plan, preset)
    result = validation_stage(engine, s, plan_set, str(root), runner or s.runner.kind, s.runner.address, suite=suite,
                              configs=configs, reuse=False, out=out, ablation=ablation)
    summ = json.loads((Path(result["run_dir"]) / SUMMARY).read_text())["variants"]
    main = (summ.get(plan_stages.DEFAULT_VARIANT) or summ.get("default") or {}).get("suites", {})
    return {"run_dir": result["run_dir"], "plan_id": plan_set["default"]}, main
