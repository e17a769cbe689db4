"""The paper's A* (eq. 1) per configuration, and its audit against the exact optimum."""

from __future__ import annotations

import heapq

import numpy as np
import pandas as pd

from rplan.lattice import cspace
from rplan.lattice.search.graph import (
    CUTOFF,
    NO_SOLUTION,
    SOLVED,
    GoalGraph,
    cost_to_go,
    goal_graph,
    start_states,
)
from rplan.lattice.search.paths import Paths, assemble
from rplan.lattice.world import World


def astar_one(start: int, succ: list, costs: list, h: list, is_goal: list,
              max_expansions: int | None = None) -> tuple[list[int], list[int], int] | None:
    """A* from one start state on flat Python lists (hot loop kept lean).

    Returns ``(states, actions, expansions)`` or ``None`` if no goal is reachable
    (or ``max_expansions`` was hit, as ``([], [], -expansions)``).
    """
    if is_goal[start]:
        return [start], [], 0
    g = {start: 0.0}
    parent: dict[int, tuple[int, int]] = {}
    counter = 0
    heap = [(h[start], h[start], counter, start)]
    closed_g: dict[int, float] = {}
    expansions = 0
    push, pop = heapq.heappush, heapq.heappop
    while heap:
        f, hs, _, s = pop(heap)
        gs = g[s]
        if s in closed_g and closed_g[s] <= gs:
            continue
        if f > gs + hs + 1e-12:  # stale entry (a cheaper g was found later)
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
        row_s, row_c = succ[s], costs[s]
        for a in range(3):
            t = row_s[a]
            if t < 0:
                continue
            nt = gs + row_c[a]
            if nt < g.get(t, np.inf):
                g[t] = nt
                parent[t] = (s, a)
                counter += 1
                ht = h[t]
                push(heap, (nt + ht, ht, counter, t))
    return None


def heuristic_values(g: GoalGraph, angle_weight: float, heuristic: str = "paper") -> np.ndarray:
    if heuristic == "zero":
        return np.zeros(g.world.n_states)
    if heuristic == "paper":
        return cspace.distance(g.features, cspace.goal_state(g.world.cell), angle_weight)
    raise ValueError(f"unknown heuristic {heuristic!r} (expected 'paper' or 'zero')")


class _Rows(dict):
    """``rows[s]`` is ``array[s].tolist()``, converted on first use and kept (a dict hit afterwards).

    A* touches a few hundred states per configuration out of ~10^5: converting the
    whole graph to Python lists up front cost more than the searches (0.3 s per goal).
    """

    def __init__(self, array: np.ndarray) -> None:
        super().__init__()
        self.array = array

    def __missing__(self, s: int):
        v = self.array[s].tolist()
        self[s] = v
        return v


class AstarGraph:
    """A goal graph seen through lazily converted Python rows for the A* hot loop."""

    def __init__(self, g: GoalGraph, angle_weight: float, heuristic: str = "paper") -> None:
        self.graph = g
        self.succ = _Rows(g.successors)
        self.costs = _Rows(np.where(np.isfinite(g.costs), g.costs, 0.0))
        self.h = _Rows(heuristic_values(g, angle_weight, heuristic))
        self.is_goal = _Rows(g.is_goal)
        self.expansions = 0

    def path(self, start: int, max_expansions: int | None = None):
        r = astar_one(int(start), self.succ, self.costs, self.h, self.is_goal, max_expansions)
        if r is not None:
            self.expansions += abs(r[2])
        return r


def solve_astar(g: GoalGraph, config_ids: np.ndarray, starts: np.ndarray, angle_weight: float,
                heuristic: str = "paper", max_expansions: int | None = None) -> Paths:
    ag = AstarGraph(g, angle_weight, heuristic)
    status, seq_s, seq_a = [], [], []
    for s in starts:
        r = ag.path(int(s), max_expansions)
        if r is None:
            status.append(NO_SOLUTION)
            seq_s.append([int(s)])
            seq_a.append([])
        elif r[2] < 0:
            status.append(CUTOFF)
            seq_s.append([int(s)])
            seq_a.append([])
        else:
            status.append(SOLVED)
            seq_s.append(r[0])
            seq_a.append(r[1])
    return assemble(g, config_ids, np.array(status, dtype=object),
                     [np.asarray(x, dtype=np.int64) for x in seq_s], [np.asarray(x, dtype=np.int64) for x in seq_a])


def audit_astar(world: World, configs: pd.DataFrame, angle_weight: float, tie_tolerance: float = 1e-7,
                heuristic: str = "paper") -> pd.DataFrame:
    """Compare the paper's A* with the exact optimum on given configurations.

    Returns one row per configuration: ``config_id, astar_cost, optimal_cost,
    excess`` (relative), ``expansions``.
    """
    parts = []
    for (gi, gj), grp in configs.groupby(["goal_i", "goal_j"], sort=True):
        g = goal_graph(world, int(gi), int(gj), angle_weight)
        parts.append(audit_goal(g, cost_to_go(g), grp, angle_weight, heuristic))
    return finish_audit(parts)


def audit_goal(g: GoalGraph, v: np.ndarray, configs: pd.DataFrame, angle_weight: float,
               heuristic: str = "paper") -> pd.DataFrame:
    """The audit rows of one goal's configurations, given its graph and exact cost-to-go ``v``."""
    ag = AstarGraph(g, angle_weight, heuristic)
    rows = []
    for cid, s in zip(configs.config_id.to_numpy(), start_states(g.world, configs)):
        before = ag.expansions
        r = ag.path(int(s))
        if r is None:
            ac = np.inf
        else:
            acts = np.asarray(r[1], dtype=np.int64)
            ss = np.asarray(r[0][:-1], dtype=np.int64)
            ac = float(g.costs[ss, acts].sum())
        rows.append((int(cid), ac, float(v[s]), ag.expansions - before))
    return pd.DataFrame(rows, columns=["config_id", "astar_cost", "optimal_cost", "expansions"])


def finish_audit(parts: list[pd.DataFrame]) -> pd.DataFrame:
    """Per-goal audit rows (in goal order) as one table with the relative ``excess``."""
    cols = ["config_id", "astar_cost", "optimal_cost", "expansions"]
    df = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=cols)
    with np.errstate(invalid="ignore", divide="ignore"):
        df["excess"] = np.where(df.optimal_cost > 0, df.astar_cost / df.optimal_cost - 1.0, 0.0)
    return df
