"""The exact solver: one backward multi-source Dijkstra per goal, then every configuration's greedy walk."""

from __future__ import annotations

import numpy as np

from rplan.lattice.search.exact_kernel import greedy_actions as greedy_kernel, walk
from rplan.lattice.search.graph import NO_SOLUTION, SOLVED, GoalGraph, cost_to_go
from rplan.lattice.search.paths import Paths, paths_from_flat


def greedy_actions(g: GoalGraph, v: np.ndarray, tie_tolerance: float) -> np.ndarray:
    """Optimal behaviour per state from the cost-to-go; -1 at goals / dead ends.

    Ties within ``tie_tolerance`` of the best go to the first behaviour in code order."""
    return greedy_kernel(g.successors, g.costs, v, g.is_goal, float(tie_tolerance))


def solve_exact(g: GoalGraph, config_ids: np.ndarray, starts: np.ndarray, tie_tolerance: float = 1e-7,
                v: np.ndarray | None = None) -> Paths:
    """Optimal paths for all start states of one goal (``v``: its cost-to-go, if known): every
    configuration walks the greedy policy, along which ``v`` strictly decreases."""
    if v is None:
        v = cost_to_go(g)
    act = greedy_actions(g, v, tie_tolerance)
    solvable = np.isfinite(v[starts])
    status = np.full(len(starts), SOLVED, dtype=object)
    status[~solvable] = NO_SOLUTION
    steps, states, acts = walk(np.asarray(starts, np.int64), g.successors, act, solvable, g.is_goal)
    return paths_from_flat(g, config_ids, status, steps, states, acts)
