"""The goal-independent state graph of the lattice world and its per-goal step costs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from rplan.lattice import cspace
from rplan.lattice.search.exact_kernel import dijkstra, dijkstra_resume, dijkstra_start, edge_costs
from rplan.lattice.world import N_HEADINGS, World
from rplan.lattice.world_cache import WorldCache

SOLVED = "solved"
NO_SOLUTION = "no_solution"
CUTOFF = "cutoff"


@dataclass(frozen=True)
class GoalGraph:
    """The state graph with the step costs of one goal."""

    world: World
    goal_i: int
    goal_j: int
    costs: np.ndarray  # (n_states, 3), inf where not applicable
    is_goal: np.ndarray  # (n_states,) bool
    feature_rows: np.ndarray = field(repr=False, compare=False)  # (6, n_states): features, one column a row

    @property
    def features(self) -> np.ndarray:
        """``(n_states, 6)``: every state's features, one state a row (a copy of :attr:`feature_rows`,
        made when asked: the dataset stage reads the rows)."""
        return np.ascontiguousarray(self.feature_rows.T)

    @property
    def successors(self) -> np.ndarray:
        return self.world.successors


@dataclass(frozen=True)
class _WorldEdges:
    """Goal-independent parts of the state graph, computed once per world.

    A state's robot-goal relation depends only on its robot cell and heading (``rk``, one of
    ``8 * n_cells``) and its box-goal distance only on its box cell, so a goal's features are
    computed on those and gathered; an edge's robot-goal cost term depends only on its robot move.
    """

    src: np.ndarray
    act: np.ndarray
    dst: np.ndarray
    flat: np.ndarray  # src * 3 + act: each edge's index in a flat (n_states, 3) array
    rk: np.ndarray  # (n_states,) robot cell * 8 + heading
    box_cell: np.ndarray  # (n_states,)
    robot_xy: np.ndarray  # (8 * n_cells, 2) px, per rk
    heading: np.ndarray  # (8 * n_cells,) deg, per rk
    box_xy: np.ndarray  # (n_cells, 2) px, per box cell
    move: np.ndarray  # (n_edges,) each edge's robot move, an index into move_src / move_dst
    move_src: np.ndarray  # rk before and after each distinct robot move
    move_dst: np.ndarray
    d_rb: np.ndarray
    a_rb: np.ndarray
    reverse: tuple[np.ndarray, np.ndarray, np.ndarray]  # reversed edges in CSR: (flat index, indices, indptr)
    cost_rb: dict  # angle_weight -> robot-box term of every edge's cost
    h_rb: dict  # angle_weight -> robot-box term of every state's paper heuristic


#: World states whose :class:`_WorldEdges` are held at once (the latest 8 worlds' always): about 220
#: bytes a state; many worlds for rule (c)'s searches (:mod:`rplan.lattice.local_search`: the paper-size
#: plan's searched 53 sizes, 11 million states in all, in 400 training episodes), one for a dataset.
EDGE_STATE_BUDGET = 5_000_000  # about 1.1 GB
_EDGES = WorldCache(EDGE_STATE_BUDGET)


def _world_edges(world: World) -> _WorldEdges:
    return _EDGES.get(world, world.n_states, lambda: _build_edges(world))


def _build_edges(world: World) -> _WorldEdges:
    succ = world.successors
    src, act = np.nonzero(succ >= 0)
    dst = succ[src, act]
    n_cells = world.n_cells
    ri, rj, k, bi, bj = world.decode(np.arange(world.n_states))
    robot_xy = np.stack([world.px(ri), world.px(rj)], axis=-1)
    box_xy = np.stack([world.px(bi), world.px(bj)], axis=-1)
    heading = k * (360.0 / N_HEADINGS)
    rb = box_xy - robot_xy
    d_rb, a_rb = cspace.relation(rb[:, 0], rb[:, 1], heading)
    rk = np.arange(world.n_states) // n_cells
    moves, first, move = np.unique(rk[src] * 3 + act, return_index=True, return_inverse=True)
    by_rk = np.arange(0, world.n_states, n_cells)  # one state of each rk (box cell 0)
    order = np.argsort(dst, kind="stable")  # reversed graph: an edge dst -> src per edge src -> dst
    indptr = np.concatenate([[0], np.cumsum(np.bincount(dst, minlength=world.n_states))]).astype(np.int32)
    reverse = ((src * 3 + act)[order], src[order].astype(np.int32), indptr)
    return _WorldEdges(src, act, dst, src * 3 + act, rk, np.arange(world.n_states) % n_cells,
                       robot_xy[by_rk], heading[by_rk], box_xy[:n_cells], move.reshape(-1), moves // 3,
                       rk[dst[first]], d_rb, a_rb, reverse, {}, {})


def goal_graph(world: World, goal_i: int, goal_j: int, angle_weight: float) -> GoalGraph:
    """Features of every state and step costs of every edge for one goal.

    Identical to ``cspace.features`` / ``cspace.distance`` on the states, but the goal-independent
    robot-box part is computed once per world and the goal's relations once per robot cell and
    heading or box cell (:class:`_WorldEdges`).
    """
    e = _world_edges(world)
    goal = np.array([goal_i * world.cell, goal_j * world.cell], dtype=float)
    rg = goal - e.robot_xy
    d_rg, a_rg = cspace.relation(rg[:, 0], rg[:, 1], e.heading)
    bg = goal - e.box_xy
    d_bg = np.round(np.hypot(bg[:, 0], bg[:, 1]), cspace.FEATURE_DECIMALS)[e.box_cell]
    if angle_weight not in e.cost_rb:
        e.cost_rb[angle_weight] = cspace.subspace_distance(e.d_rb[e.src] - e.d_rb[e.dst], e.a_rb[e.src] - e.a_rb[e.dst],
                                                           angle_weight)
    rg_move = cspace.subspace_distance(d_rg[e.move_src] - d_rg[e.move_dst], a_rg[e.move_src] - a_rg[e.move_dst],
                                       angle_weight)
    d_rg, a_rg = d_rg[e.rk], a_rg[e.rk]
    a_bg = cspace.box_goal_angle(a_rg, e.a_rb)
    rows = np.stack([e.d_rb, e.a_rb, d_rg, a_rg, d_bg, a_bg])
    costs = np.full(world.successors.shape, np.inf)
    edge_costs(costs, e.flat, e.cost_rb[angle_weight], rg_move, e.move, e.src, e.dst, d_bg, a_bg, float(angle_weight))
    goals = world.goal_states(goal_i, goal_j)
    is_goal = np.zeros(world.n_states, dtype=bool)
    is_goal[goals] = True
    # The task ends on the goal: no behaviour leaves a goal state.
    costs[goals] = np.inf
    return GoalGraph(world, goal_i, goal_j, costs, is_goal, rows)


def paper_heuristic(g: GoalGraph, angle_weight: float) -> np.ndarray:
    """``cspace.distance(g.features, cspace.goal_state(cell), angle_weight)``, term by term on the feature
    rows (the robot-box term, goal-independent, once per world and ``angle_weight``); the goal state's
    zeros are not subtracted, as ``x - 0.0`` is ``x`` to the bit."""
    e, f, cell = _world_edges(g.world), g.feature_rows, float(g.world.cell)
    if angle_weight not in e.h_rb:
        e.h_rb[angle_weight] = cspace.subspace_distance(e.d_rb - cell, e.a_rb, angle_weight)
    h = e.h_rb[angle_weight] + cspace.subspace_distance(f[2] - cell, f[3], angle_weight)
    h += cspace.subspace_distance(f[4], f[5], angle_weight)
    return h


def cost_to_go(g: GoalGraph) -> np.ndarray:
    """Exact optimal cost from every state to any goal state (inf if none): a multi-source Dijkstra
    from the goal states on the reversed graph."""
    flat, indices, indptr = _world_edges(g.world).reverse
    # The reversed graph holds the edges out of goal states too, at +inf: they lead into a source,
    # which is never relaxed, so the distances are those of the graph without them.
    return dijkstra(indptr, indices, g.costs.reshape(-1)[flat], np.flatnonzero(g.is_goal), g.world.n_states)


class PartialCostToGo:
    """One goal's :func:`cost_to_go`, settled outward from the goal only as far as asked
    (:meth:`settle`), and resumed where it stopped when asked farther: a settled state's ``v`` is
    :func:`cost_to_go`'s to the bit (:func:`rplan.lattice.search.exact_kernel.dijkstra_resume`)."""

    def __init__(self, g: GoalGraph) -> None:
        flat, self._indices, self._indptr = _world_edges(g.world).reverse
        self._weights = g.costs.reshape(-1)[flat]
        sources = np.flatnonzero(g.is_goal)
        self.v, self.settled, self._key, self._node, self._size = dijkstra_start(
            sources, g.world.n_states, len(self._indices) + len(sources))

    def settle(self, target: int, slack: float) -> float:
        """Settle every state within ``slack`` of ``target``'s cost; ``limit``: every state not settled
        costs more (inf: ``v`` is whole, ``target`` unreachable or not asked, ``target < 0``)."""
        self._size, limit = dijkstra_resume(self._indptr, self._indices, self._weights, self.v, self.settled,
                                            self._key, self._node, self._size, int(target), float(slack))
        return float(limit)


def cost_to_go_until(g: GoalGraph, target: int, slack: float) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`cost_to_go` settled only as far as ``target``'s cost plus ``slack``: ``(v, settled,
    limit)``, ``v`` :func:`cost_to_go`'s to the bit where ``settled``, every other state's cost beyond
    ``limit`` (:class:`PartialCostToGo`; ``limit`` inf: ``v`` is whole)."""
    part = PartialCostToGo(g)
    limit = part.settle(target, slack)
    return part.v, part.settled, limit


def start_states(world: World, configs: pd.DataFrame) -> np.ndarray:
    return world.encode(configs.robot_i.to_numpy(), configs.robot_j.to_numpy(), configs.heading.to_numpy(),
                        configs.box_i.to_numpy(), configs.box_j.to_numpy())
