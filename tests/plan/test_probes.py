"""Choice probes: each replaces the plan's decision as its kind says, deterministically, and runs in physics."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from test_policy import random_plan

from rplan.physics.ablation import Variant
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import run_chunk
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.plan_params import PolicyParams
from rplan.plan.probes import PROBE_KINDS, ChoiceProbe


@pytest.fixture(scope="module")
def fitted():
    plan, states = random_plan(np.random.default_rng(3), 60)
    return FilterPolicy(PolicyParams()).fit(plan), states


def _queries(states, n=40):
    q = states[:n].copy()
    q[:, 0::2] += 0.7  # off the filter states
    return q


def test_an_unknown_probe_is_one_clear_error(fitted):
    with pytest.raises(ValueError, match="unknown probe 'best'"):
        ChoiceProbe(fitted[0], "best")


@pytest.mark.parametrize("kind", PROBE_KINDS)
def test_each_probe_answers_what_its_kind_says(fitted, kind):
    pol, states = fitted
    probe = ChoiceProbe(pol, kind, seed=5)
    changed = 0
    for s in _queries(states):
        b, info = probe.step(s)
        own = pol.step(s)[1]
        g, h = own["dbm_index"], info["dbm_index"]
        assert b == pol.dbm_behaviour_[h] and info["target"] == pol.target_state(info["prototype"])
        if kind == "random_state":
            assert h == g
        if kind == "random_dbm":
            assert pol.dbm_behaviour_[h] == pol.dbm_behaviour_[g]
            assert h != g or (pol.dbm_behaviour_ == pol.dbm_behaviour_[g]).sum() == 1
        if kind == "nearest_other_dbm":
            assert h != g
        changed += (h, info["prototype"]) != (g, own["prototype"])
    assert changed >= 10  # a probe that mostly returned the plan's own choice would probe nothing


@pytest.mark.parametrize("kind", PROBE_KINDS)
def test_a_probe_depends_on_its_seed_and_the_state_only(fitted, kind):
    pol, states = fitted
    q = _queries(states)
    a = [ChoiceProbe(pol, kind, seed=5).step(s)[1] for s in q]
    b = [ChoiceProbe(pol, kind, seed=5).step(s)[1] for s in q[::-1]][::-1]
    assert a == b
    if kind != "nearest_other_dbm":
        c = [ChoiceProbe(pol, kind, seed=6).step(s)[1] for s in q]
        assert a != c


def test_a_probe_runs_a_rung_in_physics_and_logs_its_decisions_as_the_agents(fitted):
    pol, _ = fitted
    probe = ChoiceProbe(pol, "random_dbm", seed=1)
    configs = pd.DataFrame({"robot_x": [10.0], "robot_y": [40.0], "heading_deg": [0.0], "box_x": [50.0],
                            "box_y": [40.0], "goal_x": [120.0], "goal_y": [50.0], "suite": ["unseen"]})
    agent, params = Variant("reactive", "rung", "", "reactive").make(PhysicsParams(), plan=probe)
    m, _ = run_chunk(configs, [0], agent, params, seed=0)
    assert len(m) == 1 and m["decisions"].iloc[0] >= 1
    assert m["prov_plan"].iloc[0] == m["decisions"].iloc[0]
