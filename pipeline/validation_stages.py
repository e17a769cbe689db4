"""Validation stages: suites, episode chunks over processes, the run artefact.

Every variant is an ablation rung (:mod:`rplan.physics.ablation`) with an
agent: a plan's variants run the ``default`` rung, the open-loop baseline the
fair ``open_loop`` rung; an ablation run (``ablation_variants``) runs every
rung on every episode with the default plan.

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

import copy
import time
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan import plan as planmod
from rplan.lattice.world import World
from rplan.physics import ablation, configs, rungs
from rplan.physics.ablation import Variant
from rplan.physics.metrics import summarise
from rplan.physics.oracle import LatticeOracle
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import run_chunk
from rplan.physics.suites import lattice_suite, outside_map_suite, robustness_suite, unseen_suite
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.plan_params import PolicyParams
from rplan.plan.context_policy import ContextPolicy
from rplan.store import artefact
from rplan.store.catalog import METRICS, SUITES, SUMMARY, TRACES, trace_file

from .spec import MAX_EPISODES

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


@lru_cache(maxsize=8)
def _policy_for(plan_dir: str, kind: str, online: bool):
    p = planmod.load_plan(plan_dir)
    if kind == "context":
        return ContextPolicy(policy_params=PolicyParams(online=online)).fit(p)
    return FilterPolicy(PolicyParams(online=online)).fit(p)


@lru_cache(maxsize=8)
def _plan_execution(plan_dir: str) -> dict:
    """The plan's own execution parameters (``params["execution"]``; none in an older plan)."""
    return dict(planmod.load_plan(plan_dir).params.get("execution") or {})


@lru_cache(maxsize=4)
def _oracle_for(world: tuple, angle_weight: float) -> LatticeOracle:
    """One :class:`LatticeOracle` per process and search world (its goal tables are cached)."""
    return LatticeOracle(World(*world), angle_weight)


def variant_agent(variant: Variant, vspec) -> tuple[Any, PhysicsParams]:
    """The agent and parameters of a variant: its ablation rung over the spec's physics, the plan's
    policy for plan rungs, the search world's oracle for the others."""
    r = rungs.rung(variant.rung)
    plan_execution = _plan_execution(variant.plan_dir) if r.plan_execution else None
    params = r.params(vspec.physics_params, plan_execution)
    if r.agent != "plan":
        if variant.world is None or variant.angle_weight is None:
            raise ValueError(f"variant {variant.name}: rung {r.name} needs a search world and angle_weight")
        return ablation.make_agent(r, oracle=_oracle_for(tuple(variant.world), float(variant.angle_weight))), params
    policy = _policy_for(variant.plan_dir, variant.policy, bool(vspec.online))
    if bool(vspec.online):
        policy = copy.deepcopy(policy)  # online learning must not leak across chunks
    return ablation.make_agent(r, policy), params


def stage_validate_chunk(staging: str | Path, variant: Variant, indices: list[int], vspec, world_cell: float,
                         trace_sample: list[int]) -> dict:
    """Run one chunk of episodes for one variant; results go to the staging dir."""
    t = time.perf_counter()
    staging = Path(staging)
    suites = pd.read_parquet(staging / SUITES)
    name = variant.name
    want = set(trace_sample)
    agent, params = variant_agent(variant, vspec)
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


def summarise_by_variant(metrics: pd.DataFrame) -> dict[str, Any]:
    """Per variant: per suite, plus per robustness subset."""
    out: dict[str, Any] = {}
    for v, m in metrics.groupby("variant", sort=True):
        out[v] = {"suites": summarise(m, by=("suite",)),
                  "subsets": summarise(m, by=("suite", "subset"))}
    return out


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
    order = {v: i for i, v in enumerate(plan_ids)}
    metrics["plan_id"] = metrics.variant.map(lambda v: plan_ids.get(v, ""))
    metrics = metrics.sort_values(["variant", "config_index"], key=lambda s: s.map(order) if s.name == "variant" else s,
                                  kind="stable").reset_index(drop=True)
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
