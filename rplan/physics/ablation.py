"""The ablation ladder: one plan, several ways of executing it, on the same episodes and seeds.

Each rung is a row of :data:`rplan.physics.rungs.RUNGS` (what it measures is said there, once): a
parameter set of :class:`rplan.physics.params.ExecutionParams` over the run's own parameters and an
agent, never code of its own. A validation :class:`Variant` is a rung over a plan; its
:meth:`Variant.make` builds the agent and the physics parameters it runs under (the plan's own
execution, :class:`rplan.plan.model.PlanExecution`, included), for the pipeline and the bench
scripts alike.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from rplan.lattice.world import World
from rplan.physics.agents import PlanAgent
from rplan.physics.oracle import FairOpenLoopAgent, LatticeOracle, OptimalLatticeAgent
from rplan.physics.params import PhysicsParams
from rplan.physics.rungs import Rung, rung
from rplan.plan.context_policy import ContextPolicy
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.io import load_plan
from rplan.plan.model import Plan, PlanExecution
from rplan.plan.plan_params import PolicyParams


def _oracle_agent(r: Rung, oracle: LatticeOracle) -> Any:
    return FairOpenLoopAgent(oracle) if r.agent == "open_loop" else OptimalLatticeAgent(oracle)


@lru_cache(maxsize=8)
def _fitted(plan_dir: str, kind: str, online: bool) -> Any:
    """One fitted policy per process, plan and kind (loading and fitting a plan takes about a second)."""
    return fit_policy(load_plan(plan_dir), kind, online)


@lru_cache(maxsize=4)
def _oracle(world: tuple, angle_weight: float) -> LatticeOracle:
    """One :class:`LatticeOracle` per process and search world (its goal tables are cached)."""
    return LatticeOracle(World(*world), angle_weight)


def plan_execution(policy: Any) -> PlanExecution:
    """The plan's own execution a policy carries: a fitted policy's ``execution_``, an exported plan's
    agent's ``execution`` (in ``plan.params["execution"]``'s form; the defaults when it states none)."""
    if hasattr(policy, "execution_"):
        return policy.execution_
    return PlanExecution.of({"execution": getattr(policy, "execution", None)})


def fit_policy(plan: Plan, kind: str = "filter", online: bool = False) -> Any:
    """A plan's policy of ``kind`` (:data:`POLICY_KINDS`), growing online (the agent's
    ``partial_fit`` after each decision) when ``online``."""
    params = PolicyParams(online=online)
    return ContextPolicy(policy_params=params).fit(plan) if kind == "context" else FilterPolicy(params).fit(plan)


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

    def make(self, base: PhysicsParams, plan: Any = None, online: bool = False) -> tuple[Any, PhysicsParams]:
        """The agent and physics parameters of this variant: its rung's overrides over ``base``, run
        with the plan's own execution (its lattice cell and target parameters), by the plan's policy
        (``policy``) or, for an oracle rung, by the search world's oracle (in the world's cell).

        ``plan``: a :class:`~rplan.plan.model.Plan` or an already fitted policy to run instead of
        ``plan_dir``'s (which is loaded and fitted once per process). ``online``: the policy grows
        during the episodes (a copy of its own, so that nothing leaks between calls).
        """
        r = rung(self.rung)
        if r.agent != "plan":
            w = self.search_world()
            if self.angle_weight is None:
                raise ValueError(f"variant {self.name}: rung {r.name} needs a search world and angle_weight")
            oracle = _oracle(tuple(self.world), float(self.angle_weight))
            return _oracle_agent(r, oracle), r.params(base, PlanExecution(cell_px=float(w.cell)))
        if plan is None:
            policy = _fitted(self.plan_dir, self.policy, bool(online))
            policy = copy.deepcopy(policy) if online else policy  # online learning must not leak across chunks
        elif isinstance(plan, Plan):
            policy = fit_policy(plan, self.policy, online)
        else:
            policy = plan
        return PlanAgent(policy), r.params(base, plan_execution(policy))

    @property
    def uses_plan(self) -> bool:
        """Whether the variant runs a plan (the oracle rungs run none)."""
        return rung(self.rung).agent == "plan"

    def search_world(self) -> World:
        """The oracle's search world."""
        if self.world is None:
            raise ValueError(f"variant {self.name}: rung {self.rung} needs a search world and angle_weight")
        return World(*self.world)
