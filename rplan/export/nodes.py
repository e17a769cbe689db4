"""What the exported trees' custom nodes mean, shared by both engines.

A tick of the exported BM tree (BehaviorTree.CPP or py_trees) is::

    Sequence "decide"
      PerceiveNearest            reads the 6-D state (d_rb ... a_bg) from the
                                 blackboard, finds the DBM whose filter holds the
                                 nearest state (the plan's FilterPolicy: a global
                                 argmin over every DBM, ties to the lower SBM then
                                 DBM) and writes sbm_id, dbm_id, distance
      ReactiveFallback "BM tree" one child per SBM (SBM 1 first)
        ReactiveFallback "SBM s" one child per DBM (DBM 1 first)
          Sequence "DBM s.d"
            IsNearestDBM         SUCCESS iff (sbm_id, dbm_id) == (s, d)
            Forward | TurnLeft | TurnRight
                                 writes behaviour (0/1/2) and the executing DBM
                                 (active_sbm, active_dbm) to the blackboard

so exactly one DBM sequence succeeds per tick; the caller (the physics
executor, through an agent adapter) reads ``behaviour`` and carries it out.
"""

from __future__ import annotations

import numpy as np

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS
from rplan.plan.filter_policy import FilterPolicy

#: behaviour code -> action node ID (and back)
ACTION_NODES = ("Forward", "TurnLeft", "TurnRight")
ACTION_CODE = {name: code for code, name in enumerate(ACTION_NODES)}
BEHAVIOUR_OF_ACTION = {name: BEHAVIOURS[code] for code, name in enumerate(ACTION_NODES)}
PERCEIVE = "PerceiveNearest"
IS_NEAREST = "IsNearestDBM"
CUSTOM_NODES = (PERCEIVE, IS_NEAREST, *ACTION_NODES)

#: blackboard keys (root blackboard)
STATE_KEYS = tuple(STATE_COLUMNS)
NEAREST_SBM, NEAREST_DBM, NEAREST_DISTANCE = "sbm_id", "dbm_id", "distance"
BEHAVIOUR_KEY, ACTIVE_SBM, ACTIVE_DBM = "behaviour", "active_sbm", "active_dbm"
NO_DBM = -1

assert len(ACTION_NODES) == len(BEHAVIOURS)


def action_for(behaviour: str) -> str:
    """The action node ID of a plan behaviour name (``forward`` -> ``Forward``)."""
    return ACTION_NODES[BEHAVIOURS.index(behaviour)]


class Perception:
    """The nearest-filter computation ``PerceiveNearest`` runs once per tick."""

    def __init__(self, plan) -> None:
        self.policy = FilterPolicy().fit(plan)
        self.plan_id = plan.plan_id

    def nearest(self, state) -> tuple[int, int, float]:
        """``(sbm, dbm, distance)`` of the nearest filter to one 6-D state."""
        r = self.policy.select_many(np.asarray(state, dtype=float).reshape(1, -1))
        return int(r["sbm"][0]), int(r["dbm"][0]), float(r["distance"][0])


class TickFailure(RuntimeError):
    """The tree did not choose a behaviour (or a node callback raised)."""
