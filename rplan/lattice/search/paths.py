"""Optimal behaviour sequences of many configurations, flat (the solvers' common output)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rplan.lattice.search.graph import SOLVED, GoalGraph
from rplan.lattice.world import World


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
    #: ``(6, n_states)`` features of every world state for this goal (the solver's goal graph), or
    #: None (then computed from the world); not one of :data:`PATH_FIELDS`.
    state_features: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def state_offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.steps + 1)])

    @property
    def action_offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.steps)])

    def path(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        so, ao = self.state_offsets, self.action_offsets
        return self.states[so[n] : so[n + 1]], self.actions[ao[n] : ao[n + 1]]

    def feature_columns(self, flat_index: np.ndarray) -> list[np.ndarray]:
        """The six feature columns (contiguous) of path states given by their index into ``states``."""
        if not len(self.config_ids):
            return [np.zeros(0) for _ in range(6)]
        s = self.states[flat_index]
        if self.state_features is not None:
            return [col[s] for col in self.state_features]
        f = self.world.state_features(s, int(self.goal_i[0]), int(self.goal_j[0]))
        return [np.ascontiguousarray(f[:, i]) for i in range(f.shape[1])]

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


def assemble(g: GoalGraph, config_ids, status, seqs_states, seqs_actions) -> Paths:
    steps = np.array([len(a) for a in seqs_actions], dtype=np.int64)
    states = np.concatenate(seqs_states).astype(np.int64) if seqs_states else np.zeros(0, np.int64)
    actions = np.concatenate(seqs_actions).astype(np.int8) if seqs_actions else np.zeros(0, np.int8)
    return paths_from_flat(g, config_ids, status, steps, states, actions)


def paths_from_flat(g: GoalGraph, config_ids, status, steps, states, actions) -> Paths:
    n = len(config_ids)
    # State preceding each action: all path states except each path's last.
    so = np.concatenate([[0], np.cumsum(steps + 1)])
    last = so[1:] - 1
    mask = np.ones(len(states), dtype=bool)
    mask[last] = False
    pre = states[mask]
    # one gather on the flat costs (the same values as g.costs[pre, actions])
    step_costs = g.costs.reshape(-1)[pre * g.costs.shape[1] + actions] if len(pre) else np.zeros(0)
    pid = np.repeat(np.arange(n), steps)
    cost = np.bincount(pid, weights=step_costs, minlength=n) if n else np.zeros(0)
    cost = np.where(status == SOLVED, cost, np.inf)
    return Paths(
        g.world, np.asarray(config_ids, dtype=np.int64),
        np.full(n, g.goal_i, dtype=np.int64), np.full(n, g.goal_j, dtype=np.int64),
        np.asarray(status, dtype=object), steps, cost, states, actions.astype(np.int8), step_costs,
        g.feature_rows,
    )
