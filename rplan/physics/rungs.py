"""The ablation ladder's rungs as data: names, agents, execution overrides, what each measures and
whether a default build runs it (light: no agent code).

Each row of :data:`RUNGS` says what its rung measures (``measures``, the one place it is said);
:meth:`rplan.physics.ablation.Variant.make` builds a rung's agent and parameters. This module imports
only the parameters, so a reader of rung names (the dashboard, the spec) loads no
nearest-neighbour or oracle code. A new rung is a new row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from rplan.physics.params import PhysicsParams
from rplan.plan.model import PlanExecution

#: The decision-rewriting rules switched off.
NO_RULES = {"no_reversal": "off", "blocked_alternative": False}
#: The executor's corrections switched off (:mod:`rplan.physics.motion` names them).
NO_CORRECTIONS = {"heading_correction": False, "reverse_drive": False, "get_behind": False, "detour": False,
                  "push_backoff": "none"}
AGENTS = ("plan", "open_loop", "optimal_lattice")
#: How a rung runs in a default build (not an ablation run): on every episode (``main``), on the
#: seeded shared subset the plan variants run (``shared``), or not at all (``None``).
DEFAULT_BUILD = ("main", "shared", None)


@dataclass(frozen=True)
class Rung:
    """One rung: ``agent`` (:data:`AGENTS`) under the run's parameters with ``overrides``
    (:class:`~rplan.physics.params.ExecutionParams` fields), and whether and how it runs in a default
    build (``default_build``, :data:`DEFAULT_BUILD`). What it measures: ``measures``."""

    name: str
    agent: str
    overrides: dict[str, Any] = field(default_factory=dict)
    measures: str = ""
    default_build: str | None = None

    def __post_init__(self) -> None:
        if self.agent not in AGENTS:
            raise ValueError(f"rung {self.name}: unknown agent {self.agent!r} (agents: {', '.join(AGENTS)})")
        if self.default_build not in DEFAULT_BUILD:
            raise ValueError(f"rung {self.name}: default_build must be one of {DEFAULT_BUILD}")

    def params(self, base: PhysicsParams, plan: PlanExecution | None = None) -> PhysicsParams:
        """``base`` with this rung's execution overrides, run with ``plan``'s own execution (its lattice
        cell and targets' parameters; default ``base.plan``)."""
        return PhysicsParams(body=base.body, executor=replace(base.executor, **self.overrides), limits=base.limits,
                             plan=plan or base.plan)

    def describe(self) -> dict[str, Any]:
        """JSON-safe account (infinite ranges as the string ``"inf"``)."""
        ov = {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in self.overrides.items()}
        return {"name": self.name, "agent": self.agent, "overrides": ov, "measures": self.measures}


RUNGS: tuple[Rung, ...] = (
    Rung("paper_execution", "plan", {"execution": "tick"},
         "eq. 2 as written: raw 6-D state every tick, nearest filter, behaviour held while its DBM stays nearest"),
    Rung("reactive", "plan", {"perception": "raw", "target_frame": "prototype", **NO_RULES},
         "the plan in charge: raw 6-D state, nearest filter at each behaviour's completion, each behaviour a "
         "closed loop to its DBM's target (the plan's own target parameters); no snapping, no rewriting rule",
         default_build="main"),
    Rung("behaviour_faithful", "plan", {"perception": "raw", "target_frame": "prototype", **NO_RULES,
                                        **NO_CORRECTIONS},
         "the reactive rung with every executor correction off: a forward drives straight along the heading, a "
         "turn rotates in place, a push drives straight; the winning filter state says only when each ends"),
    Rung("behaviour_faithful_redecide", "plan", {"perception": "raw", "target_frame": "prototype", **NO_RULES,
                                                 **NO_CORRECTIONS, "redecide_ticks": 5},
         "the behaviour-faithful rung with the plan deciding more: consulted again every 5 control ticks while a "
         "forward runs (the same behaviour runs on, another starts there); no executor correction"),
    Rung("raw_completion", "plan", {"perception": "raw", **NO_RULES},
         "raw 6-D state, a decision when the behaviour has completed, no rewriting rule"),
    Rung("canonical_no_rules", "plan", {"range_robot_box_px": math.inf, "range_box_goal_px": math.inf, **NO_RULES},
         "canonical lattice perception (goal-anchored lattice), no range clamp, no rewriting rule"),
    Rung("default", "plan", {}, "the default execution: canonical perception, range clamp, both rules"),
    Rung("open_loop", "open_loop", {},
         "fair open loop: optimal lattice sequence of the first perceived configuration, never re-planned",
         default_build="shared"),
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
