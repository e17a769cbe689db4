"""The ablation ladder: one plan, six ways of executing it, on the same episodes and seeds.

Each rung is a parameter set of :class:`rplan.physics.params.ExecutionParams`
(over the run's own parameters) and an agent choice (:func:`make_agent`),
never code of its own:

1. ``paper_execution`` -- the paper's eq. 2 as written: the raw 6-D state
   every control tick, the nearest filter selects, its behaviour is held
   while the same DBM stays nearest (``execution = "tick"``);
2. ``raw_completion`` -- raw perception, decisions only when a behaviour has
   completed its lattice action, no rule rewrites a decision;
3. ``canonical_no_rules`` -- canonical lattice perception (the goal-anchored
   lattice), no range clamp and no rule that rewrites decisions;
4. ``default`` -- the run's execution parameters as they are;
5. ``open_loop`` -- the fair open loop (:class:`rplan.physics.oracle.FairOpenLoopAgent`):
   the optimal lattice sequence of the first perceived configuration;
6. ``optimal_lattice`` -- the exact optimal lattice policy executed by the
   same layer (:class:`rplan.physics.oracle.OptimalLatticeAgent`): the
   execution layer's reach, not a ceiling of any plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from rplan.physics.agents import PlanAgent
from rplan.physics.oracle import FairOpenLoopAgent, LatticeOracle, OptimalLatticeAgent
from rplan.physics.params import PhysicsParams

#: The decision-rewriting rules switched off.
NO_RULES = {"no_reversal": "off", "blocked_alternative": False}
AGENTS = ("plan", "open_loop", "optimal_lattice")


@dataclass(frozen=True)
class Rung:
    """One rung: ``agent`` (:data:`AGENTS`) under the run's parameters with ``overrides``."""

    name: str
    agent: str
    overrides: dict[str, Any] = field(default_factory=dict)
    measures: str = ""

    def params(self, base: PhysicsParams) -> PhysicsParams:
        """``base`` with this rung's execution overrides."""
        return PhysicsParams(body=base.body, executor=replace(base.executor, **self.overrides), limits=base.limits)

    def describe(self) -> dict[str, Any]:
        """JSON-safe account (infinite ranges as the string ``"inf"``)."""
        ov = {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in self.overrides.items()}
        return {"name": self.name, "agent": self.agent, "overrides": ov, "measures": self.measures}


RUNGS: tuple[Rung, ...] = (
    Rung("paper_execution", "plan", {"execution": "tick"},
         "eq. 2 as written: raw 6-D state every tick, nearest filter, behaviour held while its DBM stays nearest"),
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


def make_agent(r: Rung, policy: Any = None, oracle: LatticeOracle | None = None) -> Any:
    """The agent of rung ``r``: ``policy`` (a plan or fitted policy) or an oracle agent."""
    if r.agent == "plan":
        if policy is None:
            raise ValueError(f"rung {r.name}: needs a plan")
        return PlanAgent(policy)
    if oracle is None:
        raise ValueError(f"rung {r.name}: needs a LatticeOracle")
    return FairOpenLoopAgent(oracle) if r.agent == "open_loop" else OptimalLatticeAgent(oracle)
