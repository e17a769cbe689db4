"""The ablation ladder's rungs as data: names, agents and execution overrides (light: no agent code).

What each rung measures is :mod:`rplan.physics.ablation`'s docstring; :func:`rplan.physics.ablation.make_agent`
builds a rung's agent. This module imports only the physics parameters, so a reader of rung
names (the dashboard, the spec) loads no plan, nearest-neighbour or oracle code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from rplan.physics.params import PhysicsParams

#: The decision-rewriting rules switched off.
NO_RULES = {"no_reversal": "off", "blocked_alternative": False}
#: The executor's corrections switched off (:mod:`rplan.physics.motion` names them).
NO_CORRECTIONS = {"heading_correction": False, "reverse_drive": False, "get_behind": False, "detour": False,
                  "push_backoff": "none"}
AGENTS = ("plan", "open_loop", "optimal_lattice")
#: A plan's own execution parameters (``plan.params["execution"]``) -> ExecutionParams fields.
PLAN_EXECUTION_FIELDS = {"box_weight": "target_box_weight", "min_turn_deg": "target_min_turn_deg",
                         "min_forward_px": "target_min_forward_px"}


def plan_overrides(plan_execution: Mapping[str, Any] | None) -> dict[str, Any]:
    """The ExecutionParams a plan's stored execution parameters set (none for an older plan)."""
    pe = dict(plan_execution or {})
    unknown = set(pe) - set(PLAN_EXECUTION_FIELDS)
    if unknown:
        raise ValueError(f"plan execution parameters: unknown {sorted(unknown)}")
    return {PLAN_EXECUTION_FIELDS[k]: v for k, v in pe.items()}


@dataclass(frozen=True)
class Rung:
    """One rung: ``agent`` (:data:`AGENTS`) under the run's parameters with ``overrides``."""

    name: str
    agent: str
    overrides: dict[str, Any] = field(default_factory=dict)
    measures: str = ""
    #: The plan's own execution parameters (:func:`plan_overrides`) apply on top of ``overrides``.
    plan_execution: bool = False

    def params(self, base: PhysicsParams, plan_execution: Mapping[str, Any] | None = None) -> PhysicsParams:
        """``base`` with this rung's execution overrides (and, for a rung that takes them, the plan's)."""
        ov = {**self.overrides, **(plan_overrides(plan_execution) if self.plan_execution else {})}
        return PhysicsParams(body=base.body, executor=replace(base.executor, **ov), limits=base.limits)

    def describe(self) -> dict[str, Any]:
        """JSON-safe account (infinite ranges as the string ``"inf"``)."""
        ov = {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in self.overrides.items()}
        return {"name": self.name, "agent": self.agent, "overrides": ov, "measures": self.measures}


RUNGS: tuple[Rung, ...] = (
    Rung("paper_execution", "plan", {"execution": "tick"},
         "eq. 2 as written: raw 6-D state every tick, nearest filter, behaviour held while its DBM stays nearest"),
    Rung("reactive", "plan", {"perception": "raw", "target_frame": "prototype", **NO_RULES},
         "the plan in charge: raw 6-D state, nearest filter at each behaviour's completion, each behaviour a "
         "closed loop to its DBM's target; no snapping, no rewriting rule", plan_execution=True),
    Rung("behaviour_faithful", "plan", {"perception": "raw", "target_frame": "prototype", **NO_RULES,
                                        **NO_CORRECTIONS},
         "the reactive rung with every executor correction off: a forward drives straight along the heading, a "
         "turn rotates in place, a push drives straight; the winning filter state says only when each ends",
         plan_execution=True),
    Rung("raw_completion", "plan", {"perception": "raw", **NO_RULES},
         "raw 6-D state, a decision when the behaviour has completed, no rewriting rule"),
    Rung("canonical_no_rules", "plan", {"range_robot_box_px": math.inf, "range_box_goal_px": math.inf, **NO_RULES},
         "canonical lattice perception (goal-anchored lattice), no range clamp, no rewriting rule"),
    Rung("default", "plan", {}, "the default execution: canonical perception, range clamp, both rules"),
    Rung("open_loop", "open_loop", {},
         "fair open loop: optimal lattice sequence of the first perceived configuration, never re-planned"),
    Rung("optimal_lattice", "optimal_lattice", {},
         "exact optimal lattice policy through the same execution layer (the layer's reach, not a plan ceiling)"),
)
RUNG_NAMES = tuple(r.name for r in RUNGS)


def rung(name: str) -> Rung:
    """The rung called ``name``."""
    for r in RUNGS:
        if r.name == name:
            return r
    raise ValueError(f"unknown rung {name!r} (rungs: {', '.join(RUNG_NAMES)})")
