"""Closed-loop check of a policy in the lattice world.

From each initial configuration the robot repeatedly perceives its 6-D state
(:func:`rplan.cspace.features` of the world poses), asks the policy for a
behaviour and applies one :meth:`rplan.world.World.step`; all configurations
advance in lock-step, vectorised.

Outcomes per configuration:

* ``success``: the box is on the goal within ``step_factor * optimal_steps +
  step_slack`` steps (3x + 20 by default);
* ``dead_end``: the policy chose a behaviour that is not applicable (robot or
  box would leave the world); the episode ends there;
* ``loop``: the robot revisited a world state (robot pose, heading, box). For a
  memoryless policy that is an endless loop, so the episode ends at the first
  revisit; a stateful policy may still leave a revisited state, so it goes on
  and ``loop`` is its outcome only if it never succeeds;
* ``timeout``: none of the above within the step budget.

Cost is the sum of the configuration-space distance between consecutive
states (as the search's step cost); ``cost_ratio`` = cost / optimal cost on
successes.

Policies are duck-typed: anything with ``predict(states (n, 6)) -> codes`` is
memoryless. A stateful policy also has ``init_context(n) -> context`` and
``predict_context(states, context) -> (codes, context)``, a per-episode
context array that the runner carries (and subsets as episodes end).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import cspace, search
from .world import HEADING_DEG, World

SUCCESS, DEAD_END, LOOP, TIMEOUT = "success", "dead_end", "loop", "timeout"
OUTCOMES = (SUCCESS, DEAD_END, LOOP, TIMEOUT)


@dataclass(frozen=True)
class ClosedLoopParams:
    """Parameters of :func:`run`.

    step_factor, step_slack
        Step budget ``step_factor * optimal_steps + step_slack`` (the issue's
        "3x optimal steps + 20").
    angle_weight
        lambda of :func:`rplan.cspace.distance` for the cost (``None``: the
        world's ``cell / 45``, as the search).
    sample
        ``None`` runs every configuration given; an int runs a seeded sample of
        that many (``seed``).
    stop_on_revisit
        ``None``: end an episode at its first revisit only for memoryless
        policies (where it is certain to loop); True / False force it.
    """

    step_factor: float = 3.0
    step_slack: int = 20
    angle_weight: float | None = None
    sample: int | None = None
    seed: int = 0
    stop_on_revisit: bool | None = None


@dataclass
class ClosedLoopResult:
    episodes: pd.DataFrame  # one row per configuration
    seconds: float
    decisions: int  # policy calls summed over states

    def summary(self) -> dict:
        e = self.episodes
        n = len(e)
        ok = e.outcome == SUCCESS
        cr = e.cost_ratio[ok]
        out = {
            "configurations": n,
            "success_rate": float(ok.mean()) if n else float("nan"),
            "successes": int(ok.sum()),
            **{f"{o}s" if o != LOOP else "loops": int((e.outcome == o).sum()) for o in (DEAD_END, LOOP, TIMEOUT)},
            "revisited": int(e.revisited.sum()),
            "cost_ratio_mean": float(cr.mean()) if len(cr) else float("nan"),
            "cost_ratio_median": float(cr.median()) if len(cr) else float("nan"),
            "cost_ratio_p95": float(cr.quantile(0.95)) if len(cr) else float("nan"),
            "cost_ratio_max": float(cr.max()) if len(cr) else float("nan"),
            "optimal_on_success": float((cr <= 1 + 1e-9).mean()) if len(cr) else float("nan"),
            "seconds": round(self.seconds, 3),
            "decisions_per_s": round(self.decisions / self.seconds) if self.seconds > 0 else None,
        }
        out["dead_ends"] = out.pop("dead_ends")
        return out


def optimal_outcomes(world: World, configs: pd.DataFrame, angle_weight: float | None = None) -> pd.DataFrame:
    """``config_id, optimal_steps, optimal_cost`` from the exact solver."""
    parts = search.solve(world, configs, solver="exact", angle_weight=angle_weight)
    return pd.DataFrame({
        "config_id": np.concatenate([p.config_ids for p in parts]),
        "optimal_steps": np.concatenate([p.steps for p in parts]),
        "optimal_cost": np.concatenate([p.cost for p in parts]),
    })


def _is_stateful(policy) -> bool:
    return hasattr(policy, "predict_context") and hasattr(policy, "init_context")


def run(policy, world: World, configs: pd.DataFrame, params: ClosedLoopParams = ClosedLoopParams(),
        optimal: pd.DataFrame | None = None) -> ClosedLoopResult:
    """Run ``policy`` from every configuration of ``configs`` (see module doc).

    ``optimal`` (``config_id, optimal_steps, optimal_cost``) is computed with
    the exact solver when not given. Configurations without a solution are
    dropped (there is nothing to compare against).
    """
    t0 = time.perf_counter()
    aw = world.cell / HEADING_DEG if params.angle_weight is None else params.angle_weight
    if params.sample is not None and params.sample < len(configs):
        rng = np.random.default_rng(params.seed)
        idx = np.sort(rng.choice(len(configs), size=params.sample, replace=False))
        configs = configs.iloc[idx].reset_index(drop=True)
    if optimal is None:
        optimal = optimal_outcomes(world, configs, aw)
    c = configs.merge(optimal, on="config_id", how="left", validate="one_to_one")
    c = c[np.isfinite(c.optimal_cost.to_numpy(float))].reset_index(drop=True)
    n = len(c)
    stateful = _is_stateful(policy)
    stop_on_revisit = (not stateful) if params.stop_on_revisit is None else params.stop_on_revisit

    ri = c.robot_i.to_numpy(np.int64).copy()
    rj = c.robot_j.to_numpy(np.int64).copy()
    k = c.heading.to_numpy(np.int64).copy()
    bi = c.box_i.to_numpy(np.int64).copy()
    bj = c.box_j.to_numpy(np.int64).copy()
    gi = c.goal_i.to_numpy(np.int64)
    gj = c.goal_j.to_numpy(np.int64)
    budget = np.floor(params.step_factor * c.optimal_steps.to_numpy(float) + params.step_slack).astype(np.int64)
    outcome = np.full(n, "", dtype=object)
    steps = np.zeros(n, dtype=np.int64)
    cost = np.zeros(n)
    revisited = np.zeros(n, dtype=bool)
    tmax = int(budget.max()) if n else 0
    hist = np.empty((n, tmax + 1), dtype=np.int64)  # world-state history per episode

    def feats(idx):
        return cspace.features(
            np.stack([ri[idx] * world.cell, rj[idx] * world.cell], axis=-1).astype(float),
            k[idx] * HEADING_DEG,
            np.stack([bi[idx] * world.cell, bj[idx] * world.cell], axis=-1).astype(float),
            np.stack([gi[idx] * world.cell, gj[idx] * world.cell], axis=-1).astype(float),
        )

    active = np.arange(n)
    ctx = policy.init_context(n) if stateful else None
    cur = feats(active)
    hist[:, 0] = world.encode(ri, rj, k, bi, bj)
    decisions = 0
    t = 0
    while active.size:
        # success check before deciding
        done = (bi[active] == gi[active]) & (bj[active] == gj[active])
        outcome[active[done]] = SUCCESS
        over = ~done & (steps[active] >= budget[active])
        outcome[active[over]] = np.where(revisited[active[over]], LOOP, TIMEOUT)
        keep = ~(done | over)
        active, cur = active[keep], cur[keep]
        if stateful:
            ctx = ctx[keep]
        if not active.size:
            break
        if stateful:
            codes, ctx = policy.predict_context(cur, ctx)
        else:
            codes = policy.predict(cur)
        codes = np.asarray(codes, dtype=np.int64)
        decisions += len(active)
        nri, nrj, nk, nbi, nbj, ok = world.step(ri[active], rj[active], k[active], bi[active], bj[active], codes)
        outcome[active[~ok]] = DEAD_END
        a = active[ok]
        ri[a], rj[a], k[a], bi[a], bj[a] = nri[ok], nrj[ok], nk[ok], nbi[ok], nbj[ok]
        nxt = feats(a)
        cost[a] += cspace.distance(cur[ok], nxt, aw)
        steps[a] += 1
        code = world.encode(ri[a], rj[a], k[a], bi[a], bj[a])
        seen = (hist[a, : t + 1] == code[:, None]).any(axis=1) if t + 1 <= tmax else np.zeros(len(a), bool)
        revisited[a] |= seen
        if t + 1 <= tmax:
            hist[a, t + 1] = code
        keep = ok.copy()
        if stop_on_revisit:
            loop_now = np.zeros(len(active), dtype=bool)
            loop_now[np.flatnonzero(ok)[seen]] = True
            outcome[active[loop_now]] = LOOP
            keep &= ~loop_now
        active = active[keep]
        cur = nxt[keep[ok]]
        if stateful:
            ctx = ctx[keep]
        t += 1
    seconds = time.perf_counter() - t0
    opt_cost = c.optimal_cost.to_numpy(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(outcome == SUCCESS, np.where(opt_cost > 0, cost / opt_cost, 1.0), np.nan)
    episodes = pd.DataFrame({
        "config_id": c.config_id.to_numpy(),
        "outcome": pd.Categorical(outcome, categories=list(OUTCOMES)),
        "steps": steps,
        "cost": cost,
        "optimal_steps": c.optimal_steps.to_numpy(np.int64),
        "optimal_cost": opt_cost,
        "cost_ratio": ratio,
        "revisited": revisited,
    })
    return ClosedLoopResult(episodes, seconds, decisions)


class StateTablePolicy:
    """Memoryless lookup table: quantised 6-D state -> behaviour (majority).

    Built by :func:`ceiling_policy` from every world state of every goal, it
    is the best any memoryless policy on the 6-D state can do; unknown states
    get the behaviour of the nearest known state under the Euclidean metric
    of the raw features (never happens in the lattice world it was built on).
    """

    def __init__(self, states: np.ndarray, codes: np.ndarray, tolerance: float = 1e-6) -> None:
        from scipy.spatial import cKDTree

        self.tolerance = tolerance
        self.states_ = np.asarray(states, float)
        self.codes_ = np.asarray(codes, np.int8)
        self._tree = cKDTree(self.states_)

    def __getstate__(self):
        d = self.__dict__.copy()
        d.pop("_tree", None)
        return d

    def __setstate__(self, d):
        from scipy.spatial import cKDTree

        self.__dict__.update(d)
        self._tree = cKDTree(self.states_)

    def predict(self, states: np.ndarray) -> np.ndarray:
        _, i = self._tree.query(np.asarray(states, float), k=1, workers=-1)
        return self.codes_[i]


def ceiling_policy(world: World, angle_weight: float | None = None, tie_tolerance: float = 1e-7) -> StateTablePolicy:
    """The memoryless ceiling: every world state's 6-D state -> its optimal behaviour.

    For every goal on the map, every valid non-goal world state with a
    solution votes its optimal (greedy, forward < left < right on ties)
    behaviour for its quantised 6-D state; the majority wins (ties: lower code).
    """
    from .backtrack import quantise, state_ids

    aw = world.cell / HEADING_DEG if angle_weight is None else angle_weight
    feats, acts = [], []
    for gi_ in range(world.nx_map):
        for gj_ in range(world.ny_map):
            g = search.goal_graph(world, gi_, gj_, aw)
            v = search.cost_to_go(g)
            a = search.greedy_actions(g, v, tie_tolerance)
            ok = (a >= 0) & world.valid_states
            feats.append(g.features[ok])
            acts.append(a[ok])
    f = np.concatenate(feats)
    a = np.concatenate(acts).astype(np.int64)
    (ids,), m = state_ids(quantise(f, 1e-6))
    votes = np.zeros((m, 3), dtype=np.int64)
    np.add.at(votes, (ids, a), 1)
    best = np.argmax(votes, axis=1)
    _, first = np.unique(ids, return_index=True)
    return StateTablePolicy(f[first], best[ids[first]])


__all__ = [
    "ClosedLoopParams", "ClosedLoopResult", "run", "optimal_outcomes", "ceiling_policy", "StateTablePolicy",
    "SUCCESS", "DEAD_END", "LOOP", "TIMEOUT", "behaviour_purity", "compare_variants",
]


def behaviour_purity(plan_policy, dbms: pd.DataFrame) -> float:
    """Support-weighted share of back-tracked transitions whose start state the
    policy sends to a DBM of the transition's own behaviour.

    ``dbms`` is :meth:`rplan.backtrack.BacktrackResult.dbms` (one row per
    distinct (SBM, behaviour, state) with its support). States that start
    transitions of several behaviours cap it below 1 for any policy.
    """
    x = dbms[list(cspace.STATE_COLUMNS)].to_numpy(float)
    pred = np.asarray(plan_policy.predict(x))
    w = dbms.support.to_numpy(float)
    return float((w * (pred == dbms.behaviour_code.to_numpy())).sum() / w.sum()) if len(w) else float("nan")


def compare_variants(backtracked, world: World, configs: pd.DataFrame, variants: dict,
                     closed_loop: ClosedLoopParams = ClosedLoopParams(sample=20000),
                     optimal: pd.DataFrame | None = None, provenance: dict | None = None,
                     embedding_scale: float = 1.0) -> pd.DataFrame:
    """One row per consolidation variant: DBMs, filter states, largest distance
    inside a filter (diameter), behaviour purity, build time, closed-loop
    success and cost ratio of the nearest-filter policy.

    ``variants`` maps a name to :class:`rplan.consolidation.ConsolidationParams`.
    KMeans variants get the leader cluster count of the same ``rho`` per
    (SBM, behaviour) group so that the two are comparable.
    """
    from . import consolidation, plan as planmod, policy

    before = backtracked.dbms()
    if optimal is None:
        sub = configs
        if closed_loop.sample is not None and closed_loop.sample < len(configs):
            rng = np.random.default_rng(closed_loop.seed)
            sub = configs.iloc[np.sort(rng.choice(len(configs), size=closed_loop.sample, replace=False))]
        optimal = optimal_outcomes(world, sub, closed_loop.angle_weight)
    leader_counts: dict[float, dict] = {}
    rows = []
    for name, prm in variants.items():
        nc = None
        if prm.method == "kmeans":
            if prm.rho not in leader_counts:
                lc = consolidation.consolidate(before, consolidation.ConsolidationParams(
                    rho=prm.rho, angle_weight=prm.angle_weight, prototypes="maximin", cap=1))
                leader_counts[prm.rho] = {(int(r.sbm), int(r.behaviour_code)): int(r.clusters)
                                          for r in lc.group_seconds.itertuples(index=False)}
            nc = leader_counts[prm.rho]
        t = time.perf_counter()
        cons = consolidation.consolidate(before, prm, n_clusters=nc, embedding_scale=embedding_scale)
        build_s = time.perf_counter() - t
        plan = planmod.build_plan(backtracked, cons, provenance or {})
        pol = policy.FilterPolicy().fit(plan)
        res = run(pol, world, configs, closed_loop, optimal=optimal).summary()
        rows.append({
            "variant": name, "method": prm.method, "rho": prm.rho, "prototypes_mode": prm.prototypes,
            "cap": prm.cap, "dbms": len(cons.dbms), "filter_states": len(cons.prototypes),
            "max_filter_diameter": float(cons.dbms.diameter.max()) if len(cons.dbms) else 0.0,
            "behaviour_purity": behaviour_purity(pol, before),
            "build_s": round(build_s, 3), "success_rate": res["success_rate"],
            "cost_ratio_mean": res["cost_ratio_mean"], "dead_ends": res["dead_ends"], "loops": res["loops"],
            "condense_disagreements": cons.condense_info.get("disagreements"),
        })
    return pd.DataFrame(rows)
