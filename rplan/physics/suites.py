"""Validation suites, batch episode runs and metrics for the pymunk world.

Suites (pure functions of a ``numpy.random.Generator``) return DataFrames of
episode configurations, one row per episode, with the columns

* :data:`CONFIG_COLUMNS` -- ``robot_x, robot_y, heading_deg, box_x, box_y,
  goal_x, goal_y`` (px; heading in degrees, 0 along +x, counter-clockwise,
  wrapped to (-180, 180]);
* :data:`ARENA_COLUMNS` -- the walled arena of the episode;
* :data:`PERTURBATION_COLUMNS` -- ``box_mass_scale, friction_scale`` (1 = none),
  ``kick_t_s, kick_ix, kick_iy`` (NaN time = no kick), ``noise_dist_px,
  noise_angle_deg`` (NaN = the physics parameters' noise);
* ``suite`` and ``subset`` labels.

``run_suite`` / ``run_chunk`` (:mod:`rplan.physics.runs`) simulate rows with
per-episode seeds derived from ``(seed, config_index)`` through
:class:`numpy.random.SeedSequence`, so a row's result does not depend on how
the frame is chunked or ordered; ``summarise`` (:mod:`rplan.physics.metrics`)
summarises their metrics. Both are re-exported here.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np
import pandas as pd

from rplan.lattice.cspace import wrap_deg
from rplan.lattice.world import PAPER_CELL_PX, PAPER_MAP_BOUNDS
from rplan.physics.metrics import summarise, wilson_interval
from rplan.physics.runs import METRIC_COLUMNS, episode_seed, run_chunk, run_suite
from rplan.physics.world import EpisodeConfig, PhysicsParams

__all__ = ["ARENA_COLUMNS", "CONFIG_COLUMNS", "MAP_BOUNDS", "METRIC_COLUMNS", "MIN_BOX_GOAL", "MIN_ROBOT_BOX",
           "SUITE_COLUMNS", "arena_for", "episode_seed", "lattice_suite", "load_configs",
           "outside_map_suite", "robustness_suite", "run_chunk", "run_suite", "summarise", "unseen_suite",
           "wilson_interval", "with_arenas"]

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

#: Minimum start separations of the continuous suites (px). Robot-box: one
#: cell, the lattice minimum, and above the contact distance 7 + 16/sqrt(2) =
#: 18.3 px of the default geometry. Box-goal: one cell, the lattice minimum, so
#: no episode starts next to success (tau = 5).
MIN_ROBOT_BOX = CELL
MIN_BOX_GOAL = CELL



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
# Suites
# --------------------------------------------------------------------------


def _finish(df: pd.DataFrame, suite: str, map_bounds: Sequence[float], room: float) -> pd.DataFrame:
    df = df.copy()
    df["heading_deg"] = wrap_deg(df["heading_deg"].to_numpy(dtype=float)) + 0.0
    for c, default in (("box_mass_scale", 1.0), ("friction_scale", 1.0), ("kick_t_s", np.nan),
                       ("kick_ix", 0.0), ("kick_iy", 0.0), ("noise_dist_px", np.nan),
                       ("noise_angle_deg", np.nan)):
        df[c] = df[c].fillna(default) if c in df else default
    df = with_arenas(df, map_bounds, room)
    df["suite"] = suite
    if "subset" not in df:
        df["subset"] = suite
    for c in SUITE_COLUMNS:
        if c not in ("suite", "subset"):
            df[c] = df[c].astype(float)
    return df[list(SUITE_COLUMNS)].reset_index(drop=True)


def lattice_suite(
    rng: np.random.Generator,
    n: int = 200,
    cell: float = CELL,
    map_bounds: Sequence[float] = MAP_BOUNDS,
    room: float = ROOM,
) -> pd.DataFrame:
    """``n`` distinct paper lattice configurations drawn without replacement.

    Robot on a map lattice point with heading ``k * 45`` deg, box on a map
    point other than the robot's, goal on a map point other than the box's
    (the goal may coincide with the robot's start). With the default map:
    35 points, 35 * 8 * 34 * 34 = 323,680 configurations.
    """
    nx = int(round((map_bounds[2] - map_bounds[0]) / cell)) + 1
    ny = int(round((map_bounds[3] - map_bounds[1]) / cell)) + 1
    m = nx * ny
    total = m * 8 * (m - 1) * (m - 1)
    if not 0 <= n <= total:
        raise ValueError(f"lattice_suite: n must be in [0, {total}], got {n}")
    code = rng.choice(total, size=n, replace=False) if n else np.zeros(0, dtype=np.int64)
    code = np.asarray(code, dtype=np.int64)
    code, g = np.divmod(code, m - 1)
    code, b = np.divmod(code, m - 1)
    code, k = np.divmod(code, 8)
    r = code
    b = b + (b >= r)  # skip the robot's point
    g = g + (g >= b)  # skip the box's point
    px = lambda p: map_bounds[0] + (p // ny) * cell  # noqa: E731
    py = lambda p: map_bounds[1] + (p % ny) * cell  # noqa: E731
    df = pd.DataFrame(
        {
            "robot_x": px(r), "robot_y": py(r), "heading_deg": k * 45.0,
            "box_x": px(b), "box_y": py(b), "goal_x": px(g), "goal_y": py(g),
        }
    )
    return _finish(df, "lattice", map_bounds, room)


def _uniform_in(rng: np.random.Generator, n: int, bounds: Sequence[float]) -> np.ndarray:
    lo = np.array([bounds[0], bounds[1]])
    hi = np.array([bounds[2], bounds[3]])
    return lo + (hi - lo) * rng.random((n, 2))


def _sample_outside(rng: np.random.Generator, n: int, map_bounds: Sequence[float], reach: float) -> np.ndarray:
    """Uniform points in the map grown by ``reach``, excluding the map itself."""
    out = np.zeros((0, 2))
    big = (map_bounds[0] - reach, map_bounds[1] - reach, map_bounds[2] + reach, map_bounds[3] + reach)
    while len(out) < n:
        p = _uniform_in(rng, 2 * (n - len(out)) + 8, big)
        inside = ((p[:, 0] >= map_bounds[0]) & (p[:, 0] <= map_bounds[2])
                  & (p[:, 1] >= map_bounds[1]) & (p[:, 1] <= map_bounds[3]))
        out = np.concatenate([out, p[~inside]])
    return out[:n]


def _continuous(
    rng: np.random.Generator,
    n: int,
    map_bounds: Sequence[float],
    robot_outside: bool = False,
    box_outside: bool = False,
    reach: float = 0.0,
) -> pd.DataFrame:
    """Rejection-sample continuous configurations with the minimum separations."""
    rows: list[np.ndarray] = []
    have = 0
    while have < n:
        m = 2 * (n - have) + 8
        robot = _sample_outside(rng, m, map_bounds, reach) if robot_outside else _uniform_in(rng, m, map_bounds)
        box = _sample_outside(rng, m, map_bounds, reach) if box_outside else _uniform_in(rng, m, map_bounds)
        goal = _uniform_in(rng, m, map_bounds)
        heading = rng.uniform(-180.0, 180.0, m)
        ok = (np.hypot(*(box - robot).T) >= MIN_ROBOT_BOX) & (np.hypot(*(goal - box).T) >= MIN_BOX_GOAL)
        block = np.column_stack([robot, heading, box, goal])[ok]
        rows.append(block)
        have += len(block)
    a = np.concatenate(rows)[:n]
    return pd.DataFrame(a, columns=list(CONFIG_COLUMNS))


def unseen_suite(
    rng: np.random.Generator,
    n: int = 200,
    map_bounds: Sequence[float] = MAP_BOUNDS,
    room: float = ROOM,
) -> pd.DataFrame:
    """Continuous configurations inside the map, off the lattice.

    Robot, box and goal uniform in the map rectangle, heading uniform in
    (-180, 180]; rejection keeps robot-box >= :data:`MIN_ROBOT_BOX` and
    box-goal >= :data:`MIN_BOX_GOAL` (20 px each). Arena: the searched world.
    """
    df = _continuous(rng, n, map_bounds)
    return _finish(df, "unseen", map_bounds, room)


def outside_map_suite(
    rng: np.random.Generator,
    n_robot: int = 100,
    n_robot_box: int = 100,
    map_bounds: Sequence[float] = MAP_BOUNDS,
    reach: float | None = None,
    room: float = ROOM,
) -> pd.DataFrame:
    """Starts beyond the map (the paper's figure 7 a, b).

    Subset ``robot_outside``: the robot starts uniformly in the map grown by
    ``reach`` (default one map width, 120 px, on every side) but outside the
    map; box and goal inside the map. Subset ``robot_box_outside``: robot and
    box both outside, goal inside. Continuous headings, the same minimum
    separations as :func:`unseen_suite`. Each row's arena holds the map and
    its starts with ``room`` px to spare.
    """
    if reach is None:
        reach = map_bounds[2] - map_bounds[0]
    a = _continuous(rng, n_robot, map_bounds, robot_outside=True, reach=reach)
    a["subset"] = "robot_outside"
    b = _continuous(rng, n_robot_box, map_bounds, robot_outside=True, box_outside=True, reach=reach)
    b["subset"] = "robot_box_outside"
    return _finish(pd.concat([a, b], ignore_index=True), "outside_map", map_bounds, room)


#: (distance std px, angle std deg) of the robustness suite's noise subsets.
NOISE_LEVELS = ((1.0, 2.0), (2.0, 5.0), (4.0, 10.0))


def robustness_suite(
    rng: np.random.Generator,
    n_per_subset: int = 50,
    noise_levels: Sequence[tuple[float, float]] = NOISE_LEVELS,
    scale_range: tuple[float, float] = (0.5, 2.0),
    kick_time_range: tuple[float, float] = (1.0, 15.0),
    kick_impulse_range: tuple[float, float] = (100.0, 400.0),
    map_bounds: Sequence[float] = MAP_BOUNDS,
    room: float = ROOM,
) -> pd.DataFrame:
    """Perturbed versions of unseen-style configurations, one perturbation per subset.

    * ``noise_<d>px_<a>deg``: Gaussian sensor noise at each level of ``noise_levels``;
    * ``mass``: box mass scaled log-uniformly over ``scale_range`` (inertia only);
    * ``friction``: box ground friction (force and torque) scaled log-uniformly
      over ``scale_range``;
    * ``kick``: an impulse of uniform direction and magnitude in
      ``kick_impulse_range`` (mu px/s; with the default 2 mu box a velocity
      jump of 50-200 px/s, a free slide of ~3-40 px) at a time uniform in
      ``kick_time_range`` s. An episode that ends before its kick time is not
      kicked (the metrics' ``kicked`` column says so).
    """
    parts = []
    for sd, sa in noise_levels:
        df = _continuous(rng, n_per_subset, map_bounds)
        df["noise_dist_px"] = float(sd)
        df["noise_angle_deg"] = float(sa)
        df["subset"] = f"noise_{sd:g}px_{sa:g}deg"
        parts.append(df)
    lo, hi = np.log(scale_range[0]), np.log(scale_range[1])
    df = _continuous(rng, n_per_subset, map_bounds)
    df["box_mass_scale"] = np.exp(rng.uniform(lo, hi, n_per_subset))
    df["subset"] = "mass"
    parts.append(df)
    df = _continuous(rng, n_per_subset, map_bounds)
    df["friction_scale"] = np.exp(rng.uniform(lo, hi, n_per_subset))
    df["subset"] = "friction"
    parts.append(df)
    df = _continuous(rng, n_per_subset, map_bounds)
    df["kick_t_s"] = rng.uniform(*kick_time_range, n_per_subset)
    mag = rng.uniform(*kick_impulse_range, n_per_subset)
    ang = rng.uniform(0.0, 2.0 * np.pi, n_per_subset)
    df["kick_ix"] = mag * np.cos(ang)
    df["kick_iy"] = mag * np.sin(ang)
    df["subset"] = "kick"
    parts.append(df)
    return _finish(pd.concat(parts, ignore_index=True), "robustness", map_bounds, room)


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
