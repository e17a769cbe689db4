"""Agents that know the optimal lattice policy: the fair open loop and the lattice oracle.

Both read the configuration the executor itself perceives (the
:class:`~rplan.physics.perception.LatticeView` of ``perception = "lattice"``,
given by :class:`rplan.physics.wrappers.LatticeObservation`): robot, heading
and box on the goal-anchored, rotated and rescaled lattice of that view, the
goal at its origin. :class:`LatticeOracle` places that relative configuration
in the search world (the goal on the map point nearest the perceived goal,
shifted as little as needed for robot and box to fit the world) and answers
the exact optimal behaviour there (one backward Dijkstra per goal,
:mod:`rplan.lattice.search`, cached).

* :class:`FairOpenLoopAgent` -- the optimal lattice sequence of the *first*
  perceived configuration, replayed and never re-planned (then ``STOP``);
* :class:`OptimalLatticeAgent` -- the optimal behaviour of every perceived
  configuration: the exact memoryless lattice policy, executed by the same
  layer as a plan (what a plan can at best reach through this execution).

A configuration that does not fit the world (starts far outside the map) has
no counterpart: the agents answer ``STOP`` with provenance
``"no_counterpart"``.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from rplan.lattice.search import cost_to_go, goal_graph, greedy_actions
from rplan.lattice.world import STOP, World
from rplan.physics.decisions import Decision

#: Order of the ``lattice`` observation (:class:`rplan.physics.wrappers.LatticeObservation`).
LATTICE_FIELDS = ("vi", "vj", "k", "bi", "bj", "goal_x", "goal_y")


class LatticeOracle:
    """The exact optimal lattice behaviour of a perceived configuration in ``world``."""

    def __init__(self, world: World, angle_weight: float, tie_tolerance: float = 1e-7) -> None:
        self.world = world
        self.angle_weight = float(angle_weight)
        self.tie_tolerance = tie_tolerance
        self._tables: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def _goal(self, gi: int, gj: int) -> tuple[np.ndarray, np.ndarray]:
        """(greedy action per state, is-goal per state) of goal ``(gi, gj)``, solved once."""
        key = (gi, gj)
        if key not in self._tables:
            g = goal_graph(self.world, gi, gj, self.angle_weight)
            act = greedy_actions(g, cost_to_go(g), self.tie_tolerance)
            self._tables[key] = (act, g.is_goal)
        return self._tables[key]

    def place(self, lattice: Any) -> tuple[int, int, int] | None:
        """``(goal_i, goal_j, state id)`` of the perceived configuration, or None (it does not fit)."""
        vi, vj, k, bi, bj = (int(round(float(x))) for x in lattice[:5])
        gx, gy = float(lattice[5]), float(lattice[6])
        w = self.world
        goal = []
        for off, pos, n_map in ((min(0, vi, bi), max(0, vi, bi), w.nx_map), (min(0, vj, bj), max(0, vj, bj), w.ny_map)):
            lo, hi = max(0, -w.margin - off), min(n_map - 1, n_map + w.margin - 1 - pos)
            goal.append((lo, hi))
        (xlo, xhi), (ylo, yhi) = goal
        if xlo > xhi or ylo > yhi:
            return None
        gi = int(np.clip(round(gx / w.cell), xlo, xhi))
        gj = int(np.clip(round(gy / w.cell), ylo, yhi))
        return gi, gj, int(w.encode(gi + vi, gj + vj, k % 8, gi + bi, gj + bj))

    def action(self, lattice: Any) -> int | None:
        """The optimal behaviour, or None (no counterpart, a dead end)."""
        placed = self.place(lattice)
        if placed is None:
            return None
        act, _ = self._goal(placed[0], placed[1])
        a = int(act[placed[2]])
        return a if a >= 0 else None

    def sequence(self, lattice: Any) -> list[int] | None:
        """The optimal behaviour sequence to the goal, or None (no counterpart, unsolvable)."""
        placed = self.place(lattice)
        if placed is None:
            return None
        act, is_goal = self._goal(placed[0], placed[1])
        succ = self.world.successors
        s, out = placed[2], []
        while not is_goal[s]:
            a = int(act[s])
            if a < 0 or len(out) > self.world.n_states:
                return None
            out.append(a)
            s = int(succ[s, a])
        return out


def _lattice_of(obs: Any) -> np.ndarray:
    if not isinstance(obs, Mapping) or "lattice" not in obs:
        raise TypeError("this agent needs the lattice observation (rplan.physics.wrappers.LatticeObservation)")
    return np.asarray(obs["lattice"], dtype=float)


_NONE = {"provenance": "no_counterpart"}


class OptimalLatticeAgent:
    """The exact optimal lattice policy on every perceived configuration (see the module docstring)."""

    needs_lattice_view = True

    def __init__(self, oracle: LatticeOracle) -> None:
        self.oracle = oracle

    def reset(self) -> None:
        """Memoryless: nothing to reset."""

    def act(self, obs: Any) -> Decision:
        a = self.oracle.action(_lattice_of(obs))
        return Decision(STOP, _NONE) if a is None else Decision(a, {"oracle": True})


class FairOpenLoopAgent:
    """The optimal lattice sequence of the first perceived configuration, never re-planned.

    ``first_view``: that configuration (:data:`LATTICE_FIELDS`); ``sequence``:
    its optimal behaviours (``None``: no counterpart).
    """

    needs_lattice_view = True

    def __init__(self, oracle: LatticeOracle) -> None:
        self.oracle = oracle
        self.reset()

    def reset(self) -> None:
        self.first_view: np.ndarray | None = None
        self.sequence: list[int] | None = None
        self._i = 0

    def act(self, obs: Any) -> Decision:
        if self.first_view is None:
            self.first_view = _lattice_of(obs).copy()
            self.sequence = self.oracle.sequence(self.first_view)
        if self.sequence is None:
            return Decision(STOP, _NONE)
        i = self._i
        self._i += 1
        if i < len(self.sequence):
            return Decision(self.sequence[i], {"plan_index": i})
        return Decision(STOP, {"plan_index": i})
