"""Episode configuration tables: their columns, per-row arenas, and user configuration files.

A table of episode configurations has one row per episode with the columns
:data:`CONFIG_COLUMNS` (start poses and goal), :data:`ARENA_COLUMNS` (the
walled arena, :func:`with_arenas`), :data:`PERTURBATION_COLUMNS` and
:data:`LABEL_COLUMNS` (see :mod:`rplan.physics.suites`, which draws them).
:func:`load_configs` reads and checks such a table from a user's CSV or
Parquet file.
"""

from __future__ import annotations

import csv
import os
from typing import Sequence

import numpy as np
import pandas as pd

from rplan.lattice.world import PAPER_CELL_PX, PAPER_MAP_BOUNDS
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.bounds import Bound
from rplan.physics.param_ranges import MAX_MASS_RATIO, ranges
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
    _check_ranges(df, column_ranges(params, map_bounds, room), fail)
    _check_kicks(df, params, fail)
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
            _check_fields(name, fail)
            df = pd.read_csv(name, index_col=False)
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


def _check_fields(name: str, fail) -> None:
    """Every row of a CSV file has exactly its header's fields (pandas would make extra leading ones the
    index, shifting the values under the wrong names; blank lines are skipped, as pandas skips them)."""
    with open(name, newline="", encoding="utf-8") as f:
        rows = csv.reader(f)
        header = next(rows, None)
        if header is None:
            return  # pandas names the empty file
        for line, row in enumerate(rows, start=2):
            if row and len(row) != len(header):
                fail(f"line {line}: {len(row)} fields, the header has {len(header)}")


def _is_bool(v) -> bool:
    return isinstance(v, bool | np.bool_)


def _check_numbers(df: pd.DataFrame, fail) -> None:
    """Numeric columns to float in place; no inf, NaN only where it means "none", unique config_index;
    a boolean (``True``) is not a number."""
    numeric = [c for c in df.columns if c not in LABEL_COLUMNS]
    for c in numeric:
        flags = (np.ones(len(df), bool) if pd.api.types.is_bool_dtype(df[c]) else
                 df[c].map(_is_bool).to_numpy(dtype=bool) if df[c].dtype == object else np.zeros(len(df), bool))
        if flags.any():
            i = int(np.flatnonzero(flags)[0])
            fail(f"column {c} row {i}: {df[c].iloc[i]} is a boolean, not a number")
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


#: Largest integer a float64 column holds exactly (``config_index`` is read as float).
MAX_EXACT_INT = 2**53


def column_ranges(params: PhysicsParams, map_bounds: Sequence[float] = MAP_BOUNDS,
                  room: float = ROOM) -> dict[str, Bound]:
    """The meaningful range of every numeric column of a configurations file (NaN is checked apart).

    Positions: the map grown by its larger side, the outside-map suite's reach (its arenas: by
    ``room`` more). Angles within one turn either way. Scales and noise: the ranges of the physics
    parameters they scale or override (:func:`rplan.physics.param_ranges.ranges`). Kick times inside the
    episode; the kick's size is checked per row (:func:`_check_kicks`).
    """
    b, pr = params.body, ranges(params)
    reach = max(map_bounds[2] - map_bounds[0], map_bounds[3] - map_bounds[1])
    why = "the map grown by its larger side (the outside-map suite's reach)"
    x = Bound(map_bounds[0] - reach, map_bounds[2] + reach, why, "px")
    y = Bound(map_bounds[1] - reach, map_bounds[3] + reach, why, "px")
    ax = Bound(x.lo - room, x.hi + room, why + " and the room around it", "px")
    ay = Bound(y.lo - room, y.hi + room, why + " and the room around it", "px")
    turn = Bound(-360.0, 360.0, "one turn either way", "deg")
    friction = min(pr["body"]["box_friction_force"].hi / b.box_friction_force if b.box_friction_force else np.inf,
                   pr["body"]["box_friction_torque"].hi / b.box_friction_torque if b.box_friction_torque else np.inf)
    return {
        "robot_x": x, "box_x": x, "goal_x": x, "robot_y": y, "box_y": y, "goal_y": y,
        "arena_xmin": ax, "arena_xmax": ax, "arena_ymin": ay, "arena_ymax": ay,
        "heading_deg": turn, "box_angle_deg": turn,
        "box_mass_scale": Bound(b.robot_mass / (MAX_MASS_RATIO * b.box_mass), MAX_MASS_RATIO * b.robot_mass / b.box_mass,
                                "the box's mass within two decades of the robot's (solver convergence)"),
        "friction_scale": Bound(0.0, friction, "the box's friction within what one physics step can hold"),
        "kick_t_s": Bound(0.0, params.limits.time_limit_s, "inside the episode (time_limit_s)", "s"),
        "noise_dist_px": pr["limits"]["noise_dist_px"], "noise_angle_deg": pr["limits"]["noise_angle_deg"],
        "config_index": Bound(0, MAX_EXACT_INT, "an integer float64 holds exactly"),
    }


def _check_ranges(df: pd.DataFrame, bounds: dict[str, Bound], fail) -> None:
    """Every value of a column with a range inside it (NaN, "none", passes: :func:`_check_numbers` ruled)."""
    for c, bound in bounds.items():
        if c not in df:
            continue
        vals = df[c].to_numpy(dtype=float)
        ok = np.isnan(vals) | np.array([bound.contains(v) for v in vals], dtype=bool)
        if not ok.all():
            i = int(np.flatnonzero(~ok)[0])
            fail(f"column {c} row {i}: {bound.refusal(float(vals[i]))}")


def _check_kicks(df: pd.DataFrame, params: PhysicsParams, fail) -> None:
    """A kick moves the box at most half its side in one physics step (no tunnelling through a wall)."""
    if "kick_ix" not in df and "kick_iy" not in df:
        return
    b = params.body
    size = np.hypot(df.get("kick_ix", 0.0), df.get("kick_iy", 0.0)).to_numpy(dtype=float)
    mass = b.box_mass * (df["box_mass_scale"].to_numpy(dtype=float) if "box_mass_scale" in df else 1.0)
    hi = 0.5 * b.box_side * mass / b.dt * np.ones(len(df))
    bad = size > hi
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        bound = Bound(0.0, float(hi[i]), "one physics step moves the box at most half its side", "mu px/s")
        fail(f"columns kick_ix, kick_iy row {i}: impulse {bound.refusal(float(size[i]))}")


def _check_starts(df: pd.DataFrame, params: PhysicsParams, fail) -> None:
    """Robot clear of the box; box not already within the success radius of its goal."""
    d = np.hypot(df["box_x"] - df["robot_x"], df["box_y"] - df["robot_y"]).to_numpy()
    if (d < params.body.contact_distance).any():
        i = int(np.flatnonzero(d < params.body.contact_distance)[0])
        fail(f"row {i}: robot and box overlap (centres {d[i]:.3g} px apart, need >= {params.body.contact_distance:.3g})")
    g = np.hypot(df["goal_x"] - df["box_x"], df["goal_y"] - df["box_y"]).to_numpy()
    if (g <= params.limits.tau).any():
        i = int(np.flatnonzero(g <= params.limits.tau)[0])
        fail(f"row {i}: box already on the goal ({g[i]:.3g} px apart, success radius tau = {params.limits.tau:.3g} px): "
             "a success at t = 0")
