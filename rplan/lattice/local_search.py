"""The search from any relative 6-D state: its nearest lattice configuration in a world built around it.

The 6-D state (:mod:`rplan.lattice.cspace`) is relative: it fixes robot, box and goal only up to a
rigid motion, and nothing in it says where the paper's map is. :func:`snap_state` lays it onto a
lattice of cell ``cell``: the robot on a lattice point with one of the 8 headings, box and goal
rounded to the nearest lattice points, over a few sub-cell placements of the robot; the candidate
whose features are nearest to the state under ``D`` wins (ties: the first in heading, then offset
order). :func:`local_world` builds a :class:`~rplan.lattice.world.World` whose map is the bounding
box of the three points and whose margin is ``margin`` cells of open floor beyond it (map sizes
rounded up to :data:`SIZE_STEP` cells, so that nearby configurations share one world and its cached
graph). :func:`search_runs` solves the configuration there with the dataset's solver
(:func:`rplan.lattice.search.solve_goal`) and returns its behaviour runs as the dataset's
transitions (:func:`rplan.lattice.transitions.transitions_table`): the decision states along the
optimal path, with their behaviour and ``segments_to_go``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pandas as pd

from rplan.lattice import cspace, search, transitions
from rplan.lattice.configurations import COLUMNS, config_ids
from rplan.lattice.search.graph import EDGE_STATE_BUDGET
from rplan.lattice.world import HEADING_DEG, N_HEADINGS, World
from rplan.lattice.world_cache import WorldCache

#: Map sizes of a local world are rounded up to a multiple of this many cells (fewer distinct worlds).
SIZE_STEP = 2
#: Sub-cell placements of the robot tried by :func:`snap_state` (fractions of a cell, per axis).
SUB_CELL = (-1.0 / 3.0, 0.0, 1.0 / 3.0)
#: Statuses of :func:`search_runs` besides the solver's own (``solved``, ``no_solution``).
NO_LATTICE, TOO_LARGE = "no_lattice", "too_large"


@dataclass(frozen=True)
class Snapped:
    """A lattice configuration (map units of no world yet: robot at the origin) and its error ``D``."""

    robot_i: int
    robot_j: int
    heading: int
    box_i: int
    box_j: int
    goal_i: int
    goal_j: int
    error: float

    def points(self) -> np.ndarray:
        """``(3, 2)`` lattice points of robot, box and goal."""
        return np.array([[self.robot_i, self.robot_j], [self.box_i, self.box_j], [self.goal_i, self.goal_j]])


def snap_state(state, cell: float, angle_weight: float) -> Snapped | None:
    """The lattice configuration nearest under ``D`` to the 6-D ``state``; ``None`` when every candidate
    puts the box on the robot or on the goal (the state is at the goal, to within a cell)."""
    s = np.asarray(state, dtype=float)
    k = np.repeat(np.arange(N_HEADINGS), len(SUB_CELL) ** 2)
    ox, oy = (np.tile(g.ravel(), N_HEADINGS) for g in np.meshgrid(SUB_CELL, SUB_CELL, indexing="ij"))
    th = np.radians(k * HEADING_DEG)
    box = np.rint(np.stack([ox + s[0] * np.cos(th + np.radians(s[1])) / cell,
                            oy + s[0] * np.sin(th + np.radians(s[1])) / cell], axis=-1))
    goal = np.rint(np.stack([ox + s[2] * np.cos(th + np.radians(s[3])) / cell,
                             oy + s[2] * np.sin(th + np.radians(s[3])) / cell], axis=-1))
    ok = np.any(box != 0, axis=1) & np.any(box != goal, axis=1)
    if not ok.any():
        return None
    f = cspace.features(np.zeros((len(k), 2)), k * HEADING_DEG, box * cell, goal * cell)
    err = np.where(ok, cspace.distance(f, s, angle_weight), np.inf)
    n = int(np.argmin(err))
    return Snapped(0, 0, int(k[n]), int(box[n, 0]), int(box[n, 1]), int(goal[n, 0]), int(goal[n, 1]),
                   float(err[n]))


#: The local worlds by size, bounded by their states (:class:`~rplan.lattice.world_cache.WorldCache`).
_WORLDS = WorldCache(EDGE_STATE_BUDGET)  # as their edges: the two are kept together
#: World states of the goal graphs held at once (about 160 bytes a state with the partial cost-to-go).
GOAL_STATE_BUDGET = 2_000_000  # about 0.3 GB
#: The goal graphs searched and their partial cost-to-go, by world size and goal (a world's goals
#: recur: about one search in two).
_GOAL_GRAPHS = WorldCache(GOAL_STATE_BUDGET)
#: Searches kept by :func:`_solved` (a search's runs are a few rows).
SEARCHES_HELD = 16384


def _world(width_px: int, height_px: int, cell: int, margin: int) -> World:
    """One instance per size, so its cached state graph is built once (while held)."""
    world = World(width_px, height_px, cell, margin)  # cheap: its graphs are built on first use
    return _WORLDS.get((width_px, height_px, cell, margin), world.n_states, lambda: world)


def local_world(snapped: Snapped, cell: int, margin: int) -> tuple[World, pd.DataFrame]:
    """A world holding the configuration on its map with ``margin`` cells beyond, and the configuration
    in it (one row of :data:`rplan.lattice.configurations.COLUMNS` with its ``config_id``)."""
    p = snapped.points()
    lo = p.min(axis=0)
    span = p.max(axis=0) - lo
    span = np.maximum(SIZE_STEP, SIZE_STEP * np.ceil(span / SIZE_STEP)).astype(int)
    world = _world(int(span[0]) * cell, int(span[1]) * cell, cell, margin)
    q = p - lo
    row = pd.DataFrame([[q[0, 0], q[0, 1], snapped.heading, q[1, 0], q[1, 1], q[2, 0], q[2, 1]]],
                       columns=list(COLUMNS)).astype(np.int16)
    row.insert(0, "config_id", config_ids(world, row))
    return world, row


def world_cells(snapped: Snapped, margin: int) -> int:
    """Lattice points of :func:`local_world`'s world (its state graph holds ``8 * cells**2`` states)."""
    span = snapped.points().max(axis=0) - snapped.points().min(axis=0)
    span = np.maximum(SIZE_STEP, SIZE_STEP * np.ceil(span / SIZE_STEP)).astype(int)
    return int(np.prod(span + 1 + 2 * margin))


def search_runs(state, cell: int, angle_weight: float, margin: int, max_cells: int, solver: str = "exact",
                tie_tolerance: float = 1e-7) -> tuple[str, Snapped | None, pd.DataFrame]:
    """``(status, snapped, runs)``: the optimal path of ``state``'s nearest lattice configuration in its
    local world, as transitions rows (empty unless ``status == "solved"``). ``max_cells`` bounds the
    world's lattice points (status :data:`TOO_LARGE` beyond)."""
    snapped = snap_state(state, cell, angle_weight)
    if snapped is None:
        return NO_LATTICE, None, pd.DataFrame()
    if world_cells(snapped, margin) > max_cells:
        return TOO_LARGE, snapped, pd.DataFrame()
    world, row = local_world(snapped, cell, margin)
    status, runs = _solved(world.width_px, world.height_px, cell, margin, tuple(int(x) for x in row.iloc[0]),
                           float(angle_weight), solver, float(tie_tolerance))
    return status, snapped, runs.copy()


def _goal_search(world: World, goal_i: int, goal_j: int, angle_weight: float) -> tuple:
    """A goal's graph and its cost-to-go, settled as far as its searches have asked (kept: resumed)."""
    g = search.goal_graph(world, goal_i, goal_j, angle_weight)  # its (n, 6) features made only when asked
    return g, search.PartialCostToGo(g)


@lru_cache(maxsize=SEARCHES_HELD)
def _solved(width_px: int, height_px: int, cell: int, margin: int, config: tuple, angle_weight: float,
            solver: str, tie_tolerance: float) -> tuple[str, pd.DataFrame]:
    """``(status, runs)`` of :func:`search_runs` for one configuration row (``config_id`` first, then
    :data:`~rplan.lattice.configurations.COLUMNS`) of a local world: a search depends on nothing else,
    so a configuration met again is not searched again. The exact solver walks from a Dijkstra stopped
    past the start (:func:`rplan.lattice.search.solve_exact_one`: the same paths to the bit)."""
    world = _world(width_px, height_px, cell, margin)
    row = pd.DataFrame([config[1:]], columns=list(COLUMNS)).astype(np.int16)
    row.insert(0, "config_id", np.asarray([config[0]], dtype=np.int64))
    gi, gj = int(row.goal_i[0]), int(row.goal_j[0])
    if solver == "exact":
        g, part = _GOAL_GRAPHS.get((width_px, height_px, cell, margin, gi, gj, angle_weight), world.n_states,
                                   lambda: _goal_search(world, gi, gj, angle_weight))
        paths = search.solve_exact_one(g, config[0], int(search.start_states(world, row)[0]), tie_tolerance, part)
    else:
        paths, _ = search.solve_goal(world, gi, gj, row, solver, angle_weight, tie_tolerance)
    status = str(paths.status[0])
    if status != search.SOLVED:
        return status, pd.DataFrame()
    return status, transitions.transitions_table(paths).to_pandas()
