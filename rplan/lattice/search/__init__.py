"""Optimal behaviour sequences in the lattice world (the paper's section 3.2).

Two solvers give the same output, a :class:`Paths` bundle:

* :func:`solve_exact` (default): one backward multi-source Dijkstra per goal
  over the whole state graph (compiled, :mod:`.exact_kernel`; the same
  distances to the bit as ``scipy.sparse.csgraph``'s) gives the exact
  cost-to-go ``V``; every configuration then follows the greedy policy
  ``argmin_a c(s, a) + V(s')``.
  Ties within ``tie_tolerance`` are broken forward < turn_left < turn_right.
* :func:`solve_astar`: per configuration, the paper's eq. 1: A* with step cost
  ``D(s_t, s_t+1)`` and heuristic ``D(s, s*)``, ``s* = (cell, 0, cell, 0, 0, 0)``.
  That heuristic is not admissible, so A* may return a costlier path; keep it
  faithful and measure (:func:`audit_astar`). Open-list ties: lower ``f``, then
  lower ``h``, then first inserted (FIFO); successors in behaviour order.

Step costs are the configuration-space distance between consecutive states
(:func:`rplan.lattice.cspace.distance`), which depends on the goal: the graph is
shared, the costs are per goal.
"""

from __future__ import annotations

import time

import pandas as pd

from rplan.lattice import configurations

from rplan.lattice.search.astar import (
    AstarGraph,
    audit_astar,
    audit_goal,
    finish_audit,
    heuristic_values,
    solve_astar,
)
from rplan.lattice.search.exact import greedy_actions, solve_exact, solve_exact_one
from rplan.lattice.search.graph import (
    CUTOFF,
    NO_SOLUTION,
    SOLVED,
    GoalGraph,
    PartialCostToGo,
    cost_to_go,
    cost_to_go_until,
    goal_graph,
    start_states,
)
from rplan.lattice.search.paths import PATH_FIELDS, Paths
from rplan.lattice.world import World

__all__ = ["AstarGraph", "CUTOFF", "GoalGraph", "NO_SOLUTION", "PartialCostToGo", "PATH_FIELDS", "Paths", "SOLVED",
           "audit_astar", "audit_goal", "cost_to_go", "cost_to_go_until", "finish_audit", "goal_graph", "greedy_actions", "heuristic_values", "solve", "solve_astar",
           "solve_exact", "solve_exact_one", "solve_goal", "start_states", "warm"]


def solve(world: World, configs: pd.DataFrame, solver: str = "exact", angle_weight: float | None = None,
          tie_tolerance: float = 1e-7, heuristic: str = "paper", max_expansions: int | None = None) -> list[Paths]:
    """Solve every configuration with the chosen solver: one :class:`Paths` per goal."""
    return [solve_goal(world, int(gi), int(gj), grp, solver, angle_weight, tie_tolerance, heuristic, max_expansions)[0]
            for (gi, gj), grp in configs.groupby(["goal_i", "goal_j"], sort=True)]


def solve_goal(world: World, goal_i: int, goal_j: int, configs: pd.DataFrame, solver: str = "exact",
               angle_weight: float | None = None, tie_tolerance: float = 1e-7, heuristic: str = "paper",
               max_expansions: int | None = None, audit: pd.DataFrame | None = None) -> tuple[Paths, pd.DataFrame | None]:
    """One goal's configurations solved; with ``audit`` (configurations of this goal), also their
    A* audit rows (:func:`audit_goal`) on the same graph and cost-to-go."""
    if angle_weight is None:
        angle_weight = world.default_angle_weight
    if solver not in ("exact", "astar"):
        raise ValueError(f"unknown solver {solver!r} (expected 'exact' or 'astar')")
    g = goal_graph(world, goal_i, goal_j, angle_weight)
    starts = start_states(world, configs)
    ids = configs.config_id.to_numpy()
    v = cost_to_go(g) if solver == "exact" or audit is not None and len(audit) else None
    if solver == "exact":
        paths = solve_exact(g, ids, starts, tie_tolerance, v)
    else:
        paths = solve_astar(g, ids, starts, angle_weight, heuristic, max_expansions)
    rows = None
    if audit is not None and len(audit):
        t = time.perf_counter()
        rows = audit_goal(g, v, audit, angle_weight, heuristic)
        rows.attrs["seconds"] = time.perf_counter() - t
    return paths, rows


def warm() -> None:
    """Compile the search's numba kernels (Dijkstra, greedy walk, A*) into numba's on-disk cache, for
    the argument types a dataset build passes (``make`` runs this once after installing)."""
    world = World(40, 20, 20, 1)
    configs = configurations.enumerate_goal(world, 0, 0)
    solve_goal(world, 0, 0, configs, audit=configs.head(2))
