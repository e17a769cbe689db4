"""The validation stage, whichever engine runs it (no Prefect here): suites, episode chunks over
processes, the run artefact, and the run's reuse rule. Imported only for a build that validates.

Every variant is an ablation rung over a plan (:class:`rplan.physics.ablation.Variant`, which makes
its agent and parameters): a plan's variants run the ``default`` rung, and the rungs a default build
runs of their own (``Rung.default_build``: the reactive rung, the fair open loop) run beside them; an
ablation run (``ablation_variants``) runs every rung on every episode with the default plan.

A validation run is ``<root>/validation/<plan_id>/<run_id>/`` with
``suites.parquet`` (every episode's configuration, seeds derivable from
``seed`` and ``config_index``), ``metrics.parquet`` (one row per episode and
variant, with per-episode decision provenance counts), ``summary.json`` (per
variant and suite: success with its 95% Wilson interval, times, path lengths,
failures by reason, decision provenance shares; spec, seeds, plan ids, code
version, start and end time; an ablation run also its ``rungs``), ``traces/<variant>/<config_index>.parquet`` for
a seeded sample of episodes and every failure, and ``manifest.json`` last.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan.lattice.world import World
from rplan.physics import configs, integrity, rungs
from rplan.physics.ablation import Variant
from rplan.physics.params import PhysicsParams
from rplan.physics.metrics import sort_metrics, summarise_by_variant
from rplan.physics.rungs import RUNGS
from rplan.physics.runs import run_chunk
from rplan.physics.suites import lattice_suite, outside_map_suite, robustness_suite, unseen_suite
from rplan.store import artefact, jsonio
from rplan.store.catalog import METRICS, SUITES, SUMMARY, TRACES, Catalog, trace_file
from rplan.store.set_files import DEFAULT_VARIANT
from rplan.store.staging import building, clean_stale

from .data_dir import data_root
from .engines import Engine
from .plan_steps import resolve_plan_set
from .spec import MAX_EPISODES, Spec, load_spec

WORK = "_work"


def make_suites(vspec, world: World) -> pd.DataFrame:
    """Every suite of the spec in one frame; ``config_index`` is the row position."""
    rng = np.random.default_rng(vspec.seed)
    bounds = (0.0, 0.0, float(world.width_px), float(world.height_px))
    parts = []
    if vspec.lattice > 0:
        parts.append(lattice_suite(rng, vspec.lattice, cell=world.cell, map_bounds=bounds))
    if vspec.unseen > 0:
        parts.append(unseen_suite(rng, vspec.unseen, map_bounds=bounds))
    if vspec.outside_map > 0:
        half = vspec.outside_map // 2
        parts.append(outside_map_suite(rng, vspec.outside_map - half, half, map_bounds=bounds))
    if vspec.robustness > 0:
        parts.append(robustness_suite(rng, vspec.robustness, map_bounds=bounds))
    if not parts:
        raise ValueError("validation: every suite size is 0")
    df = pd.concat(parts, ignore_index=True)
    df.insert(0, "config_index", np.arange(len(df), dtype=np.int64))
    return df


def user_suite(path: str | Path, world: World, params: PhysicsParams,
               max_rows: int = MAX_EPISODES) -> pd.DataFrame:
    """A ``--configs`` file as a suite; refused (one line naming file and row) before any episode runs."""
    bounds = (0.0, 0.0, float(world.width_px), float(world.height_px))
    df = configs.load_configs(path, bounds, 40.0, params, max_rows=max_rows, max_rows_key="validation.max_episodes")
    df = df.copy()
    df["suite"] = "user"
    if "subset" not in df:
        df["subset"] = "user"
    if "config_index" not in df:
        df.insert(0, "config_index", np.arange(len(df), dtype=np.int64))
    return df


def stage_validate_chunk(staging: str | Path, variant: Variant, indices: list[int], vspec,
                         trace_sample: list[int]) -> dict:
    """Run one chunk of episodes for one variant; results go to the staging dir."""
    t = time.perf_counter()
    staging = Path(staging)
    suites = pd.read_parquet(staging / SUITES)
    name = variant.name
    want = set(trace_sample)
    agent, params = variant.make(vspec.physics_params, online=bool(vspec.online))
    metrics, traces = run_chunk(suites, indices, agent, params, vspec.seed, record_trace_for=True)
    metrics.insert(0, "variant", name)
    failed = set(metrics.config_index[~metrics.success.astype(bool)].astype(int))
    kept = 0
    for ci, tr in traces.items():
        if ci in want or ci in failed:
            f = trace_file(staging, name, ci)
            f.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(pa.Table.from_pandas(tr.reset_index(drop=True), preserve_index=False), f)
            kept += 1
    (staging / WORK).mkdir(exist_ok=True)
    out = staging / WORK / f"metrics-{name}-{indices[0]:06d}.parquet"
    pq.write_table(pa.Table.from_pandas(metrics, preserve_index=False), out)
    return {"variant": name, "episodes": int(len(metrics)), "traces": kept, "seconds": time.perf_counter() - t}


def ablation_variants(plan_dir: str, world: World, angle_weight: float) -> list[Variant]:
    """One variant per rung of :data:`rplan.physics.rungs.RUNGS`, all on every episode."""
    return [Variant.of_rung(r, plan_dir, world, angle_weight) for r in rungs.RUNGS]


def default_build_rungs(plan_dir: str, world: World, angle_weight: float, open_loop: bool) -> list[Variant]:
    """The rungs a default build runs as variants of their own (``Rung.default_build``: on every episode
    or the shared subset); the open-loop agents only with ``open_loop``."""
    return [Variant.of_rung(r, plan_dir, world, angle_weight, main=r.default_build == "main")
            for r in rungs.RUNGS if r.default_build is not None and (open_loop or r.agent != "open_loop")]


def plan_tasks(suites: pd.DataFrame, variants: list[Variant], vspec) -> list[tuple[Variant, list[int]]]:
    """(variant, episode positions) chunks. Main variants run every episode;
    the others a seeded subset, the same one for each, so all compare on
    shared episodes."""
    n = len(suites)
    rng = np.random.default_rng([vspec.seed, 1])
    k = max(1, int(round(vspec.variant_fraction * n))) if n else 0
    shared = np.sort(rng.choice(n, size=min(k, n), replace=False)) if n else np.zeros(0, int)
    tasks = []
    for v in variants:
        pos = np.arange(n) if v.main else shared
        for i in range(0, len(pos), vspec.chunk_episodes):
            tasks.append((v, [int(x) for x in pos[i:i + vspec.chunk_episodes]]))
    return tasks


def trace_sample(suites: pd.DataFrame, n: int, seed: int) -> list[int]:
    if n == 0 or suites.empty:
        return []
    rng = np.random.default_rng([seed, 2])
    return sorted(int(x) for x in rng.choice(suites.config_index.to_numpy(), size=min(n, len(suites)), replace=False))


def prepare(staging: Path, suites: pd.DataFrame) -> None:
    staging.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pandas(suites, preserve_index=False), staging / SUITES)
    (staging / WORK).mkdir(exist_ok=True)


def publish(staging: Path, final: Path, manifest: dict, plan_ids: dict[str, str], extra: dict | None = None) -> Path:
    parts = sorted((staging / WORK).glob("metrics-*.parquet"))
    metrics = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True) if parts else pd.DataFrame()
    if metrics.empty:
        raise ValueError(f"{staging}: validation produced no episodes")
    metrics = metrics.astype({"success": bool, "kicked": bool})
    metrics["plan_id"] = metrics.variant.map(lambda v: plan_ids.get(v, ""))
    metrics = sort_metrics(metrics)
    suites = pd.read_parquet(staging / SUITES)
    cols = ["config_index", "robot_x", "robot_y", "heading_deg", "box_x", "box_y", "goal_x", "goal_y"]
    metrics = metrics.merge(suites[cols], on="config_index", how="left")
    pq.write_table(pa.Table.from_pandas(metrics, preserve_index=False), staging / METRICS)
    for p in (staging / WORK).glob("*"):
        p.unlink()
    (staging / WORK).rmdir()
    summary = summarise_by_variant(metrics)
    manifest = {**manifest, "rows": {"metrics": int(len(metrics)), "suites": int(len(suites))},
                "traces": sorted(str(p.relative_to(staging)) for p in (staging / TRACES).rglob("*.parquet"))
                if (staging / TRACES).is_dir() else [],
                "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    artefact.write_json(staging / SUMMARY, {"plan_ids": plan_ids, "variants": summary,
                                                   "spec": manifest.get("validation_spec"), "seed": manifest.get("seed"),
                                                   "code_version": manifest.get("code_version"),
                                                   "started": manifest.get("started"), "finished": manifest["finished"],
                                                   **(extra or {})})
    return artefact.publish(staging, final, manifest)


VALIDATION_STAGE_VERSION = "3"  # 2: the context policy runs the shared subset; 3: the reactive rung beside the default


def prepare_validation(staging: str, suites_file: str | None, spec: Spec, suite: str | None) -> int:
    world = spec.world.build()
    vspec = spec.validation
    if suites_file:
        suites = user_suite(suites_file, world, vspec.physics_params, max_rows=vspec.max_episodes)
    else:
        suites = make_suites(vspec, world)
        if suite:
            suites = suites[suites.suite == suite].reset_index(drop=True)
            if suites.empty:
                raise ValueError(f"unknown suite {suite!r} (suites: lattice, unseen, outside_map, robustness)")
            suites["config_index"] = range(len(suites))
    prepare(Path(staging), suites)
    return int(len(suites))


def validation_variants(spec: Spec, plan_set: dict, root_p: Path, ablation: bool) -> list[Variant]:
    """The ablation rungs (``ablation``), else the default plan, its context policy, the variants and
    the fair open loop."""
    vspec, plans = spec.validation, dict(plan_set["variants"])
    world = spec.world.build()
    cat = Catalog(root_p)
    plan_dir = plan_set.get("dir") or str(cat.plan_dir(plans[DEFAULT_VARIANT]))
    if ablation:
        return ablation_variants(plan_dir, world, spec.angle_weight)
    # the rungs of their own (Rung.default_build) on every episode first, the shared-subset ones last
    own = default_build_rungs(plan_dir, world, spec.angle_weight, vspec.open_loop)
    variants = [v for v in own if v.main]
    variants.append(Variant(DEFAULT_VARIANT, "plan", plan_dir, policy="filter", main=True))
    if vspec.context_policy:
        # a comparison like the variants: the seeded shared subset (variant_fraction), as the README says
        variants.append(Variant("context", "plan", plan_dir, policy="context", main=False))
    for name, pid in plans.items():
        if name != DEFAULT_VARIANT:
            variants.append(Variant(name, "plan", str(cat.plan_dir(pid)), policy="filter", main=False))
    return variants + [v for v in own if not v.main]


def _variant_plan_id(variant: Variant, plans: dict) -> str:
    """The plan a variant runs ("" for the oracle rungs, which use none)."""
    if variant.kind == "rung" and not variant.uses_plan:
        return ""
    return plans.get(variant.name, plans[DEFAULT_VARIANT])


def _validation_key(spec: Spec, plans: dict, suite: str | None, configs: str | None, ablation: bool) -> str:
    return jsonio.content_hash({
        "plans": plans, "validation": spec.section("validation")["validation"], "world": spec.section("world")["world"],
        "suite": suite, "configs": artefact.file_hash(configs) if configs else None, "ablation": bool(ablation),
        "stage_version": VALIDATION_STAGE_VERSION, "code": artefact.code_version()})


def _reusable_run(engine: Engine, base: Path, key: str) -> dict | None:
    if not base.is_dir():
        return None
    for d in sorted(base.iterdir(), reverse=True):
        if artefact.is_complete(d) and artefact.read_manifest(d).get("key") == key:
            integrity.check(d)  # a damaged run fails naming the file, never reused
            engine.info("validation %s: reused (inputs unchanged)", d.name)
            return {"run_dir": str(d), **artefact.read_manifest(d)}
    return None


def validation_stage(engine: Engine, spec: Spec, plan_set: dict, root: str, runner_kind: str, *args, reuse: bool = True,
                     out: str | None = None, **kw) -> dict:
    """:func:`validation_run`; builds that may reuse a run hold the plan's runs lock
    (:meth:`rplan.store.catalog.Catalog.runs_lock`) for it, so that of two at once the second reuses the
    first's run instead of publishing another with its key."""
    lock = Catalog(Path(root)).runs_lock(plan_set["default"])
    with artefact.exclusive(lock) if reuse and out is None else contextlib.nullcontext():
        return validation_run(engine, spec, plan_set, root, runner_kind, *args, reuse=reuse, out=out, **kw)


def validation_run(engine: Engine, spec: Spec, plan_set: dict, root: str, runner_kind: str,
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
        tasks = plan_tasks(suites, variants, vspec)
        traces = trace_sample(suites, vspec.trace_sample, vspec.seed)
        runs = sum(len(idx) for _, idx in tasks)
        # under the threads task runner a small run stays in this process; a larger one goes to worker processes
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
        out_dir = publish(staging, final, manifest, plan_ids, extra)
    engine.info("validation %s: written (%.1f s)", out_dir.name, time.perf_counter() - t0)
    return {"run_dir": str(out_dir), **artefact.read_manifest(out_dir)}


def validate(engine: Engine, plan: str, preset: str, spec: str | None, overrides: dict | None, suite: str | None,
             configs: str | None, out: str | None, data_dir: str | None, runner: str | None,
             ablation: bool | None) -> tuple[dict, dict]:
    """A new validation run of an existing plan: (the run's result, the default variant's suite metrics)."""
    root = data_root(data_dir)
    s = load_spec(spec or preset, overrides or {})
    plan_set = resolve_plan_set(root, plan, preset)
    result = validation_stage(engine, s, plan_set, str(root), runner or s.runner.kind, s.runner.address, suite=suite,
                              configs=configs, reuse=False, out=out, ablation=ablation)
    summ = json.loads((Path(result["run_dir"]) / SUMMARY).read_text())["variants"]
    main = (summ.get(DEFAULT_VARIANT) or summ.get("default") or {}).get("suites", {})
    return {"run_dir": result["run_dir"], "plan_id": plan_set["default"]}, main
