"""Batch episode runs: :func:`run_chunk` / :func:`run_suite` over a frame of configurations.

Per-episode seeds derive from ``(seed, config_index)`` through
:class:`numpy.random.SeedSequence`, so a row's result does not depend on how
the frame is chunked or ordered.
"""

from __future__ import annotations

from typing import Any, Collection, Iterable

import numpy as np
import pandas as pd

from rplan.physics.agents import run_episode
from rplan.physics.bodies import EpisodeConfig, EpisodeResult
from rplan.physics.decisions import PROVENANCES
from rplan.physics.motion import MOTION_COLUMNS
from rplan.physics.params import PhysicsParams

#: Per-episode counts of each decision provenance (they add up to ``decisions``).
PROVENANCE_COLUMNS = tuple(f"prov_{p}" for p in PROVENANCES)
METRIC_COLUMNS = (
    "config_index",
    "suite",
    "subset",
    "success",
    "failure",
    "time_s",
    "final_distance",
    "best_distance",
    "initial_distance",
    "robot_path_px",
    "box_path_px",
    "switches",
    "ticks",
    "kicked",
    "decisions",
    "blocked",
    *PROVENANCE_COLUMNS,
    *MOTION_COLUMNS,
)


# --------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------


def episode_seed(seed: int, config_index: int) -> np.random.SeedSequence:
    """The per-episode seed sequence: child ``config_index`` of ``SeedSequence(seed)``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(config_index),))


def _config_indices(configs: pd.DataFrame) -> np.ndarray:
    if "config_index" in configs:
        idx = configs["config_index"].to_numpy()
        if len(np.unique(idx)) != len(idx):
            raise ValueError("config_index column has duplicates")
        return idx.astype(np.int64)
    return np.arange(len(configs), dtype=np.int64)


def _trace_wanted(record_trace_for: Any, config_index: int) -> bool:
    if record_trace_for is True or record_trace_for == "all":
        return True
    if not record_trace_for:
        return False
    return config_index in record_trace_for


def run_chunk(
    configs: pd.DataFrame,
    indices: Iterable[int],
    policy: Any,
    params: PhysicsParams | None = None,
    seed: int = 0,
    record_trace_for: Collection[int] | bool = (),
) -> tuple[pd.DataFrame, dict[int, pd.DataFrame]]:
    """Run the rows at positions ``indices`` of ``configs`` (in that order).

    ``config_index`` is the frame's ``config_index`` column if present, else
    the row position. The episode rng is ``default_rng(episode_seed(seed,
    config_index))``. ``record_trace_for``: config indices whose traces to
    keep (``True`` for all). Returns the metrics rows of these episodes and
    ``{config_index: trace}``. ``policy``: any policy of
    :class:`rplan.physics.agents.PolicyAgent`, or an agent (``reset``, ``act``;
    reset at each episode). Safe to call in worker processes (pickle the
    policy, params and frame); concatenating chunk results equals
    :func:`run_suite`.
    """
    params = params or PhysicsParams()
    cidx = _config_indices(configs)
    has_suite = "suite" in configs
    has_subset = "subset" in configs
    rows = []
    traces: dict[int, pd.DataFrame] = {}
    for pos in indices:
        pos = int(pos)
        row = configs.iloc[pos]
        ci = int(cidx[pos])
        rng = np.random.default_rng(episode_seed(seed, ci))
        want = _trace_wanted(record_trace_for, ci)
        res: EpisodeResult = run_episode(EpisodeConfig.from_mapping(row), policy, params, rng, record_trace=want)
        rec = res.to_record()
        rec["config_index"] = ci
        rec["suite"] = row["suite"] if has_suite else ""
        rec["subset"] = row["subset"] if has_subset else ""
        rows.append(rec)
        if want and res.trace is not None:
            traces[ci] = res.trace
    metrics = pd.DataFrame(rows, columns=list(METRIC_COLUMNS))
    metrics = metrics.astype(
        {"config_index": np.int64, "success": bool, "kicked": bool, "switches": np.int64, "ticks": np.int64,
         "decisions": np.int64, "blocked": np.int64, **dict.fromkeys(PROVENANCE_COLUMNS, np.int64),
         **{c: (float if c.startswith(("ticks_", "dist_")) else np.int64) for c in MOTION_COLUMNS}}
    )
    return metrics, traces


def run_suite(
    configs: pd.DataFrame,
    policy: Any,
    params: PhysicsParams | None = None,
    seed: int = 0,
    record_trace_for: Collection[int] | bool = (),
) -> tuple[pd.DataFrame, dict[int, pd.DataFrame]]:
    """Run every row of ``configs`` in order: :func:`run_chunk` over all rows."""
    return run_chunk(configs, range(len(configs)), policy, params, seed, record_trace_for)
