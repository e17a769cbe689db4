"""The ablation ladder: one plan, seven ways of executing it, on the same episodes and seeds.

Each rung is a parameter set of :class:`rplan.physics.params.ExecutionParams`
(over the run's own parameters) and an agent choice (:func:`make_agent`),
never code of its own:

1. ``paper_execution`` -- the paper's eq. 2 as written: the raw 6-D state
   every control tick, the nearest filter selects, its behaviour is held
   while the same DBM stays nearest (``execution = "tick"``);
2. ``reactive`` -- the plan in charge: the raw 6-D state, the nearest filter
   at each behaviour's completion, every decision the plan's own (no rule
   rewrites one), and each behaviour a closed loop to its DBM's target (the
   winning filter state's lattice transition laid on the perceived box and
   goal, :mod:`rplan.physics.targets`), with the plan's own target parameters
   (``plan.params["execution"]``, :func:`plan_overrides`);
3. ``raw_completion`` -- raw perception, decisions only when a behaviour has
   completed its lattice action, no rule rewrites a decision;
4. ``canonical_no_rules`` -- canonical lattice perception (the goal-anchored
   lattice), no range clamp and no rule that rewrites decisions;
5. ``default`` -- the run's execution parameters as they are;
6. ``open_loop`` -- the fair open loop (:class:`rplan.physics.oracle.FairOpenLoopAgent`):
   the optimal lattice sequence of the first perceived configuration;
7. ``optimal_lattice`` -- the exact optimal lattice policy executed by the
   same layer (:class:`rplan.physics.oracle.OptimalLatticeAgent`): the
   execution layer's reach, not a ceiling of any plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from rplan.lattice.world import World
from rplan.physics.agents import PlanAgent
from rplan.physics.oracle import FairOpenLoopAgent, LatticeOracle, OptimalLatticeAgent
from rplan.physics.params import PhysicsParams

#: The decision-rewriting rules switched off.
NO_RULES = {"no_reversal": "off", "blocked_alternative": False}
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


#: What a variant is: an ablation rung (``rung``) or a plan variant (the ``default`` rung over a plan).
VARIANT_KINDS = ("rung", "plan")
#: A plan variant's policy: the plan's filters or its context policy.
POLICY_KINDS = ("filter", "context")


@dataclass(frozen=True)
class Variant:
    """One validation variant, built once where the run is planned and handed as it is to every chunk
    (a frozen dataclass of primitives: it pickles to worker processes and Dask).

    ``rung`` (:data:`RUNG_NAMES`) is the execution, ``policy`` (:data:`POLICY_KINDS`) the plan's policy
    for a plan rung, ``plan_dir`` the plan; ``main`` variants run every episode, the others the shared
    subset. The oracle rungs search ``world`` (``width_px, height_px, cell, margin``) under ``angle_weight``.
    """

    name: str
    kind: str
    plan_dir: str
    rung: str = "default"
    policy: str = "filter"
    main: bool = False
    world: tuple[int, int, int, int] | None = None
    angle_weight: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in VARIANT_KINDS:
            raise ValueError(f"variant {self.name}: unknown kind {self.kind!r} (kinds: {', '.join(VARIANT_KINDS)})")
        if self.policy not in POLICY_KINDS:
            raise ValueError(f"variant {self.name}: unknown policy {self.policy!r} (policies: {', '.join(POLICY_KINDS)})")
        rung(self.rung)  # an unknown rung fails here, not in a worker

    @classmethod
    def of_rung(cls, r: Rung, plan_dir: str, world: World, angle_weight: float, main: bool = True) -> Variant:
        """Rung ``r`` as a variant of its own name: over ``plan_dir``'s filter policy, or the oracle of
        ``world`` (a :class:`rplan.lattice.world.World`) under ``angle_weight``."""
        w = (int(world.width_px), int(world.height_px), int(world.cell), int(world.margin))
        return cls(r.name, "rung", str(plan_dir), r.name, "filter", bool(main), w, float(angle_weight))

    @property
    def uses_plan(self) -> bool:
        """Whether the variant runs a plan (the oracle rungs run none)."""
        return rung(self.rung).agent == "plan"

    def search_world(self) -> World:
        """The oracle's search world."""
        if self.world is None:
            raise ValueError(f"variant {self.name}: no search world")
        return World(*self.world)
