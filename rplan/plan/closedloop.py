"""Closed-loop check of a policy in the lattice world.

From each initial configuration the robot repeatedly perceives its 6-D state
(:func:`rplan.lattice.cspace.features` of the world poses), asks the policy for a
behaviour and applies one :meth:`rplan.lattice.world.World.step`; all configurations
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
from scipy.spatial import cKDTree

from rplan.lattice import configurations, cspace, search
from rplan.lattice.world import HEADING_DEG, World
from rplan.plan.backtrack_levels import quantise, state_ids
from rplan.plan.plan_params import ClosedLoopParams

SUCCESS, DEAD_END, LOOP, TIMEOUT = "success", "dead_end", "loop", "timeout"
OUTCOMES = (SUCCESS, DEAD_END, LOOP, TIMEOUT)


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


class _LockStep:
    """Every episode's world pose, step count, cost and visited states, advanced together."""

    def __init__(self, world: World, c: pd.DataFrame, budget: np.ndarray) -> None:
        self.world = world
        self.ri, self.rj = c.robot_i.to_numpy(np.int64).copy(), c.robot_j.to_numpy(np.int64).copy()
        self.k = c.heading.to_numpy(np.int64).copy()
        self.bi, self.bj = c.box_i.to_numpy(np.int64).copy(), c.box_j.to_numpy(np.int64).copy()
        self.gi, self.gj = c.goal_i.to_numpy(np.int64), c.goal_j.to_numpy(np.int64)
        n = len(c)
        self.budget = budget
        self.outcome = np.full(n, "", dtype=object)
        self.steps = np.zeros(n, dtype=np.int64)
        self.cost = np.zeros(n)
        self.revisited = np.zeros(n, dtype=bool)
        self.tmax = int(budget.max()) if n else 0
        self.hist = np.empty((n, self.tmax + 1), dtype=np.int64)  # world-state history per episode
        self.hist[:, 0] = world.encode(self.ri, self.rj, self.k, self.bi, self.bj)

    def features(self, idx: np.ndarray) -> np.ndarray:
        w = self.world
        return cspace.features(
            np.stack([self.ri[idx] * w.cell, self.rj[idx] * w.cell], axis=-1).astype(float),
            self.k[idx] * HEADING_DEG,
            np.stack([self.bi[idx] * w.cell, self.bj[idx] * w.cell], axis=-1).astype(float),
            np.stack([self.gi[idx] * w.cell, self.gj[idx] * w.cell], axis=-1).astype(float),
        )

    def finish(self, active: np.ndarray) -> np.ndarray:
        """Mark successes and exhausted budgets among ``active``; the mask of those still running."""
        done = (self.bi[active] == self.gi[active]) & (self.bj[active] == self.gj[active])
        self.outcome[active[done]] = SUCCESS
        over = ~done & (self.steps[active] >= self.budget[active])
        self.outcome[active[over]] = np.where(self.revisited[active[over]], LOOP, TIMEOUT)
        return ~(done | over)

    def step(self, active: np.ndarray, cur: np.ndarray, codes: np.ndarray, t: int, angle_weight: float):
        """Apply one behaviour per active episode: ``(ok, seen, next features of the ok ones)``."""
        w = self.world
        nri, nrj, nk, nbi, nbj, ok = w.step(self.ri[active], self.rj[active], self.k[active], self.bi[active],
                                            self.bj[active], codes)
        self.outcome[active[~ok]] = DEAD_END
        a = active[ok]
        self.ri[a], self.rj[a], self.k[a], self.bi[a], self.bj[a] = nri[ok], nrj[ok], nk[ok], nbi[ok], nbj[ok]
        nxt = self.features(a)
        self.cost[a] += cspace.distance(cur[ok], nxt, angle_weight)
        self.steps[a] += 1
        code = w.encode(self.ri[a], self.rj[a], self.k[a], self.bi[a], self.bj[a])
        in_hist = t + 1 <= self.tmax
        seen = (self.hist[a, : t + 1] == code[:, None]).any(axis=1) if in_hist else np.zeros(len(a), bool)
        self.revisited[a] |= seen
        if in_hist:
            self.hist[a, t + 1] = code
        return ok, seen, nxt


def _episodes(c: pd.DataFrame, ls: _LockStep) -> pd.DataFrame:
    opt_cost = c.optimal_cost.to_numpy(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(ls.outcome == SUCCESS, np.where(opt_cost > 0, ls.cost / opt_cost, 1.0), np.nan)
    return pd.DataFrame({
        "config_id": c.config_id.to_numpy(),
        "outcome": pd.Categorical(ls.outcome, categories=list(OUTCOMES)),
        "steps": ls.steps,
        "cost": ls.cost,
        "optimal_steps": c.optimal_steps.to_numpy(np.int64),
        "optimal_cost": opt_cost,
        "cost_ratio": ratio,
        "revisited": ls.revisited,
    })


def run(policy, world: World, configs: pd.DataFrame, params: ClosedLoopParams = ClosedLoopParams(),
        optimal: pd.DataFrame | None = None) -> ClosedLoopResult:
    """Run ``policy`` from every configuration of ``configs`` (see module doc).

    ``optimal`` (``config_id, optimal_steps, optimal_cost``) is computed with
    the exact solver when not given. Configurations without a solution are
    dropped (there is nothing to compare against).
    """
    t0 = time.perf_counter()
    aw = world.default_angle_weight if params.angle_weight is None else params.angle_weight
    if params.sample is not None and params.sample < len(configs):
        configs = configurations.subsample(configs, params.sample, np.random.default_rng(params.seed))
        configs = configs.reset_index(drop=True)
    if optimal is None:
        optimal = optimal_outcomes(world, configs, aw)
    c = configs.merge(optimal, on="config_id", how="left", validate="one_to_one")
    c = c[np.isfinite(c.optimal_cost.to_numpy(float))].reset_index(drop=True)
    stateful = _is_stateful(policy)
    stop_on_revisit = (not stateful) if params.stop_on_revisit is None else params.stop_on_revisit
    budget = np.floor(params.step_factor * c.optimal_steps.to_numpy(float) + params.step_slack).astype(np.int64)
    ls = _LockStep(world, c, budget)
    active = np.arange(len(c))
    ctx = policy.init_context(len(c)) if stateful else None
    cur = ls.features(active)
    decisions, t = 0, 0
    while active.size:
        keep = ls.finish(active)  # success check before deciding
        active, cur = active[keep], cur[keep]
        ctx = ctx[keep] if stateful else None
        if not active.size:
            break
        codes, ctx = policy.predict_context(cur, ctx) if stateful else (policy.predict(cur), None)
        decisions += len(active)
        ok, seen, nxt = ls.step(active, cur, np.asarray(codes, dtype=np.int64), t, aw)
        keep = ok.copy()
        if stop_on_revisit:
            loop_now = np.zeros(len(active), dtype=bool)
            loop_now[np.flatnonzero(ok)[seen]] = True
            ls.outcome[active[loop_now]] = LOOP
            keep &= ~loop_now
        active, cur = active[keep], nxt[keep[ok]]
        ctx = ctx[keep] if stateful else None
        t += 1
    return ClosedLoopResult(_episodes(c, ls), time.perf_counter() - t0, decisions)


class StateTablePolicy:
    """Memoryless lookup table: quantised 6-D state -> behaviour (majority).

    Built by :func:`ceiling_policy` from every world state of every goal, it
    is the best any memoryless policy on the 6-D state can do; unknown states
    get the behaviour of the nearest known state under the Euclidean metric
    of the raw features (never happens in the lattice world it was built on).
    """

    def __init__(self, states: np.ndarray, codes: np.ndarray, tolerance: float = 1e-6) -> None:
        self.tolerance = tolerance
        self.states_ = np.asarray(states, float)
        self.codes_ = np.asarray(codes, np.int8)
        self._tree = cKDTree(self.states_)

    def __getstate__(self):
        d = self.__dict__.copy()
        d.pop("_tree", None)
        return d

    def __setstate__(self, d):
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
    aw = world.default_angle_weight if angle_weight is None else angle_weight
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
    "ClosedLoopResult", "run", "optimal_outcomes", "ceiling_policy", "StateTablePolicy",
    "SUCCESS", "DEAD_END", "LOOP", "TIMEOUT", "behaviour_purity",
]


def behaviour_purity(plan_policy, dbms: pd.DataFrame) -> float:
    """Support-weighted share of back-tracked transitions whose start state the
    policy sends to a DBM of the transition's own behaviour.

    ``dbms`` is :meth:`rplan.plan.backtrack.BacktrackResult.dbms` (one row per
    distinct (SBM, behaviour, state) with its support). States that start
    transitions of several behaviours cap it below 1 for any policy.
    """
    x = dbms[list(cspace.STATE_COLUMNS)].to_numpy(float)
    pred = np.asarray(plan_policy.predict(x))
    w = dbms.support.to_numpy(float)
    return float((w * (pred == dbms.behaviour_code.to_numpy())).sum() / w.sum()) if len(w) else float("nan")
