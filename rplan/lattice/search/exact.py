"""The exact solver: one backward multi-source Dijkstra per goal, then every configuration's greedy walk."""

from __future__ import annotations

import numpy as np

from rplan.lattice.search.exact_kernel import greedy_actions as greedy_kernel, walk, walk_one
from rplan.lattice.search.graph import NO_SOLUTION, SOLVED, GoalGraph, PartialCostToGo, cost_to_go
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


def solve_exact_one(g: GoalGraph, config_id: int, start: int, tie_tolerance: float = 1e-7,
                    partial: PartialCostToGo | None = None) -> Paths:
    """:func:`solve_exact` of one start, the same :class:`Paths` to the bit, from a Dijkstra stopped
    once every state as near the goal as the start (within twice ``tie_tolerance``) is settled
    (``partial``, the goal's :class:`~rplan.lattice.search.graph.PartialCostToGo`, resumed: a new one
    if None): the walk reads only those. Where the walk cannot be certain
    (:func:`rplan.lattice.search.exact_kernel.walk_one`) or the start has no solution, the full solve."""
    partial = PartialCostToGo(g) if partial is None else partial
    limit = partial.settle(start, 2.0 * tie_tolerance)
    v, settled = partial.v, partial.settled
    ids = np.array([config_id], dtype=np.int64)
    if np.isfinite(limit):
        states, acts, ok = walk_one(np.int64(start), g.successors, g.costs, v, settled, g.is_goal,
                                    float(tie_tolerance), float(limit))
        if ok:
            return paths_from_flat(g, ids, np.array([SOLVED], dtype=object), np.array([len(acts)], np.int64),
                                   states, acts)
        v = None
    return solve_exact(g, ids, np.array([start], np.int64), tie_tolerance, None if v is None else v.copy())
