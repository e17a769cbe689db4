"""Closed-loop check in the lattice world (regression floors measured on small worlds)."""

import numpy as np
import pandas as pd
import pytest

from rplan import plan as PL
from rplan.lattice import configurations, search, transitions
from rplan.lattice.world import World
from rplan.plan import closedloop as cl
from rplan.plan import context_policy as P
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.plan_params import ClosedLoopParams, ContextParams

# measured: World(40, 40, 20, 1), every configuration (4,608): memoryless plan 0.9931,
# context ('lower', margin 1) 0.9931, memoryless optimal-behaviour table (ceiling) 0.9800
FLOOR_PLAN = 0.99
FLOOR_CEILING = 0.975


@pytest.fixture(scope="module")
def setup():
    w = World(40, 40, 20, 1)
    cfg = configurations.enumerate_all(w)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg)], ignore_index=True)
    plan = PL.make_plan(df, w)
    opt = cl.optimal_outcomes(w, cfg)
    return w, cfg, plan, opt


class Const:
    def __init__(self, code):
        self.code = code

    def predict(self, states):
        return np.full(len(states), self.code)


def test_plan_policy_floor(setup):
    w, cfg, plan, opt = setup
    r = cl.run(FilterPolicy().fit(plan), w, cfg, optimal=opt)
    s = r.summary()
    assert s["configurations"] == len(cfg)
    assert s["success_rate"] >= FLOOR_PLAN
    assert s["cost_ratio_mean"] < 1.05
    e = r.episodes
    assert (e.cost_ratio[e.outcome == "success"] >= 1 - 1e-9).all()  # never better than optimal
    assert s["successes"] + s["dead_ends"] + s["loops"] + s["timeouts"] == len(cfg)


def test_context_policy_floor(setup):
    w, cfg, plan, opt = setup
    pol = P.ContextPolicy(ContextParams(margin=1.0, prefer="lower")).fit(plan)
    s = cl.run(pol, w, cfg, optimal=opt).summary()
    assert s["success_rate"] >= FLOOR_PLAN
    assert s["cost_ratio_mean"] < 1.05


def test_ceiling_policy(setup):
    w, cfg, plan, opt = setup
    s = cl.run(cl.ceiling_policy(w), w, cfg, optimal=opt).summary()
    assert s["success_rate"] >= FLOOR_CEILING
    assert s["cost_ratio_mean"] < 1.01


def test_failure_modes(setup):
    w, cfg, plan, opt = setup
    sub = cfg.iloc[::50]
    e = cl.run(Const(1), w, sub, optimal=opt).episodes  # always turn left: loops at once
    assert (e.outcome == "loop").all() and (e.steps == 8).all() and e.revisited.all()
    e = cl.run(Const(0), w, sub, optimal=opt).episodes  # always forward: a few lucky pushes, else the wall
    assert set(e.outcome.unique()) <= {"success", "dead_end"} and (e.outcome == "dead_end").mean() > 0.5
    # stateful policies are not stopped at a revisit: they run into the step budget
    class StatefulLeft(Const):
        def init_context(self, n):
            return np.zeros(n)

        def predict_context(self, states, ctx):
            return self.predict(states), ctx + 1

    e = cl.run(StatefulLeft(1), w, sub, optimal=opt).episodes
    assert (e.outcome == "loop").all()
    assert (e.steps == np.floor(3 * e.optimal_steps + 20)).all()


def test_sample_and_budget(setup):
    w, cfg, plan, opt = setup
    r = cl.run(FilterPolicy().fit(plan), w, cfg, ClosedLoopParams(sample=500, seed=3), optimal=opt)
    assert len(r.episodes) == 500
    r2 = cl.run(FilterPolicy().fit(plan), w, cfg, ClosedLoopParams(sample=500, seed=3), optimal=opt)
    assert r.episodes.config_id.tolist() == r2.episodes.config_id.tolist()
    assert (r.episodes.steps <= 3 * r.episodes.optimal_steps + 20).all()


def test_behaviour_purity(setup):
    from rplan.plan import backtrack as bt

    w, cfg, plan, opt = setup
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg.iloc[:400])])
    r = bt.backtrack(df)
    pur = cl.behaviour_purity(FilterPolicy().fit(plan), r.dbms())
    assert 0.9 < pur <= 1.0
