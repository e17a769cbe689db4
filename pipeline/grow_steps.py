"""The growth stage, whichever engine runs it (no Prefect here): a parent plan grown by a rule over
training episodes in physics, published as a new content-addressed plan.

``rplan grow`` (:mod:`pipeline.cli_grow`), the ``grow-plan`` flow (:mod:`pipeline.flows`) and a build
whose ``growth.enabled`` is set call :func:`pipeline.build_steps.grow_stages` with their engine: the
parent, a variant of a preset's plan set (``growth.parent``: ``radius``, or ``paper-sample:radius``
for the paper-size plan), its dataset and plans built first when missing (reused when there, as a
build does), then :func:`grow_stage`.
The grown plan is a new artefact ``plans/<plan_id>/`` (never written over): its filters hold the
added states with their origin columns (episode, tick, rule), its provenance and manifest name the
parent plan and the rule, and beside it are the learning curve and each training episode's outcome
(:data:`rplan.store.catalog.LEARNING_CURVE`, :data:`~rplan.store.catalog.TRAINING_EPISODES`). An
unchanged run (same parent, ``[growth]`` table and physics) finds the plan it made and reuses it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from rplan import plan as planmod
from rplan.physics import training
from rplan.plan.growth import growth_rule
from rplan.plan.plan_params import PolicyParams
from rplan.store import artefact, jsonio, staging
from rplan.store.catalog import LEARNING_CURVE, TRAINING_EPISODES, Catalog

from . import plan_pool
from .engines import Engine
from .spec import Spec

GROWTH_STAGE_VERSION = "1"
#: Spawn key of a growth run's generator (its seed is ``growth.seed``).
_RNG_STREAM = 4


def growth_key(spec: Spec, parent_id: str) -> dict:
    """Everything a grown plan depends on: the parent, the ``[growth]`` table (but ``enabled`` and
    ``workers``, which change nothing grown), the physics, the stage version."""
    g = spec.growth.model_dump(mode="json", exclude={"enabled", "workers"})
    return {"parent_plan_id": parent_id, "growth": g, "physics": spec.validation.physics,
            "policy": spec.plan.policy, "stage_version": GROWTH_STAGE_VERSION}


def _reusable(root: Path, key_id: str) -> str | None:
    for e in Catalog(root).plans():
        m = e.manifest
        if m is not None and getattr(m, "growth_key", None) == key_id:
            artefact.check(e.path)  # a damaged grown plan fails naming the file, never reused
            return m.plan_id
    return None


def grow_stage(engine: Engine, spec: Spec, root: str, parent_id: str, parent_preset: str) -> dict:
    """Grow the parent plan (:func:`pipeline.build_steps.parent_stage` built or found it; an unchanged
    run's grown plan is reused); the grown plan's id and files."""
    key_id = jsonio.content_hash(growth_key(spec, parent_id))
    done = _reusable(Path(root), key_id)
    if done is not None:
        engine.info("grown plan %s: reused (parent %s, inputs unchanged)", done[:12], parent_id[:12])
        return {"plan_id": done, "parent_plan_id": parent_id, "dir": str(Catalog(root).plan_dir(done)),
                "reused": True}
    out = engine.grow(spec, parent_id, parent_preset, root)
    engine.info("grown plan %s: %d states added to parent %s (%.0f training episodes/min)", out["plan_id"][:12],
                out["added_states"], parent_id[:12], out["episodes_per_min"])
    return out


def grow(spec: Spec, parent_id: str, parent_preset: str, root: str, log: Callable[..., None]) -> dict:
    """The unit of work both engines call: the training run and the new plan artefact."""
    g = spec.growth
    cat = Catalog(root)
    parent = planmod.load_plan(cat.plan_dir(parent_id))
    rule = growth_rule(g.rule).with_cap(g.cap)
    world = spec.world.build()
    bounds = (0.0, 0.0, float(world.width_px), float(world.height_px))
    configs = training.training_suite(g.suites, g.episodes, g.seed, bounds, float(world.cell))
    rng = np.random.default_rng([g.seed, _RNG_STREAM])
    workers = g.workers if rule.batched and g.batch > 1 else 1
    log("growth: %s over %d training episodes (%s, seed %d), parent %s, %d workers", g.rule, g.episodes,
        "+".join(g.suites), g.seed, parent_id[:12], workers)
    t0 = time.perf_counter()
    with plan_pool.variant_pool(workers) as pool:
        res = training.grow(parent, rule, configs, spec.validation.physics_params, rng,
                            PolicyParams(**spec.plan.policy), g.batch, g.block, workers, pool.map)
    seconds = time.perf_counter() - t0
    key = growth_key(spec, parent_id)
    grown = res.policy.to_plan(parent, provenance={"growth": {"rule": g.rule, "parent_preset": parent_preset,
                                                              "key": key}})
    info = {"parent_plan_id": parent_id, "growth_rule": g.rule, "growth_key": jsonio.content_hash(key),
            "training": {"episodes": int(len(res.episodes)), "successes": int(res.episodes.success.sum()),
                         "candidates": int(res.candidates), "seconds": round(seconds, 2),
                         "episodes_per_min": round(60 * len(res.episodes) / max(seconds, 1e-9), 1)}}
    final = publish(Path(root), spec, grown, res, info)
    return {"plan_id": grown.plan_id, "dir": str(final), "reused": False,
            "added_states": int(len(grown.prototypes) - len(parent.prototypes)),
            "episodes_per_min": info["training"]["episodes_per_min"], **info}


def publish(root: Path, spec: Spec, grown, res: training.GrowthResult, info: dict) -> Path:
    """The grown plan as a new plan artefact (an existing one of the same id is checked and kept)."""
    final = Catalog(root).plan_dir(grown.plan_id)
    if final.exists():
        artefact.check(final)
        return final
    with staging.building(final) as tmp:
        planmod.save_plan(grown, tmp)
        for name, df in ((LEARNING_CURVE, res.curve), (TRAINING_EPISODES, res.episodes)):
            pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp / name)
        artefact.publish(tmp, final, {
            "kind": "plan", "plan_id": grown.plan_id, "variant": f"grown-{info['growth_rule']}",
            "preset": spec.name, "dataset_id": grown.provenance.get("dataset_id"), "plan_set": None,
            "code_version": artefact.code_version(), **info,
            "rows": {"dbms": int(len(grown.dbms)), "filter_states": int(len(grown.prototypes)),
                     "added_states": int(grown.provenance.get("added_states", 0))},
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    return final
