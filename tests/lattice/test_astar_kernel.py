"""The compiled A* (rplan.lattice.search.astar_kernel) against the plain-Python search it replaced.

The reference below is the project's A* as it was written first, on Python lists and dicts with
``heapq``: the compiled one must return the same states, behaviours and expansion counts, and so
the same audit costs to the bit, for every start state tried.
"""

import heapq

import numpy as np
import pytest

from rplan.lattice import configurations, search

LAM = 20 / 45


def reference_astar(start, succ, costs, h, is_goal, max_expansions=None):
    """A* on flat Python lists: ``(states, actions, expansions)``, None when no goal is reachable,
    ``([], [], -expansions)`` past ``max_expansions``."""
    if is_goal[start]:
        return [start], [], 0
    g = {start: 0.0}
    parent = {}
    counter = 0
    heap = [(h[start], h[start], counter, start)]
    closed_g = {}
    expansions = 0
    while heap:
        f, hs, _, s = heapq.heappop(heap)
        gs = g[s]
        if s in closed_g and closed_g[s] <= gs:
            continue
        if f > gs + hs + 1e-12:
            continue
        if is_goal[s]:
            states, actions = [s], []
            while s != start:
                p, a = parent[s]
                states.append(p)
                actions.append(a)
                s = p
            return states[::-1], actions[::-1], expansions
        closed_g[s] = gs
        expansions += 1
        if max_expansions is not None and expansions > max_expansions:
            return [], [], -expansions
        for a in range(3):
            t = succ[s][a]
            if t < 0:
                continue
            nt = gs + costs[s][a]
            if nt < g.get(t, np.inf):
                g[t] = nt
                parent[t] = (s, a)
                counter += 1
                ht = h[t]
                heapq.heappush(heap, (nt + ht, ht, counter, t))
    return None


def _compare(world, goal, starts, heuristic="paper", max_expansions=None):
    g = search.goal_graph(world, *goal, LAM)
    ag = search.AstarGraph(g, LAM, heuristic)
    lists = (g.successors.tolist(), ag.costs.tolist(), ag.h.tolist(), g.is_goal.tolist())
    for s in starts:
        want = reference_astar(int(s), *lists, max_expansions)
        assert ag.path(int(s), max_expansions) == want, int(s)


@pytest.mark.parametrize("heuristic", ["paper", "zero"])
def test_same_paths_and_expansions_on_the_small_world(small_world, small_configs, heuristic):
    for (gi, gj), grp in small_configs.groupby(["goal_i", "goal_j"]):
        _compare(small_world, (int(gi), int(gj)), search.start_states(small_world, grp), heuristic)


def test_same_paths_on_paper_goals(paper_world):
    rng = np.random.default_rng(7)
    for goal in [(0, 0), (3, 2), (6, 4)]:
        cf = configurations.enumerate_goal(paper_world, *goal)
        starts = search.start_states(paper_world, cf)
        _compare(paper_world, goal, rng.choice(starts, 40, replace=False))


def test_same_cutoffs_and_unreachable_goals(small_world, small_configs):
    grp = small_configs[(small_configs.goal_i == 0) & (small_configs.goal_j == 0)]
    starts = search.start_states(small_world, grp)
    for cap in (1, 5, 30):
        _compare(small_world, (0, 0), starts, max_expansions=cap)
    g = search.goal_graph(small_world, 0, 0, LAM)
    ag = search.AstarGraph(g, LAM)
    dead = next(s for s in range(small_world.n_states) if not g.is_goal[s] and (g.successors[s] < 0).all())
    assert ag.path(dead) is None and ag.expansions == 0
