"""The exact solver: one backward multi-source Dijkstra per goal, then a greedy lock-step walk."""

from __future__ import annotations

import numpy as np

from rplan.lattice.search.graph import NO_SOLUTION, SOLVED, GoalGraph, cost_to_go
from rplan.lattice.search.paths import Paths, paths_from_flat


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


def solve_exact(g: GoalGraph, config_ids: np.ndarray, starts: np.ndarray, tie_tolerance: float = 1e-7,
                v: np.ndarray | None = None) -> Paths:
    """Optimal paths for all start states of one goal, vectorised (``v``: its cost-to-go, if known)."""
    if v is None:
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
    # Every configuration's path in CSR layout: its state after step t goes to so + t + 1.
    steps = np.bincount(np.concatenate(rec_p), minlength=n) if rec_p else np.zeros(n, dtype=np.int64)
    so = np.concatenate([[0], np.cumsum(steps + 1)])
    ao = so[:-1] - np.arange(n)  # == cumsum(steps) shifted: actions have no end state
    states = np.empty(so[-1], dtype=np.int64)
    acts = np.empty(int(steps.sum()), dtype=np.int64)
    states[so[:-1]] = starts  # unsolved configs keep their start state only
    for t, (p, a) in enumerate(zip(rec_p, rec_a)):
        states[so[p] + t + 1] = rec_s[t + 1]
        acts[ao[p] + t] = a
    return paths_from_flat(g, config_ids, status, steps, states, acts)
