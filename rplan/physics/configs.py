"""Episode configuration tables: their columns, per-row arenas, and user configuration files.

A table of episode configurations has one row per episode with the columns
:data:`CONFIG_COLUMNS` (start poses and goal), :data:`ARENA_COLUMNS` (the
walled arena, :func:`with_arenas`), :data:`PERTURBATION_COLUMNS` and
:data:`LABEL_COLUMNS` (see :mod:`rplan.physics.suites`, which draws them).
:func:`load_configs` reads and checks such a table from a user's CSV or
Parquet file.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np
import pandas as pd

from rplan.lattice.world import PAPER_CELL_PX, PAPER_MAP_BOUNDS
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.params import PhysicsParams

CELL = float(PAPER_CELL_PX)
#: The paper's 120 x 80 px map as (xmin, ymin, xmax, ymax).
MAP_BOUNDS = PAPER_MAP_BOUNDS
#: Default room around starts: the planner's margin of two lattice steps.
ROOM = 2 * CELL

CONFIG_COLUMNS = ("robot_x", "robot_y", "heading_deg", "box_x", "box_y", "goal_x", "goal_y")
ARENA_COLUMNS = ("arena_xmin", "arena_ymin", "arena_xmax", "arena_ymax")
PERTURBATION_COLUMNS = (
    "box_mass_scale",
    "friction_scale",
    "kick_t_s",
    "kick_ix",
    "kick_iy",
    "noise_dist_px",
    "noise_angle_deg",
)
LABEL_COLUMNS = ("suite", "subset")
OPTIONAL_COLUMNS = ARENA_COLUMNS + PERTURBATION_COLUMNS + LABEL_COLUMNS + ("box_angle_deg", "config_index")
SUITE_COLUMNS = CONFIG_COLUMNS + ARENA_COLUMNS + PERTURBATION_COLUMNS + LABEL_COLUMNS


# --------------------------------------------------------------------------
# Arenas
# --------------------------------------------------------------------------


def _row_arenas(configs: pd.DataFrame, map_bounds: Sequence[float], room: float) -> np.ndarray:
    """Per-row arenas ``(n, 4)``: map bounds grown to hold robot, box and goal + room."""
    x = configs[["robot_x", "box_x", "goal_x"]].to_numpy(dtype=float)
    y = configs[["robot_y", "box_y", "goal_y"]].to_numpy(dtype=float)
    xmin = np.minimum(x.min(axis=1), map_bounds[0]) - room
    ymin = np.minimum(y.min(axis=1), map_bounds[1]) - room
    xmax = np.maximum(x.max(axis=1), map_bounds[2]) + room
    ymax = np.maximum(y.max(axis=1), map_bounds[3]) + room
    return np.stack([xmin, ymin, xmax, ymax], axis=1)


def arena_for(
    configs: pd.DataFrame,
    map_bounds: Sequence[float] = MAP_BOUNDS,
    room: float = ROOM,
) -> tuple[float, float, float, float]:
    """The smallest arena holding the map and every start of ``configs``
    (robot, box and goal) with ``room`` px to manoeuvre on every side.

    With starts inside the map and the default room this is the planner's
    searched world (-40, -40, 160, 120). For one row, pass ``configs.iloc[[i]]``;
    :func:`with_arenas` does it for every row at once.
    """
    a = _row_arenas(configs, map_bounds, room)
    if len(a) == 0:
        xmin, ymin, xmax, ymax = map_bounds
        return (xmin - room, ymin - room, xmax + room, ymax + room)
    return (float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 2].max()), float(a[:, 3].max()))


def with_arenas(
    configs: pd.DataFrame,
    map_bounds: Sequence[float] = MAP_BOUNDS,
    room: float = ROOM,
) -> pd.DataFrame:
    """Copy of ``configs`` with per-row arena columns (each row: :func:`arena_for` of that row)."""
    out = configs.copy()
    a = _row_arenas(out, map_bounds, room)
    for j, c in enumerate(ARENA_COLUMNS):
        out[c] = a[:, j]
    return out


# --------------------------------------------------------------------------
# User configuration files
# --------------------------------------------------------------------------


#: Measured physics throughput: ~2,000 episodes per minute on 2 processes.
EPISODES_PER_MINUTE = 2_000
#: Columns where NaN means "none" (no kick, the physics parameters' noise).
NAN_OK_COLUMNS = ("kick_t_s", "noise_dist_px", "noise_angle_deg")


def load_configs(
    path: str | os.PathLike,
    map_bounds: Sequence[float] = MAP_BOUNDS,
    room: float = ROOM,
    params: PhysicsParams | None = None,
    max_rows: int | None = None,
    max_rows_key: str = "max_rows",
) -> pd.DataFrame:
    """Read a CSV (``.csv``) or Parquet (``.parquet``/``.pq``) file of episode configs.

    The file must have the seven :data:`CONFIG_COLUMNS` (px and degrees, as in
    the suites); optional columns are those of :data:`OPTIONAL_COLUMNS`, any
    other column is rejected (catches typos). Missing arena columns are filled
    per row by :func:`with_arenas`; ``suite``/``subset`` default to ``"user"``.
    Refused: more than ``max_rows`` rows (named ``max_rows_key`` in the
    message, with the estimated run time), inf anywhere, NaN outside
    :data:`NAN_OK_COLUMNS`, a box already within ``params.tau`` of its goal (a
    success at t = 0), a ``config_index`` that is not a unique integer >= 0.
    Any problem raises ``ValueError`` with one line naming the file and row.
    """
    params = params or PhysicsParams()
    name = os.fspath(path)

    def fail(msg: str) -> None:
        raise ValueError(f"{name}: {msg}".replace("\n", " "))

    df = _read_configs_file(name, fail)
    if max_rows is not None and len(df) > max_rows:
        fail(f"{len(df):,} rows (~{max(1, round(len(df) / EPISODES_PER_MINUTE)):,} min per plan variant at ~{EPISODES_PER_MINUTE:,} "
             f"episodes/min on 2 processes); limit is {max_rows:,} ({max_rows_key}; raise it to run more)")
    _check_numbers(df, fail)
    _check_starts(df, params, fail)
    if not all(c in df for c in ARENA_COLUMNS):
        df = with_arenas(df, map_bounds, room)
    for c, default in (("box_mass_scale", 1.0), ("friction_scale", 1.0), ("kick_t_s", np.nan),
                       ("kick_ix", 0.0), ("kick_iy", 0.0), ("noise_dist_px", np.nan),
                       ("noise_angle_deg", np.nan)):
        if c not in df:
            df[c] = default
    for c in LABEL_COLUMNS:
        if c not in df:
            df[c] = "user"
    for i in range(len(df)):
        try:
            EpisodeConfig.from_mapping(df.iloc[i]).validate(params)
        except ValueError as e:
            fail(f"row {i}: {e}")
    return df.reset_index(drop=True)


def _read_configs_file(name: str, fail) -> pd.DataFrame:
    """The file's table with known columns and at least one row (else ``fail``)."""
    if not os.path.isfile(name):
        fail("not a file" if os.path.exists(name) else "no such file")
    ext = os.path.splitext(name)[1].lower()
    try:
        if ext == ".csv":
            df = pd.read_csv(name)
        elif ext in (".parquet", ".pq"):
            df = pd.read_parquet(name)
        else:
            fail(f"unsupported file type {ext or '(none)'!r}; use .csv or .parquet")
    except ValueError as e:
        if str(e).startswith(name + ":"):
            raise
        fail(f"cannot read as {ext[1:]}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
    except Exception as e:  # parser, decoding, arrow errors
        first = str(e).splitlines()[0] if str(e) else ""
        fail(f"cannot read as {ext[1:]}: {type(e).__name__}: {first}")
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in CONFIG_COLUMNS if c not in df.columns]
    if missing:
        fail(f"missing column(s) {', '.join(missing)}; need {', '.join(CONFIG_COLUMNS)}")
    unknown = [c for c in df.columns if c not in CONFIG_COLUMNS and c not in OPTIONAL_COLUMNS]
    if unknown:
        fail(f"unknown column(s) {', '.join(unknown)}")
    if len(df) == 0:
        fail("no rows")
    return df


def _check_numbers(df: pd.DataFrame, fail) -> None:
    """Numeric columns to float in place; no inf, NaN only where it means "none", unique config_index."""
    numeric = [c for c in df.columns if c not in LABEL_COLUMNS]
    for c in numeric:
        col = pd.to_numeric(df[c], errors="coerce")
        bad = col.isna() & df[c].notna()
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            fail(f"column {c} row {i}: non-numeric value {df[c].iloc[i]!r}")
        df[c] = col.astype(float)
    for c in numeric:
        vals = df[c].to_numpy()
        bad = np.isinf(vals) if c in NAN_OK_COLUMNS else ~np.isfinite(vals)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            fail(f"column {c} row {i}: {'NaN/missing' if np.isnan(vals[i]) else 'infinite'} value")
    if "config_index" in df:
        ci = df["config_index"].to_numpy()
        bad = (ci < 0) | (ci != np.floor(ci))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            fail(f"column config_index row {i}: {ci[i]!r} is not an integer >= 0")
        dup = pd.Series(ci).duplicated().to_numpy()
        if dup.any():
            i = int(np.flatnonzero(dup)[0])
            first = int(np.flatnonzero(ci == ci[i])[0])
            fail(f"column config_index row {i}: duplicate {int(ci[i])} (first at row {first})")


def _check_starts(df: pd.DataFrame, params: PhysicsParams, fail) -> None:
    """Robot clear of the box; box not already within the success radius of its goal."""
    d = np.hypot(df["box_x"] - df["robot_x"], df["box_y"] - df["robot_y"]).to_numpy()
    if (d < params.contact_distance).any():
        i = int(np.flatnonzero(d < params.contact_distance)[0])
        fail(f"row {i}: robot and box overlap (centres {d[i]:.3g} px apart, need >= {params.contact_distance:.3g})")
    g = np.hypot(df["goal_x"] - df["box_x"], df["goal_y"] - df["box_y"]).to_numpy()
    if (g <= params.tau).any():
        i = int(np.flatnonzero(g <= params.tau)[0])
        fail(f"row {i}: box already on the goal ({g[i]:.3g} px apart, success radius tau = {params.tau:.3g} px): "
             "a success at t = 0")
