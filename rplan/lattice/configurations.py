"""Initial configurations: robot pose, box and goal on the map lattice.

The population is every robot map point x 8 headings x box map point != robot
x goal map point != box (323,680 for the paper's 7 x 5 map). A spec may ask for
all of it, a seeded sample, or an explicit list from a CSV or Parquet file.
``config_id`` is the row's index in the full enumeration order (robot_i,
robot_j, heading, box_i, box_j, goal_i, goal_j, lexicographic), so a sample or
file keeps the ids that the same configuration has in the full population.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from rplan.lattice.world import N_HEADINGS, World

COLUMNS = ("robot_i", "robot_j", "heading", "box_i", "box_j", "goal_i", "goal_j")


def population_size(world: World) -> int:
    m = world.nx_map * world.ny_map
    return m * N_HEADINGS * (m - 1) * (m - 1)


def enumerate_all(world: World) -> pd.DataFrame:
    nx, ny = world.nx_map, world.ny_map
    grids = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(N_HEADINGS), np.arange(nx), np.arange(ny),
                        np.arange(nx), np.arange(ny), indexing="ij")
    cols = [g.ravel() for g in grids]
    ri, rj, k, bi, bj, gi, gj = cols
    keep = ~((ri == bi) & (rj == bj)) & ~((gi == bi) & (gj == bj))
    df = pd.DataFrame({c: v[keep].astype(np.int16) for c, v in zip(COLUMNS, cols)})
    df.insert(0, "config_id", np.arange(len(df), dtype=np.int64))
    return df


def enumerate_goal(world: World, goal_i: int, goal_j: int) -> pd.DataFrame:
    """The rows of :func:`enumerate_all` whose goal is ``(goal_i, goal_j)``, in ``config_id`` order,
    without building the whole population (a worker's share of a big map)."""
    nx, ny = world.nx_map, world.ny_map
    grids = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(N_HEADINGS), np.arange(nx), np.arange(ny),
                        indexing="ij")
    ri, rj, k, bi, bj = (g.ravel() for g in grids)
    keep = ~((ri == bi) & (rj == bj)) & ~((bi == goal_i) & (bj == goal_j))
    n = int(keep.sum())
    cols = (ri, rj, k, bi, bj, np.full(len(ri), goal_i), np.full(len(ri), goal_j))
    df = pd.DataFrame({c: v[keep].astype(np.int16) for c, v in zip(COLUMNS, cols)})
    df.insert(0, "config_id", config_ids(world, df) if n else np.zeros(0, np.int64))
    return df


def subsample(df: pd.DataFrame, n: int, rng: np.random.Generator) -> pd.DataFrame:
    """``min(n, len(df))`` rows drawn without replacement, kept in their order (the one seeded sampler)."""
    return df.iloc[np.sort(rng.choice(len(df), size=min(n, len(df)), replace=False))]


def sample(world: World, n: int, rng: np.random.Generator) -> pd.DataFrame:
    total = population_size(world)
    if not 0 < n <= total:
        raise ValueError(f"sample size {n} must be in 1..{total}")
    return subsample(enumerate_all(world), n, rng).reset_index(drop=True)


def read_file(world: World, path: str | Path) -> pd.DataFrame:
    """Read an explicit configuration list; one-line ``ValueError`` on any defect."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: configurations file not found")
    try:
        if path.suffix.lower() == ".parquet":
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path)
    except Exception as e:  # noqa: BLE001 - any parse failure is the user's file
        raise ValueError(f"{path}: cannot read configurations ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
    if df.empty:
        raise ValueError(f"{path}: no configurations")
    df = df[list(COLUMNS)]
    for c in COLUMNS:
        v = pd.to_numeric(df[c], errors="coerce")
        bad = v.isna() | (v != np.round(v))
        if bad.any():
            raise ValueError(f"{path}: column {c} row {int(np.flatnonzero(bad.to_numpy())[0])}: not an integer")
        df[c] = v.astype(np.int64)
    checks = [
        (~world.in_map(df.robot_i, df.robot_j), "robot outside the map lattice"),
        (~world.in_map(df.box_i, df.box_j), "box outside the map lattice"),
        (~world.in_map(df.goal_i, df.goal_j), "goal outside the map lattice"),
        ((df.heading < 0) | (df.heading >= N_HEADINGS), f"heading not in 0..{N_HEADINGS - 1}"),
        ((df.robot_i == df.box_i) & (df.robot_j == df.box_j), "robot on the box"),
        ((df.goal_i == df.box_i) & (df.goal_j == df.box_j), "box already on the goal"),
    ]
    for mask, why in checks:
        mask = np.asarray(mask)
        if mask.any():
            raise ValueError(f"{path}: row {int(np.flatnonzero(mask)[0])}: {why}")
    out = df.astype(np.int16)
    out.insert(0, "config_id", config_ids(world, out))
    if out.config_id.duplicated().any():
        raise ValueError(f"{path}: row {int(np.flatnonzero(out.config_id.duplicated().to_numpy())[0])}: duplicate configuration")
    return out.reset_index(drop=True)


def config_ids(world: World, df: pd.DataFrame) -> np.ndarray:
    """Index of each configuration in :func:`enumerate_all` order (vectorised)."""
    m = world.nx_map * world.ny_map
    r = df.robot_i.to_numpy(np.int64) * world.ny_map + df.robot_j.to_numpy(np.int64)
    b = df.box_i.to_numpy(np.int64) * world.ny_map + df.box_j.to_numpy(np.int64)
    g = df.goal_i.to_numpy(np.int64) * world.ny_map + df.goal_j.to_numpy(np.int64)
    k = df.heading.to_numpy(np.int64)
    b_rank = b - (b > r)  # box skips the robot's point
    g_rank = g - (g > b)  # goal skips the box's point
    return ((r * N_HEADINGS + k) * (m - 1) + b_rank) * (m - 1) + g_rank
