"""The training runner (rplan.physics.training): the training suite, one episode as run_episode runs it,
and growth runs that are deterministic and independent of how a batch is split."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from rplan import plan as PL
from rplan.export import btcpp
from rplan.export.engine import BTCppAgent
from rplan.export.pytrees import PyTreesAgent
from rplan.lattice import configurations, search, transitions
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import World
from rplan.physics import training
from rplan.physics.ablation import Variant
from rplan.physics.agents import run_episode
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import episode_seed, run_chunk
from rplan.physics.suites import unseen_suite
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.growth import TARGET_COLUMNS, growth_rule
from rplan.plan import search_label
from rplan.plan.plan_params import PolicyParams
from rplan.plan.io import INLINE_LIMIT
from tests.plan.test_search_label import full_search_runs

WORLD = World(40, 40, 20, 1)
BOUNDS = (0.0, 0.0, 40.0, 40.0)


@pytest.fixture(scope="module")
def small_plan():
    cfg = configurations.enumerate_all(WORLD)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(WORLD, cfg)], ignore_index=True)
    return PL.make_plan(df, WORLD)


def test_training_suite_takes_turns_and_refuses_reporting_seeds():
    s = training.training_suite(["unseen", "outside_map"], 7, 3)
    assert s.suite.tolist() == ["unseen", "outside_map"] * 3 + ["unseen"]
    assert s.config_index.tolist() == list(range(7))
    pd.testing.assert_frame_equal(s, training.training_suite(["unseen", "outside_map"], 7, 3))
    # the outside_map subsets take turns too, so a run's first episodes hold both
    out = training.training_suite(["outside_map"], 5, 3)
    assert out.subset.tolist() == ["robot_outside", "robot_box_outside"] * 2 + ["robot_outside"]
    # a run is the first episodes of any longer run (its chunks drawn alone), so a checkpoint is reproducible
    long = training.training_suite(["outside_map", "outside_map", "unseen"], 230, 3)
    short = training.training_suite(["outside_map", "outside_map", "unseen"], 100, 3)
    pd.testing.assert_frame_equal(short, long.iloc[:100])
    assert long.drop(columns="config_index").duplicated().sum() == 0  # no chunk repeats another
    with pytest.raises(ValueError, match="tuning seed"):
        training.training_suite(["unseen"], 5, 1000)
    with pytest.raises(ValueError, match="choose from"):
        training.training_suite(["robustness"], 5, 0)


def test_a_training_episode_is_run_episodes_episode(small_plan):
    params = training.training_params(PhysicsParams(), small_plan)
    configs = training.training_suite(["unseen"], 4, 0, BOUNDS)
    policy = FilterPolicy().fit(small_plan)
    for i in range(len(configs)):
        cfg = EpisodeConfig.from_mapping(configs.iloc[i])
        ep = training.run_training_episode(cfg, policy, params, np.random.default_rng(episode_seed(0, i)), i)
        ref = run_episode(cfg, FilterPolicy().fit(small_plan), params, np.random.default_rng(episode_seed(0, i)))
        assert ep.success == ref.success and len(ep) == ref.decisions
        assert np.all(np.diff(ep.ticks) > 0) and (len(ep) == 0 or ep.ticks[0] == 0)
        assert np.all(ep.dbm_index >= 0) and np.all(ep.target_index < len(policy.prototypes_))


def test_growth_is_deterministic_and_independent_of_the_split(small_plan):
    configs = training.training_suite(["unseen"], 12, 0, BOUNDS)
    rule = growth_rule("success_gated")
    runs = [training.grow(small_plan, rule, configs, PhysicsParams(), np.random.default_rng(5), batch=4, block=4,
                          workers=w) for w in (1, 2, 1)]
    for r in runs[1:]:
        pd.testing.assert_frame_equal(r.additions, runs[0].additions)
        pd.testing.assert_frame_equal(r.curve, runs[0].curve)
    assert runs[0].curve.episodes.tolist() == [4, 4, 4]
    assert runs[0].curve.successes.sum() == runs[0].episodes.success.sum()
    ok = set(runs[0].episodes.episode[runs[0].episodes.success])
    assert set(runs[0].additions.episode) <= ok  # success-gated: only successful episodes add


def test_rule_c_searched_in_the_workers_grows_what_it_grows_without(small_plan):
    """Rule (c)'s searches run where each episode ran (``prepare``, against the batch's frozen policy):
    the same additions as searching in order on the growing policy, whatever the split; uncapped
    (``with_cap(0)``) it is the rule with no cap."""
    configs = training.training_suite(["outside_map", "unseen"], 8, 4, BOUNDS)
    rule = growth_rule("search_labelled").with_cap(0)
    assert rule.policy_params(PolicyParams()).online_cap > 10**9 and growth_rule("literal").with_cap(None).cap is None
    in_order = replace(rule, preparer=None)
    runs = [training.grow(small_plan, r, configs, PhysicsParams(), np.random.default_rng(3), batch=4, workers=w)
            for r, w in ((in_order, 1), (rule, 1), (rule, 2))]
    assert len(runs[0].additions) > 0
    for r in runs[1:]:
        pd.testing.assert_frame_equal(r.additions, runs[0].additions)
        pd.testing.assert_frame_equal(r.episodes, runs[0].episodes)
    t = runs[0].additions[list(TARGET_COLUMNS)].to_numpy()
    np.testing.assert_array_equal(t, runs[0].additions[list(STATE_COLUMNS)].to_numpy())  # each its own target


def test_rule_c_grows_the_plan_the_full_search_grew(small_plan, monkeypatch):
    """Rule (c)'s searches (cached by configuration, the exact solve stopped past the start) grow the
    plan, to its content hash, that the search solving each goal in full grew."""
    configs = training.training_suite(["outside_map", "outside_map", "unseen"], 12, 0, BOUNDS)
    rule = growth_rule("search_labelled").with_cap(0)

    def run():
        r = training.grow(small_plan, rule, configs, PhysicsParams(), np.random.default_rng(0), batch=4)
        return r, r.policy.to_plan(small_plan)

    fast, fast_plan = run()
    monkeypatch.setattr(search_label, "search_runs", full_search_runs)
    full, full_plan = run()
    assert len(full.additions) > 0
    pd.testing.assert_frame_equal(fast.additions, full.additions, check_exact=True)
    pd.testing.assert_frame_equal(fast.episodes, full.episodes, check_exact=True)
    assert fast_plan.plan_id == full_plan.plan_id


def test_literal_rule_learns_from_failures_too(small_plan):
    configs = training.training_suite(["unseen"], 6, 1, BOUNDS)
    r = training.grow(small_plan, growth_rule("literal"), configs, PhysicsParams(), np.random.default_rng(0), batch=64)
    assert r.candidates == r.episodes.decisions.sum()  # every decision state offered
    assert len(r.additions) == r.policy.n_added_ > 0


@pytest.mark.parametrize("inline_limit", [INLINE_LIMIT, 0])
def test_a_grown_plan_exports_and_runs_the_same_through_both_engines(small_plan, tmp_path, inline_limit):
    """Grown, saved and reloaded, exported to BehaviorTree.CPP (inline filters or the sidecar) and
    py_trees: 50 episodes of the reactive rung equal the direct run of the reloaded plan tick for tick,
    and the reloaded plan runs each added state to the target it grew with."""
    configs = training.training_suite(["unseen"], 30, 2, BOUNDS)
    res = training.grow(small_plan, growth_rule("literal"), configs, PhysicsParams(), np.random.default_rng(1))
    grown = res.policy.to_plan(small_plan)
    PL.save_plan(grown, tmp_path / "plan")
    back = PL.load_plan(tmp_path / "plan")
    fresh = FilterPolicy().fit(back)
    n0 = len(small_plan.prototypes)
    assert len(back.prototypes) > n0 and (fresh.target_index_ < len(fresh.prototypes_)).all()
    added = back.prototypes.episode.notna().to_numpy()
    assert (fresh.target_index_[added] != np.flatnonzero(added)).all()  # matched to a plan state, not itself
    doc = btcpp.write_btcpp(back, tmp_path / "bt", inline_limit=inline_limit)
    params = training.training_params(PhysicsParams(), back)
    evals = unseen_suite(np.random.default_rng(1000), 50, map_bounds=BOUNDS)
    v = Variant("grown", "rung", "", training.TRAINING_RUNG)
    direct, vparams = v.make(PhysicsParams(), plan=back)
    assert vparams == params
    want = run_chunk(evals, range(50), direct, params, 1000, record_trace_for=True)
    for agent in (BTCppAgent(doc), PyTreesAgent(doc)):
        got = run_chunk(evals, range(50), v.make(PhysicsParams(), plan=agent)[0], params, 1000, record_trace_for=True)
        pd.testing.assert_frame_equal(got[0], want[0], check_exact=True)
        for ci in want[1]:
            pd.testing.assert_frame_equal(got[1][ci], want[1][ci], check_exact=True)
