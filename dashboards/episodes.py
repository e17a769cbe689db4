"""The Validation and Episodes sections' data of one run: stats, heat map, the episodes to draw.

Traces are the files the run's manifest lists (``traces/<variant>/<config_index>.parquet``,
:attr:`rplan.store.manifests.ValidationManifest.traces`); each is one episode in the
columns :func:`rplan.physics.runs.run_chunk` records. Episodes are picked with a
fixed seed, so pages are deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import PurePosixPath

import numpy as np
import pandas as pd

from rplan.physics.configs import MAP_BOUNDS
from rplan.store.catalog import TRACES

from .common import HEAT_CELL_PX, MAX_FAILURE_EPISODES, MAX_SAMPLE_EPISODES, SEED, is_baseline, suite_rank, world_bounds
from .validation_runs import RunInfo, SuiteStat, load_metrics

TRACE_COLUMNS = ("t", "robot_x", "robot_y", "heading_deg", "box_x", "box_y", "behaviour", "sbm", "dbm", "distance")


@dataclass
class TracedEpisode:
    """One validation episode as the page draws it: its metrics row and its recorded trace."""

    key: str
    variant: str
    config_index: int
    suite: str
    subset: str
    success: bool
    failure: str
    time_s: float | None
    goal: tuple[float, float]
    arena: tuple[float, float, float, float]
    trace: pd.DataFrame  # TRACE_COLUMNS
    frames_total: int


@dataclass
class ValidationView:
    run: RunInfo
    metrics: pd.DataFrame
    variants: list[str]
    primary: str
    stats: list[SuiteStat]
    heat: dict | None
    episodes: list[TracedEpisode]
    failures_total: int
    failures_traced: int
    failures_shown: int
    untraced_failures: pd.DataFrame  # variant, config_index, suite, failure of failures not drawn
    errors: list[str] = field(default_factory=list)


def trace_index(run: RunInfo) -> dict[tuple[str, int], str]:
    """``{(variant, config_index): relative path}`` of every trace the manifest lists."""
    out = {}
    for rel in run.manifest.traces:
        p = PurePosixPath(rel)
        if len(p.parts) == 3 and p.parts[0] == TRACES and p.stem.isdigit():
            out[(p.parts[1], int(p.stem))] = rel
    return out


def _arena(t: pd.DataFrame, goal: tuple[float, float]) -> tuple[float, float, float, float]:
    a = world_bounds()
    xs = np.concatenate([t.robot_x, t.box_x, [goal[0]]])
    ys = np.concatenate([t.robot_y, t.box_y, [goal[1]]])
    if xs.min() < a[0] or xs.max() > a[2] or ys.min() < a[1] or ys.max() > a[3]:
        a = (min(a[0], xs.min() - 20), min(a[1], ys.min() - 20), max(a[2], xs.max() + 20), max(a[3], ys.max() + 20))
    return tuple(float(v) for v in a)


def load_episode(run: RunInfo, rel: str, row) -> TracedEpisode:
    t = pd.read_parquet(run.dir / rel, columns=list(TRACE_COLUMNS))
    # no plan behind an open-loop episode: its sbm and dbm (and a stop's behaviour) are null
    t[["behaviour", "sbm", "dbm"]] = t[["behaviour", "sbm", "dbm"]].fillna(-1).astype(np.int64)
    goal = (float(row.goal_x), float(row.goal_y))
    ts = float(row.time_s) if math.isfinite(row.time_s) else None
    key = f"{row.variant}:{row.suite}:{int(row.config_index)}"
    return TracedEpisode(key, row.variant, int(row.config_index), row.suite, row.subset, bool(row.success),
                         row.failure, ts, goal, _arena(t, goal), t, len(t))


def heat(m: pd.DataFrame, cell: float = HEAT_CELL_PX) -> dict | None:
    """Success rate over robot start positions, in ``cell`` px bins centred on lattice points."""
    x, y, s = m.robot_x.to_numpy(float), m.robot_y.to_numpy(float), m.success.to_numpy(bool)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return None
    x, y, s = x[ok], y[ok], s[ok]
    x0 = math.floor(min(x.min(), MAP_BOUNDS[0]) / cell - 0.5) * cell + cell / 2
    y0 = math.floor(min(y.min(), MAP_BOUNDS[1]) / cell - 0.5) * cell + cell / 2
    x1 = math.ceil(max(x.max(), MAP_BOUNDS[2]) / cell + 0.5) * cell - cell / 2
    y1 = math.ceil(max(y.max(), MAP_BOUNDS[3]) / cell + 0.5) * cell - cell / 2
    xe, ye = np.arange(x0, x1 + cell / 2, cell), np.arange(y0, y1 + cell / 2, cell)
    n, _, _ = np.histogram2d(x, y, bins=[xe, ye])
    k, _, _ = np.histogram2d(x, y, bins=[xe, ye], weights=s.astype(float))
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(n > 0, k / n, np.nan)
    return {"x_edges": xe, "y_edges": ye, "n": n.T, "rate": rate.T, "episodes": int(ok.sum())}


def _round_robin(rows: list, order: dict[str, int], limit: int) -> list:
    """Up to ``limit`` of ``rows`` (metrics rows), taken in turn from each (variant, suite), in display order."""
    rows = sorted(rows, key=lambda r: (order.get(r.variant, 99), suite_rank(r.suite), r.suite, r.config_index))
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r.variant, r.suite), []).append(r)
    queues, picked = list(groups.values()), []
    while len(picked) < limit and any(queues):
        for q in queues:
            if q and len(picked) < limit:
                picked.append(q.pop(0))
    keep = {id(r) for r in picked}
    return [r for r in rows if id(r) in keep]


def load_validation(run: RunInfo, max_failures: int = MAX_FAILURE_EPISODES, max_samples: int = MAX_SAMPLE_EPISODES,
                    seed: int = SEED) -> tuple[ValidationView | None, str | None]:
    m, err = load_metrics(run)
    if m is None:
        return None, err
    stats = run.stats()
    variants = list(dict.fromkeys([s.variant for s in stats] + sorted(m.variant.unique())))
    # the headline is the plan in charge (the reactive rung) where the run has it; else an ablation run's
    # default execution rung, any other run's first plan variant
    primary = "reactive" if "reactive" in variants else "default" if run.is_ablation and "default" in variants \
        else next((v for v in variants if not is_baseline(v)), variants[0])
    idx = trace_index(run)
    rows = list(m.itertuples(index=False))
    fails = [r for r in rows if not r.success]
    traced = [r for r in fails if (r.variant, r.config_index) in idx]
    shown = _round_robin(traced, {v: i for i, v in enumerate(variants)}, max_failures)
    succ = [r for r in rows if r.success and (r.variant, r.config_index) in idx]
    if len(succ) > max_samples:
        succ = [succ[i] for i in sorted(np.random.default_rng(seed).choice(len(succ), size=max_samples, replace=False))]
    episodes, errors = [], []
    for r in [*succ, *shown]:
        try:
            episodes.append(load_episode(run, idx[(r.variant, r.config_index)], r))
        except Exception as e:  # noqa: BLE001
            errors.append(f"trace of episode {r.variant}/{r.config_index}: {e}")
    drawn = {id(r) for r in shown}
    un = pd.DataFrame([{"variant": r.variant, "config_index": r.config_index, "suite": r.suite, "failure": r.failure,
                        "traced": (r.variant, r.config_index) in idx} for r in fails if id(r) not in drawn],
                      columns=["variant", "config_index", "suite", "failure", "traced"])
    return ValidationView(run, m, variants, primary, stats, heat(m[m.variant == primary]), episodes, len(fails),
                          len(traced), len(shown), un, errors), None
