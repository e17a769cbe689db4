"""Optimal behaviour sequences in the lattice world (the paper's section 3.2).

Two solvers give the same output, a :class:`Paths` bundle:

* :func:`solve_exact` (default): one backward multi-source Dijkstra per goal
  over the whole state graph (``scipy.sparse.csgraph``) gives the exact
  cost-to-go ``V``; every configuration then follows the greedy policy
  ``argmin_a c(s, a) + V(s')``, vectorised over all configurations at once.
  Ties within ``tie_tolerance`` are broken forward < turn_left < turn_right.
* :func:`solve_astar`: per configuration, the paper's eq. 1: A* with step cost
  ``D(s_t, s_t+1)`` and heuristic ``D(s, s*)``, ``s* = (cell, 0, cell, 0, 0, 0)``.
  That heuristic is not admissible, so A* may return a costlier path; keep it
  faithful and measure (:func:`audit_astar`). Open-list ties: lower ``f``, then
  lower ``h``, then first inserted (FIFO); successors in behaviour order.

Step costs are the configuration-space distance between consecutive states
(:func:`rplan.cspace.distance`), which depends on the goal: the graph is
shared, the costs are per goal.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pandas as pd
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from . import cspace
from .world import N_HEADINGS, World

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


def greedy_actions(g: GoalGraph, v: np.ndarray, tie_tolerance: float) -> np.ndarray:
    """Optimal behaviour per state from the cost-to-go; -1 at goals / dead ends."""
    succ = g.successors
    q = np.full(succ.shape, np.inf)
    ok = np.isfinite(g.costs)
    q[ok] = g.costs[ok] + v[succ[ok]]
    best = q.min(axis=1)
    # First behaviour (in code order) within the tolerance of the best.
    within = q <= best[:, None] + tie_tolerance
    act = np.argmax(within, axis=1)
    act[~np.isfinite(best)] = -1
    act[g.is_goal] = -1
    return act


@dataclass
class Paths:
    """Behaviour sequences of many configurations, in CSR layout.

    For configuration ``n`` (row ``n`` of ``config_ids``), its states are
    ``states[state_offsets[n]:state_offsets[n + 1]]`` (``steps[n] + 1`` of
    them, start to end) and its behaviours and step costs
    ``actions[action_offsets[n]:action_offsets[n + 1]]``.
    """

    world: World
    config_ids: np.ndarray
    goal_i: np.ndarray
    goal_j: np.ndarray
    status: np.ndarray  # str per config
    steps: np.ndarray
    cost: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    step_costs: np.ndarray

    @property
    def state_offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.steps + 1)])

    @property
    def action_offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.steps)])

    def path(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        so, ao = self.state_offsets, self.action_offsets
        return self.states[so[n] : so[n + 1]], self.actions[ao[n] : ao[n + 1]]

    def features_of(self, flat_index: np.ndarray) -> np.ndarray:
        """6-D features of path states given by their index into ``states``."""
        return self.world.state_features(self.states[flat_index], int(self.goal_i[0]), int(self.goal_j[0])) \
            if len(self.config_ids) else np.zeros((0, 6))

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays (for ``numpy.savez``); :meth:`from_arrays` inverts it."""
        d = {f: getattr(self, f) for f in PATH_FIELDS}
        d["status"] = d["status"].astype(str)
        return d

    @staticmethod
    def from_arrays(world: World, d) -> "Paths":
        kw = {f: np.asarray(d[f]) for f in PATH_FIELDS}
        kw["status"] = kw["status"].astype(object)
        return Paths(world=world, **kw)


PATH_FIELDS = ("config_ids", "goal_i", "goal_j", "status", "steps", "cost", "states", "actions", "step_costs")


def start_states(world: World, configs: pd.DataFrame) -> np.ndarray:
    return world.encode(configs.robot_i.to_numpy(), configs.robot_j.to_numpy(), configs.heading.to_numpy(),
                        configs.box_i.to_numpy(), configs.box_j.to_numpy())


def _assemble(g: GoalGraph, config_ids, status, seqs_states, seqs_actions) -> Paths:
    steps = np.array([len(a) for a in seqs_actions], dtype=np.int64)
    states = np.concatenate(seqs_states).astype(np.int64) if seqs_states else np.zeros(0, np.int64)
    actions = np.concatenate(seqs_actions).astype(np.int8) if seqs_actions else np.zeros(0, np.int8)
    return _paths_from_flat(g, config_ids, status, steps, states, actions)


def _paths_from_flat(g: GoalGraph, config_ids, status, steps, states, actions) -> Paths:
    n = len(config_ids)
    # State preceding each action: all path states except each path's last.
    so = np.concatenate([[0], np.cumsum(steps + 1)])
    last = so[1:] - 1
    mask = np.ones(len(states), dtype=bool)
    mask[last] = False
    pre = states[mask]
    step_costs = g.costs[pre, actions.astype(np.int64)] if len(pre) else np.zeros(0)
    pid = np.repeat(np.arange(n), steps)
    cost = np.bincount(pid, weights=step_costs, minlength=n) if n else np.zeros(0)
    cost = np.where(status == SOLVED, cost, np.inf)
    return Paths(
        g.world, np.asarray(config_ids, dtype=np.int64),
        np.full(n, g.goal_i, dtype=np.int64), np.full(n, g.goal_j, dtype=np.int64),
        np.asarray(status, dtype=object), steps, cost, states, actions.astype(np.int8), step_costs,
    )


def solve_exact(g: GoalGraph, config_ids: np.ndarray, starts: np.ndarray, tie_tolerance: float = 1e-7) -> Paths:
    """Optimal paths for all start states of one goal, vectorised."""
    v = cost_to_go(g)
    act = greedy_actions(g, v, tie_tolerance)
    succ = g.successors
    n = len(starts)
    solvable = np.isfinite(v[starts])
    status = np.where(solvable, SOLVED, NO_SOLUTION).astype(object)
    # Lock-step walk of every configuration along the greedy policy. V strictly
    # decreases along it (positive step costs), so it ends in at most n_states steps.
    cur = np.where(solvable, starts, -1)
    rec_s, rec_a, rec_p = [starts[solvable]], [], []
    active = np.flatnonzero(solvable & ~g.is_goal[starts])
    t = 0
    while active.size:
        s = cur[active]
        a = act[s]
        nxt = succ[s, a]
        rec_p.append(active)
        rec_a.append(a)
        rec_s.append(nxt)
        cur[active] = nxt
        active = active[~g.is_goal[nxt]]
        t += 1
        if t > g.world.n_states:  # pragma: no cover - guards a broken invariant
            raise RuntimeError("greedy walk did not terminate")
    steps = np.zeros(n, dtype=np.int64)
    if rec_p:
        pids = np.concatenate(rec_p)
        steps = np.bincount(pids, minlength=n)
        acts = np.concatenate(rec_a)
        nexts = np.concatenate(rec_s[1:])
        tcol = np.concatenate([np.full(len(p), i) for i, p in enumerate(rec_p)])
        order = np.lexsort((tcol, pids))  # by config, then time
        acts, nexts, pids_sorted = acts[order], nexts[order], pids[order]
    else:
        acts = np.zeros(0, np.int64)
        nexts = np.zeros(0, np.int64)
        pids_sorted = np.zeros(0, np.int64)
    # Interleave start states with their successors in CSR order.
    so = np.concatenate([[0], np.cumsum(steps + 1)])
    states = np.empty(so[-1], dtype=np.int64)
    starts_solved = np.flatnonzero(solvable)
    # unsolved configs keep their start state only
    states[so[:-1]] = starts
    if len(nexts):
        ao = np.concatenate([[0], np.cumsum(steps)])
        pos_in_path = np.arange(len(nexts)) - ao[pids_sorted] + 1
        states[so[pids_sorted] + pos_in_path] = nexts
    del starts_solved
    return _paths_from_flat(g, config_ids, status, steps, states, acts)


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


class AstarGraph:
    """A goal graph converted once to Python lists for the A* hot loop."""

    def __init__(self, g: GoalGraph, angle_weight: float, heuristic: str = "paper") -> None:
        self.graph = g
        self.succ = g.successors.tolist()
        self.costs = np.where(np.isfinite(g.costs), g.costs, 0.0).tolist()
        self.h = heuristic_values(g, angle_weight, heuristic).tolist()
        self.is_goal = g.is_goal.tolist()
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
    return _assemble(g, config_ids, np.array(status, dtype=object),
                     [np.asarray(x, dtype=np.int64) for x in seq_s], [np.asarray(x, dtype=np.int64) for x in seq_a])


def solve(world: World, configs: pd.DataFrame, solver: str = "exact", angle_weight: float | None = None,
          tie_tolerance: float = 1e-7, heuristic: str = "paper", max_expansions: int | None = None) -> list[Paths]:
    """Solve every configuration with the chosen solver: one :class:`Paths` per goal."""
    if angle_weight is None:
        angle_weight = world.cell / HEADING_STEP_DEG
    if solver not in ("exact", "astar"):
        raise ValueError(f"unknown solver {solver!r} (expected 'exact' or 'astar')")
    parts = []
    for (gi, gj), grp in configs.groupby(["goal_i", "goal_j"], sort=True):
        g = goal_graph(world, int(gi), int(gj), angle_weight)
        starts = start_states(world, grp)
        ids = grp.config_id.to_numpy()
        if solver == "exact":
            parts.append(solve_exact(g, ids, starts, tie_tolerance))
        else:
            parts.append(solve_astar(g, ids, starts, angle_weight, heuristic, max_expansions))
    return parts


HEADING_STEP_DEG = 360.0 / N_HEADINGS


def audit_astar(world: World, configs: pd.DataFrame, angle_weight: float, tie_tolerance: float = 1e-7,
                heuristic: str = "paper") -> pd.DataFrame:
    """Compare the paper's A* with the exact optimum on given configurations.

    Returns one row per configuration: ``config_id, astar_cost, optimal_cost,
    excess`` (relative), ``expansions``.
    """
    rows = []
    for (gi, gj), grp in configs.groupby(["goal_i", "goal_j"], sort=True):
        g = goal_graph(world, int(gi), int(gj), angle_weight)
        v = cost_to_go(g)
        ag = AstarGraph(g, angle_weight, heuristic)
        starts = start_states(world, grp)
        for cid, s in zip(grp.config_id.to_numpy(), starts):
            before = ag.expansions
            r = ag.path(int(s))
            if r is None:
                ac = np.inf
            else:
                acts = np.asarray(r[1], dtype=np.int64)
                ss = np.asarray(r[0][:-1], dtype=np.int64)
                ac = float(g.costs[ss, acts].sum())
            rows.append((int(cid), ac, float(v[s]), ag.expansions - before))
    df = pd.DataFrame(rows, columns=["config_id", "astar_cost", "optimal_cost", "expansions"])
    with np.errstate(invalid="ignore", divide="ignore"):
        df["excess"] = np.where(df.optimal_cost > 0, df.astar_cost / df.optimal_cost - 1.0, 0.0)
    return df
