"""Assembling plans: from back-tracking and consolidation results, from transitions in one call,
and the one loop over consolidation variants with their lattice closed-loop comparison."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import pandas as pd
from threadpoolctl import threadpool_limits

import rplan.plan.backtrack as bt
import rplan.plan.closedloop as closedloop
import rplan.plan.consolidation as consolidation
import rplan.plan.context_policy as pol
from rplan.lattice.world import World
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.model import Plan, PlanExecution, jsonable, table1
from rplan.plan.plan_params import BacktrackParams, ClosedLoopParams, ConsolidationParams, ContextParams, PolicyParams


def build_plan(backtracked, consolidated, provenance: dict | None = None, angle_weight: float | None = None,
               stats: dict | None = None, execution: PlanExecution | None = None) -> Plan:
    """A plan from a :class:`~rplan.plan.backtrack.BacktrackResult` and a
    :class:`~rplan.plan.consolidation.Consolidated` (the back-tracked DBMs,
    consolidated or not); ``execution``: its behaviours' target parameters (default
    :class:`~rplan.plan.model.PlanExecution`)."""

    before = backtracked.dbms()
    cons = consolidated
    aw = cons.params.angle_weight if angle_weight is None else angle_weight
    bs = backtracked.summary()
    summary = {
        "transitions": int(bs["transitions"]),
        "sbms": int(bs["sbms"]),
        "level_sizes": [int(x) for x in bs["level_sizes"]],
        "leftovers": int(bs["leftovers"]),
        "leftover_reasons": {str(k): int(v) for k, v in bs["leftover_reasons"].items()},
        "level_differs_from_segments_to_go": bs["level_differs_from_segments_to_go"],
        "distinct_states": int(bs["distinct_states"]),
        "dbms_before": int(len(before)),
        "dbms_after": int(len(cons.dbms)),
        "prototypes": int(len(cons.prototypes)),
        "conflicting_states": int(len(backtracked.conflicts())),
    }
    params = {
        "angle_weight": float(aw),
        "backtrack": jsonable(backtracked.params),
        "consolidation": jsonable(cons.params),
        "execution": jsonable(execution or PlanExecution()),
    }
    st = {"backtrack_seconds": round(backtracked.seconds, 4), "consolidation_seconds": round(cons.seconds, 4)}
    st.update(stats or {})
    return Plan(cons.dbms, cons.prototypes, params, dict(provenance or {}), table1(before, cons.dbms), summary, st)



def make_plan(transitions: pd.DataFrame, world=None, backtrack_params=None, consolidation_params=None,
              provenance: dict | None = None, interior: bool = True) -> Plan:
    """Back-track, consolidate and assemble a plan in one call.

    ``interior`` (needs ``world``) adds the states inside each behaviour run
    to its DBM's candidate filter states (see
    :meth:`rplan.plan.backtrack.BacktrackResult.interior_states`); the condensed
    prototype selection keeps those it needs. Without them a plan built from
    few configurations cannot follow its own runs (mid-run states are far
    from every run start).
    """


    bp = backtrack_params or BacktrackParams()
    cp = consolidation_params or ConsolidationParams()
    r = bt.backtrack(transitions, bp)
    t = time.perf_counter()
    inner = None
    if interior and cp.prototypes == "condensed":
        if world is None:
            raise ValueError("interior states need the world")
        inner = r.interior_states(world)
    ti = time.perf_counter() - t
    c = consolidation.consolidate(r.dbms(), cp, interior=inner)
    plan = build_plan(r, c, provenance, stats={"interior_seconds": round(ti, 4)})
    plan.params["interior_states"] = bool(inner is not None)
    plan.summary["interior_states"] = int(0 if inner is None else len(inner))
    plan.summary["condense"] = jsonable(c.condense_info)
    plan._id = None
    return plan


# --- variants ------------------------------------------------------------------
@dataclass(frozen=True)
class Variant:
    """One consolidation variant of a plan set: its result, build time and whether interior states entered."""

    name: str
    params: ConsolidationParams
    consolidated: consolidation.Consolidated
    seconds: float
    interior: bool


def variant_params(base: ConsolidationParams, methods, default: str) -> dict:
    """``default`` -> ``base``, then one entry per scikit-learn method with only the method changed."""
    return {default: base, **{m: replace(base, method=m) for m in methods}}


def consolidate_variant(before: pd.DataFrame, name: str, prm: ConsolidationParams,
                        interior: pd.DataFrame | None = None) -> Variant:
    """One variant's consolidation; condensed prototypes see the interior states.

    KMeans takes the radius rule's cluster count per (SBM, behaviour) group, so that the two are
    comparable: :func:`rplan.plan.consolidation.consolidate`'s default, the leader clustering of the
    group at the same ``rho`` (a fraction of a second; not a second, full leader consolidation).

    On one BLAS / OpenMP thread: with its cores busy (a second variant's process beside, other work),
    scikit-learn's KMeans on these small groups spends most of its time in OpenMP waits otherwise (paper:
    7.2 s of Lloyd iterations against 0.6 s; about even on an idle machine), and one thread's centre sums
    do not depend on the machine's core count.
    """
    t = time.perf_counter()
    use = interior if prm.prototypes == "condensed" else None
    with threadpool_limits(limits=1):
        c = consolidation.consolidate(before, prm, interior=use)
    return Variant(name, prm, c, time.perf_counter() - t, use is not None)


def variant_plan(backtracked, v: Variant, provenance: dict, angle_weight: float, n_interior: int) -> Plan:
    """The plan of one variant (its provenance names the variant and method)."""
    p = build_plan(backtracked, v.consolidated, {**provenance, "variant": v.name, "method": v.params.method},
                   angle_weight=angle_weight)
    p.params["interior_states"] = v.interior
    p.summary["interior_states"] = int(n_interior if v.interior else 0)
    p._id = None
    return p


@dataclass(frozen=True)
class Comparison:
    """How the variants are compared: a lattice closed loop on the same configurations."""

    world: World
    configs: pd.DataFrame
    closed_loop: ClosedLoopParams
    optimal: pd.DataFrame
    policy: PolicyParams
    context: ContextParams


def comparison_rows(plan: Plan, v: Variant, before: pd.DataFrame, cmp: Comparison, with_context: bool) -> list[dict]:
    """One row per policy of a variant's plan (nearest filter; with ``with_context`` the context policy too)."""
    policies = {v.name: FilterPolicy(cmp.policy).fit(plan)}
    if with_context:
        policies["context"] = pol.ContextPolicy(cmp.context, cmp.policy).fit(plan)
    rows = []
    c = v.consolidated
    for pname, policy in policies.items():
        res = closedloop.run(policy, cmp.world, cmp.configs, cmp.closed_loop, optimal=cmp.optimal).summary()
        rows.append({
            "variant": pname, "method": v.params.method if pname != "context" else "leader+context",
            "plan_id": plan.plan_id, "rho": v.params.rho, "cap": v.params.cap, "dbms": int(len(c.dbms)),
            "filter_states": int(len(c.prototypes)),
            "max_filter_diameter": float(c.dbms.diameter.max()) if len(c.dbms) else 0.0,
            "behaviour_purity": closedloop.behaviour_purity(policy, before),
            "closed_loop_n": res["configurations"], "closed_loop_success": res["success_rate"],
            "cost_ratio_mean": res["cost_ratio_mean"], "dead_ends": res["dead_ends"], "loops": res["loops"],
        })
    return rows


@dataclass(frozen=True)
class Backtracked:
    """What a plan takes of a back-tracking result (:func:`build_plan`'s ``backtracked``, duck-typed):
    the DBMs, summary, conflicts, parameters and time, without the transitions (small to pickle)."""

    table: pd.DataFrame
    summary_: dict
    conflicts_: pd.DataFrame
    params: BacktrackParams
    seconds: float

    @classmethod
    def of(cls, r) -> Backtracked:
        return cls(r.dbms(), r.summary(), r.conflicts(), r.params, r.seconds)

    def dbms(self) -> pd.DataFrame:
        return self.table.copy()

    def summary(self) -> dict:
        return dict(self.summary_)

    def conflicts(self) -> pd.DataFrame:
        return self.conflicts_


@dataclass(frozen=True)
class VariantJob:
    """One variant's unit of work (:func:`run_variant`): plain, picklable inputs for a worker process."""

    name: str
    params: ConsolidationParams
    backtracked: Backtracked
    interior: pd.DataFrame | None
    cmp: Comparison
    provenance: dict
    angle_weight: float
    with_context: bool


@dataclass(frozen=True)
class VariantResult:
    name: str
    plan: Plan
    rows: list[dict]
    seconds: float  # consolidation
    n_dbms: int


def run_variant(job: VariantJob) -> VariantResult:
    """A variant's consolidation, plan and closed-loop comparison rows."""
    before = job.backtracked.dbms()
    v = consolidate_variant(before, job.name, job.params, job.interior)
    n_interior = 0 if job.interior is None else len(job.interior)
    plan = variant_plan(job.backtracked, v, job.provenance, job.angle_weight, n_interior)
    rows = comparison_rows(plan, v, before, job.cmp, with_context=job.with_context)
    return VariantResult(job.name, plan, rows, v.seconds, len(v.consolidated.dbms))


def variant_jobs(backtracked, variants: dict, default: str, cmp: Comparison, provenance: dict,
                 angle_weight: float, interior: pd.DataFrame | None = None) -> list[VariantJob]:
    """One :class:`VariantJob` per variant, in ``variants`` order; independent of each other."""
    b = backtracked if isinstance(backtracked, Backtracked) else Backtracked.of(backtracked)
    return [VariantJob(name, prm, b, interior, cmp, provenance, angle_weight, name == default)
            for name, prm in variants.items()]


def build_variants(backtracked, variants: dict, default: str, cmp: Comparison, provenance: dict,
                   angle_weight: float, interior: pd.DataFrame | None = None, log=None, map_fn=map):
    """Every variant's plan and the comparison table: ``(plans by name, comparison, build seconds by name)``.

    ``map_fn(run_variant, jobs)`` runs the variants' :class:`VariantJob`; the default, builtin ``map``,
    runs them here one after the other; a process pool's map (:mod:`pipeline.plan_pool`) runs them
    side by side. Either gives the same plans and table, in ``variants`` order.
    """
    jobs = variant_jobs(backtracked, variants, default, cmp, provenance, angle_weight, interior)
    plans, rows, seconds = {}, [], {}
    for r in map_fn(run_variant, jobs):
        plans[r.name] = r.plan
        seconds[r.name] = round(r.seconds, 3)
        rows += r.rows
        if log is not None:
            log(f"variant {r.name}: {r.n_dbms:,} DBMs, closed-loop success {r.rows[0]['closed_loop_success']:.4f}")
    return plans, pd.DataFrame(rows), seconds
