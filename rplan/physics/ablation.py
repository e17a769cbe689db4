"""The ablation ladder: one plan, eight ways of executing it, on the same episodes and seeds.

Each rung (defined in :mod:`rplan.physics.rungs`) is a parameter set of :class:`rplan.physics.params.ExecutionParams`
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
3. ``behaviour_faithful`` -- the reactive rung with every correction of the
   executor off (:data:`rplan.physics.rungs.NO_CORRECTIONS`): a forward drives
   straight along the heading, a turn rotates in place, a push drives
   straight; the winning filter state says only when each behaviour ends;
4. ``raw_completion`` -- raw perception, decisions only when a behaviour has
   completed its lattice action, no rule rewrites a decision;
5. ``canonical_no_rules`` -- canonical lattice perception (the goal-anchored
   lattice), no range clamp and no rule that rewrites decisions;
6. ``default`` -- the run's execution parameters as they are;
7. ``open_loop`` -- the fair open loop (:class:`rplan.physics.oracle.FairOpenLoopAgent`):
   the optimal lattice sequence of the first perceived configuration;
8. ``optimal_lattice`` -- the exact optimal lattice policy executed by the
   same layer (:class:`rplan.physics.oracle.OptimalLatticeAgent`): the
   execution layer's reach, not a ceiling of any plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rplan.lattice.world import World
from rplan.physics.agents import PlanAgent
from rplan.physics.oracle import FairOpenLoopAgent, LatticeOracle, OptimalLatticeAgent
from rplan.physics.rungs import Rung, rung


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

    ``rung`` (:data:`rplan.physics.rungs.RUNG_NAMES`) is the execution, ``policy`` (:data:`POLICY_KINDS`) the plan's policy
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
