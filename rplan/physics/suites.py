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

The columns, the arenas (:func:`arena_for`, :func:`with_arenas`) and
:func:`load_configs` (a user's configuration file) are
:mod:`rplan.physics.configs`. ``run_suite`` / ``run_chunk``
(:mod:`rplan.physics.runs`) simulate rows with per-episode seeds derived
from ``(seed, config_index)`` through :class:`numpy.random.SeedSequence`, so
a row's result does not depend on how the frame is chunked or ordered;
``summarise`` (:mod:`rplan.physics.metrics`) summarises their metrics.
"""

from __future__ import annotations

from functools import partial
from typing import Sequence

import numpy as np
import pandas as pd

from rplan.lattice.cspace import wrap_deg
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.configs import CELL, CONFIG_COLUMNS, MAP_BOUNDS, ROOM, SUITE_COLUMNS, with_arenas
from rplan.physics.env import BoxPushEnv, StartDistribution
from rplan.physics.params import PhysicsParams

__all__ = ["MIN_BOX_GOAL", "MIN_ROBOT_BOX", "SUITES", "draw_config", "lattice_suite", "make_env", "outside_map_suite",
           "robustness_suite", "suite_starts", "unseen_suite"]

#: Minimum start separations of the continuous suites (px). Robot-box: one
#: cell, the lattice minimum, and above the contact distance 7 + 16/sqrt(2) =
#: 18.3 px of the default geometry. Box-goal: one cell, the lattice minimum, so
#: no episode starts next to success (tau = 5).
MIN_ROBOT_BOX = CELL
MIN_BOX_GOAL = CELL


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
# Start distributions of the Gymnasium environment
# --------------------------------------------------------------------------

#: The suites an environment can draw its starts from.
SUITES = ("unseen", "lattice", "outside_map", "robustness")


def draw_config(suite: str, rng: np.random.Generator, map_bounds, cell: float) -> EpisodeConfig:
    """One configuration of a suite, drawn with ``rng`` (a row of a draw of every subset: robot /
    robot and box outside the map, each robustness perturbation)."""
    if suite == "lattice":
        df = lattice_suite(rng, 1, cell=cell, map_bounds=map_bounds)
    elif suite == "unseen":
        df = unseen_suite(rng, 1, map_bounds=map_bounds)
    elif suite == "outside_map":
        df = outside_map_suite(rng, 1, 1, map_bounds=map_bounds)
    else:
        df = robustness_suite(rng, 1, map_bounds=map_bounds)
    return EpisodeConfig.from_mapping(df.iloc[int(rng.integers(len(df)))])


def suite_starts(suite: str = "unseen", map_bounds=MAP_BOUNDS, cell: float = CELL) -> StartDistribution:
    """The start distribution (``rng -> EpisodeConfig``) of ``suite`` (:data:`SUITES`) on ``map_bounds``."""
    if suite not in SUITES:
        raise ValueError(f"suite must be one of {SUITES}, got {suite!r}")
    bounds = tuple(float(x) for x in map_bounds)
    return partial(draw_config, suite, map_bounds=bounds, cell=float(cell))


def make_env(config=None, params: PhysicsParams | None = None, suite: str = "unseen", map_bounds=MAP_BOUNDS,
             **kwargs) -> BoxPushEnv:
    """``rplan/BoxPush-v0``'s entry point: a :class:`BoxPushEnv` whose starts are drawn from ``suite``
    (default ``unseen``) on ``map_bounds`` (the lattice suite at the plan's lattice cell, ``params.plan.cell_px``)."""
    params = params or PhysicsParams()
    starts = suite_starts(suite, map_bounds, params.plan.cell_px)
    return BoxPushEnv(config=config, params=params, starts=starts, **kwargs)
