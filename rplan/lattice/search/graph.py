"""The goal-independent state graph of the lattice world and its per-goal step costs."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pandas as pd
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from rplan.lattice import cspace
from rplan.lattice.world import N_HEADINGS, World

SOLVED = "solved"
NO_SOLUTION = "no_solution"
CUTOFF = "cutoff"


@dataclass(frozen=True)
class GoalGraph:
    """The state graph with the step costs of one goal."""

    world: World
    goal_i: int
    goal_j: int
    features: np.ndarray  # (n_states, 6)
    costs: np.ndarray  # (n_states, 3), inf where not applicable
    is_goal: np.ndarray  # (n_states,) bool

    @property
    def successors(self) -> np.ndarray:
        return self.world.successors


@dataclass(frozen=True)
class _WorldEdges:
    """Goal-independent parts of the state graph, computed once per world."""

    src: np.ndarray
    act: np.ndarray
    dst: np.ndarray
    robot_xy: np.ndarray  # (n_states, 2) px
    heading: np.ndarray  # (n_states,) deg
    box_xy: np.ndarray
    d_rb: np.ndarray
    a_rb: np.ndarray
    cost_rb: dict  # angle_weight -> robot-box term of every edge's cost


@lru_cache(maxsize=8)
def _world_edges(world: World) -> _WorldEdges:
    succ = world.successors
    src, act = np.nonzero(succ >= 0)
    ri, rj, k, bi, bj = world.decode(np.arange(world.n_states))
    robot_xy = np.stack([world.px(ri), world.px(rj)], axis=-1)
    box_xy = np.stack([world.px(bi), world.px(bj)], axis=-1)
    heading = k * (360.0 / N_HEADINGS)
    rb = box_xy - robot_xy
    d_rb, a_rb = cspace.relation(rb[:, 0], rb[:, 1], heading)
    return _WorldEdges(src, act, succ[src, act], robot_xy, heading, box_xy, d_rb, a_rb, {})


def goal_graph(world: World, goal_i: int, goal_j: int, angle_weight: float) -> GoalGraph:
    """Features of every state and step costs of every edge for one goal.

    Identical to ``cspace.features`` / ``cspace.distance`` on the states, but
    the goal-independent robot-box part is computed once per world.
    """
    e = _world_edges(world)
    goal = np.array([goal_i * world.cell, goal_j * world.cell], dtype=float)
    rg = goal - e.robot_xy
    d_rg, a_rg = cspace.relation(rg[:, 0], rg[:, 1], e.heading)
    bg = goal - e.box_xy
    d_bg = np.round(np.hypot(bg[:, 0], bg[:, 1]), cspace.FEATURE_DECIMALS)
    a_bg = cspace.box_goal_angle(a_rg, e.a_rb)
    feats = np.stack([e.d_rb, e.a_rb, d_rg, a_rg, d_bg, a_bg], axis=-1)
    if angle_weight not in e.cost_rb:
        e.cost_rb[angle_weight] = cspace.subspace_distance(e.d_rb[e.src] - e.d_rb[e.dst], e.a_rb[e.src] - e.a_rb[e.dst],
                                                           angle_weight)
    c = e.cost_rb[angle_weight] + cspace.subspace_distance(d_rg[e.src] - d_rg[e.dst], a_rg[e.src] - a_rg[e.dst],
                                                           angle_weight)
    c += cspace.subspace_distance(d_bg[e.src] - d_bg[e.dst], a_bg[e.src] - a_bg[e.dst], angle_weight)
    costs = np.full(world.successors.shape, np.inf)
    costs[e.src, e.act] = c
    is_goal = np.zeros(world.n_states, dtype=bool)
    is_goal[world.goal_states(goal_i, goal_j)] = True
    # The task ends on the goal: no behaviour leaves a goal state.
    costs[is_goal] = np.inf
    return GoalGraph(world, goal_i, goal_j, feats, costs, is_goal)


def cost_to_go(g: GoalGraph) -> np.ndarray:
    """Exact optimal cost from every state to any goal state (inf if none)."""
    succ = g.successors
    ok = np.isfinite(g.costs)
    src, act = np.nonzero(ok)
    dst = succ[src, act]
    n = g.world.n_states
    # Reversed graph: an edge dst -> src per forward edge src -> dst.
    rev = csr_matrix((g.costs[src, act], (dst, src)), shape=(n, n))
    return dijkstra(rev, directed=True, indices=np.flatnonzero(g.is_goal), min_only=True)


def start_states(world: World, configs: pd.DataFrame) -> np.ndarray:
    return world.encode(configs.robot_i.to_numpy(), configs.robot_j.to_numpy(), configs.heading.to_numpy(),
                        configs.box_i.to_numpy(), configs.box_j.to_numpy())
