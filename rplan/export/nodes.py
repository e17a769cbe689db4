"""What the exported trees' custom nodes mean, shared by both engines.

A tick of the exported BM tree (BehaviorTree.CPP or py_trees) is::

    Sequence "decide"
      PerceiveNearest            reads the 6-D state (d_rb ... a_bg) from the
                                 blackboard, finds the DBM whose filter holds the
                                 nearest state (the plan's FilterPolicy: eq. 2 under
                                 the plan's angle_weight, a global argmin over every
                                 DBM, ties to the lower SBM then DBM) and writes
                                 sbm_id, dbm_id, distance and the winning filter
                                 state target_d_rb ... target_a_bg (the behaviour's
                                 target, rplan.physics.targets)
      ReactiveFallback "BM tree" one child per SBM (SBM 1 first)
        ReactiveFallback "SBM s" one child per DBM (DBM 1 first)
          Sequence "DBM s.d"
            IsNearestDBM         SUCCESS iff (sbm_id, dbm_id) == (s, d)
            Forward | TurnLeft | TurnRight
                                 writes behaviour (0/1/2) and the executing DBM
                                 (active_sbm, active_dbm) to the blackboard

so exactly one DBM sequence succeeds per tick; the caller (the physics
executor, through an agent adapter) reads ``behaviour`` and carries it out:
under reactive execution (the ``reactive`` rung) as a closed loop to the
target state laid onto the perceived box and goal with the plan's execution
parameters (``box_weight``, ``min_turn_deg``, ``min_forward_px``). Those and ``angle_weight``
are constants of the plan: literal ports of the ``Perceive`` SubTree in the
BT.CPP document, keys of the py_trees blackboard (:data:`PARAM_KEYS`).
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.model import PlanExecution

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
#: the winning filter state, one key per state component (NaN: no lattice target)
TARGET_KEYS = tuple(f"target_{k}" for k in STATE_COLUMNS)
NO_DBM = -1

#: the plan's selection and execution parameters: ``angle_weight`` (lambda of eq. 2, px/deg) and
#: ``plan.params["execution"]`` (the fields of :class:`rplan.plan.model.PlanExecution`)
ANGLE_WEIGHT = "angle_weight"
EXECUTION_KEYS = tuple(f.name for f in fields(PlanExecution))
PARAM_KEYS = (ANGLE_WEIGHT, *EXECUTION_KEYS)
#: what each execution parameter means, for the document's port descriptions
EXECUTION_DOC = {
    "cell_px": "plan execution: the lattice cell of the world the plan was built in, the one its behaviours "
               "are laid out on (px)",
    "box_weight": "plan execution: share of the box-goal distance mismatch that moves the target frame's goal "
                  "point towards the box (0: goal exact, 1: box exact)",
    "min_turn_deg": "plan execution: a turn ends at the target frame's first heading at least this far away (deg)",
    "min_forward_px": "plan execution: a forward whose target point lies less than this ahead of the robot goes "
                      "one lattice step further (px)",
}
assert set(EXECUTION_DOC) == set(EXECUTION_KEYS)

assert len(ACTION_NODES) == len(BEHAVIOURS)


def action_for(behaviour: str) -> str:
    """The action node ID of a plan behaviour name (``forward`` -> ``Forward``)."""
    return ACTION_NODES[BEHAVIOURS.index(behaviour)]


def plan_parameters(plan) -> dict[str, float]:
    """The plan's :data:`PARAM_KEYS` values (``angle_weight`` always; the execution ones when the
    plan stores them: a plan built before ``params["execution"]`` has none)."""
    out = {ANGLE_WEIGHT: float(plan.angle_weight)}
    ex = plan.params.get("execution") or {}
    out.update({k: float(ex[k]) for k in EXECUTION_KEYS if k in ex})
    return out


class Perception:
    """The nearest-filter computation ``PerceiveNearest`` runs once per tick."""

    def __init__(self, plan) -> None:
        self.policy = FilterPolicy().fit(plan)
        self.plan_id = plan.plan_id
        self.angle_weight = float(self.policy.angle_weight_)

    def nearest(self, state) -> tuple[int, int, float, tuple[float, ...] | None]:
        """``(sbm, dbm, distance, target)`` of the nearest filter to one 6-D state; ``target`` is the
        filter state that won (the plan's ``FilterPolicy.step`` ``info["target"]``)."""
        p = self.policy
        r = p.select_many(np.asarray(state, dtype=float).reshape(1, -1))
        j = int(r["prototype"][0])
        target = tuple(float(v) for v in p.prototypes_[j]) if j >= 0 else None
        return int(r["sbm"][0]), int(r["dbm"][0]), float(r["distance"][0]), target


def target_of(values) -> tuple[float, ...] | None:
    """The target from its :data:`TARGET_KEYS` values (``None`` when they are NaN)."""
    t = tuple(float(v) for v in values)
    return None if any(v != v for v in t) else t


class TickFailure(RuntimeError):
    """The tree did not choose a behaviour (or a node callback raised)."""
