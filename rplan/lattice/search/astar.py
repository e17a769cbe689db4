"""The paper's A* (eq. 1) per configuration, and its audit against the exact optimum."""

from __future__ import annotations

import numpy as np
import pandas as pd

from rplan.lattice.search.graph import (
    CUTOFF,
    NO_SOLUTION,
    SOLVED,
    GoalGraph,
    cost_to_go,
    goal_graph,
    paper_heuristic,
    start_states,
)
from rplan.lattice.search.astar_kernel import STOPPED, UNREACHABLE, Scratch, astar_path
from rplan.lattice.search.paths import Paths, assemble
from rplan.lattice.world import World


def heuristic_values(g: GoalGraph, angle_weight: float, heuristic: str = "paper") -> np.ndarray:
    if heuristic == "zero":
        return np.zeros(g.world.n_states)
    if heuristic == "paper":
        return paper_heuristic(g, angle_weight)
    raise ValueError(f"unknown heuristic {heuristic!r} (expected 'paper' or 'zero')")


class AstarGraph:
    """A goal graph's arrays for the compiled A* (:func:`rplan.lattice.search.astar_kernel.astar_path`)."""

    def __init__(self, g: GoalGraph, angle_weight: float, heuristic: str = "paper") -> None:
        self.graph = g
        self.succ = g.successors
        self.costs = np.where(np.isfinite(g.costs), g.costs, 0.0)
        self.h = np.ascontiguousarray(heuristic_values(g, angle_weight, heuristic), dtype=np.float64)
        self.is_goal = g.is_goal
        self.scratch = Scratch(g.world.n_states)
        self.expansions = 0

    def path(self, start: int, max_expansions: int | None = None) -> tuple[list[int], list[int], int] | None:
        """``(states, actions, expansions)`` from ``start`` to the first goal state popped; ``None`` if
        no goal is reachable; ``([], [], -expansions)`` once more than ``max_expansions`` were expanded."""
        w = self.scratch
        status, n, states, actions = astar_path(int(start), self.succ, self.costs, self.h, self.is_goal,
                                                -1 if max_expansions is None else int(max_expansions),
                                                w.g, w.closed, w.parent, w.touched)
        if status == UNREACHABLE:  # adds no expansions: the audit reports 0 for it
            return None
        self.expansions += n
        if status == STOPPED:
            return [], [], -n
        return states.tolist(), actions.tolist(), n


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

