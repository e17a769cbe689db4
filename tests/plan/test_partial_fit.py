"""FilterPolicy's public learning API: partial_fit (cap, duplicates, targets, origins), selection that
never changes the policy, the grown plan through save/load, and the agent's online rule."""

import copy
import pickle

import numpy as np
import pandas as pd
import pytest
from test_policy import make_plan, random_plan

from rplan.lattice import cspace
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.physics.agents import PlanAgent, PolicyAgent
from rplan.plan.context_policy import ContextPolicy
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.io import load_plan, save_plan
from rplan.plan.plan_params import PolicyParams

TWO = np.array([[50.0, 0.0, 50.0, 0.0, 10.0, 0.0], [50.0, 90.0, 50.0, 0.0, 10.0, 0.0]])


def _two_filters(**params):
    plan = make_plan(TWO, [1, 1], [1, 2], [0, 1])
    return plan, FilterPolicy(PolicyParams(**params)).fit(plan)


def _snapshot(pol):
    return (pol.prototypes_.copy(), pol.prototype_dbm_.copy(), pol.target_index_.copy(), pol.filter_size_.copy(),
            pol.n_added_)


def test_selection_never_changes_the_policy_even_online():
    rng = np.random.default_rng(5)
    plan, s = random_plan(rng, 20)
    pol = FilterPolicy(PolicyParams(online=True)).fit(plan)
    q = s[rng.integers(0, 20, 50)] + rng.normal(0, 1.0, (50, 6))
    q[:, 0::2] = np.abs(q[:, 0::2])
    before = _snapshot(pol)
    pol.predict(q)
    pol.select_many(q, runner_up=True)
    for x in q[:10]:
        pol.select(x)
        pol.step(x)
        pol.nearest_excluding(x, {0})
    for a, b in zip(before, _snapshot(pol)):
        np.testing.assert_array_equal(a, b)


def test_partial_fit_adds_a_state_that_is_then_found_at_distance_zero():
    plan, pol = _two_filters()
    x = np.array([50.0, 30.0, 50.0, 0.0, 10.0, 0.0])
    r1 = pol.select(x)
    assert r1.dbm == 1 and r1.distance > 0
    assert pol.partial_fit(x[None, :], [r1.dbm_index], [r1.prototype]) is pol
    r2 = pol.select(x)
    assert pol.n_added_ == 1 and r2.dbm == 1 and r2.distance == 0.0
    assert r2.target == tuple(TWO[0])  # the added state keeps the target of the state it was matched to
    assert pol.select_many(x[None, :])["prototype"][0] == 0


def test_partial_fit_skips_duplicates_and_respects_the_cap():
    plan, pol = _two_filters(online_cap=3, rebuild_every=2)
    near = TWO[0] + np.array([0.0, 1e-12, 0.0, 0.0, 0.0, 0.0])  # within tie_tolerance of filter 0's state
    pol.partial_fit(near[None, :], [0])
    assert pol.n_added_ == 0
    xs = np.array([[50.0, a, 50.0, 0.0, 10.0, 0.0] for a in (10.0, 20.0, 30.0, 40.0)])
    pol.partial_fit(np.vstack([xs[:1], xs[:1]]), [0, 0])  # the second is a duplicate of the first
    assert pol.n_added_ == 1
    pol.partial_fit(xs[1:], [0, 0, 0])  # the filter holds 1 + 1; the cap (3) takes one more
    assert pol.n_added_ == 2 and pol.filter_size_.tolist() == [3, 1]
    pol.partial_fit(xs[3:], [-1])  # no DBM: nothing to add
    assert pol.n_added_ == 2 and len(pol.prototypes_) == 4


def test_a_lattice_state_added_as_its_own_target_is_its_target():
    plan, pol = _two_filters()
    x = np.array([60.0, 45.0, 40.0, 10.0, 20.0, 5.0])
    pol.partial_fit(x[None, :], [1], None)
    s = pol.select(x)
    assert s.dbm == 2 and s.distance == 0.0 and s.target == tuple(x) and s.prototype == 2
    with pytest.raises(ValueError, match="dbm_index"):
        pol.partial_fit(x[None, :], [7])
    with pytest.raises(ValueError, match="target_index"):
        pol.partial_fit(x[None, :], [0], [9])
    with pytest.raises(ValueError, match="2 states"):
        pol.partial_fit(np.vstack([x, x]), [0])


def test_added_states_are_searched_before_and_after_the_index_is_rebuilt():
    rng = np.random.default_rng(7)
    plan, s = random_plan(rng, 30)
    grown = FilterPolicy(PolicyParams(rebuild_every=5)).fit(plan)
    new = s[rng.integers(0, 30, 12)] + rng.normal(0, 2.0, (12, 6))
    new[:, 0::2] = np.abs(new[:, 0::2])
    dbm = rng.integers(0, len(plan.dbms), 12)
    for x, g in zip(new, dbm):  # one at a time, as an agent adds them: the index is rebuilt every 5
        grown.partial_fit(x[None, :], [g])
    assert grown.n_added_ == 12 and grown.n_indexed_ == 30 + 10  # two still searched brute force
    brute = grown.prototypes_
    q = new + rng.normal(0, 0.5, new.shape)
    q[:, 0::2] = np.abs(q[:, 0::2])
    d = cspace.pairwise_distance(q, brute, grown.angle_weight_)
    np.testing.assert_allclose(grown.select_many(q)["distance"], d.min(axis=1))
    again = pickle.loads(pickle.dumps(grown))
    assert again.n_indexed_ == grown.n_indexed_
    np.testing.assert_array_equal(again.predict(q), grown.predict(q))


def test_origins_are_kept_for_the_accepted_rows_and_written_into_the_grown_plan(tmp_path):
    rng = np.random.default_rng(3)
    plan, s = random_plan(rng, 20)
    pid = plan.plan_id
    before = plan.prototypes.copy()
    pol = FilterPolicy().fit(plan)
    x = s[:3] + np.array([1.0, 0, 0, 0, 0, 0])
    origin = pd.DataFrame({"episode": [4, 4, 5], "tick": [10, 11, 3], "rule": ["a", "a", "b"]})
    g = pol.select_many(s[:3])["dbm_index"]
    dup = s[3]  # a plan state: refused, so its origin row is not kept
    pol.partial_fit(np.vstack([x[:2], dup, x[2:]]), [*g[:2], pol.select_many(dup)["dbm_index"][0], g[2]],
                    origin=pd.concat([origin.iloc[:2], pd.DataFrame({"episode": [9], "tick": [9], "rule": ["z"]}),
                                      origin.iloc[2:]], ignore_index=True))
    pol.partial_fit(x[:1] + 2.0, [g[0]])  # no origin given: nulls
    assert pol.n_added_ == 4 and len(pol.origins_) == 4
    assert pol.origins_.episode.tolist()[:3] == [4, 4, 5] and pd.isna(pol.origins_.episode.iloc[3])
    new = pol.to_plan(plan, {"note": "grown"})
    pd.testing.assert_frame_equal(plan.prototypes, before)
    assert plan.plan_id == pid and new.plan_id != pid
    assert new.provenance["parent_plan_id"] == pid and new.provenance["added_states"] == 4
    assert len(new.prototypes) == len(before) + 4 and {"episode", "tick", "rule"} <= set(new.prototypes.columns)
    own = new.prototypes[new.prototypes.episode.isna()]
    assert len(own) == len(before) + 1 and (new.prototypes.support[new.prototypes.rule.notna()] == 0).all()
    save_plan(new, tmp_path / "p", inline_limit=10**6)  # origin columns go to filters.parquet even when small
    back = load_plan(tmp_path / "p")
    assert back.plan_id == new.plan_id
    assert sorted(back.prototypes.rule.dropna()) == ["a", "a", "b"]
    refit = FilterPolicy().fit(back)
    np.testing.assert_array_equal(refit.predict(x), pol.predict(x))


def test_to_plan_needs_its_own_plan():
    rng = np.random.default_rng(1)
    plan, _ = random_plan(rng, 10)
    other, _ = random_plan(rng, 10)
    with pytest.raises(ValueError, match="fitted on"):
        FilterPolicy().fit(plan).to_plan(other)


def test_the_agent_grows_an_online_policy_after_each_decision_and_a_frozen_one_never():
    rng = np.random.default_rng(5)
    plan, s = random_plan(rng, 20)
    q = s[rng.integers(0, 20, 40)] + rng.normal(0, 1.0, (40, 6))
    q[:, 0::2] = np.abs(q[:, 0::2])
    for policy in (FilterPolicy(PolicyParams(online=True, online_cap=3)).fit(plan),
                   ContextPolicy(policy_params=PolicyParams(online=True, online_cap=3)).fit(plan)):
        agent = PolicyAgent(policy)
        agent.reset()
        base = getattr(policy, "base_", policy)
        mirror = copy.deepcopy(policy)
        for x in q:
            want = mirror.step(x)[1]
            agent.act(x)
            mirror.partial_fit(x[None, :], [want["dbm_index"]], [want["prototype"]])
        assert base.n_added_ > 0 and len(base.prototypes_) == 20 + base.n_added_
        np.testing.assert_array_equal(base.prototypes_, getattr(mirror, "base_", mirror).prototypes_)
        sizes = base.filters_table().groupby(["sbm", "dbm"]).size()
        orig = plan.dbms.set_index(["sbm", "dbm"]).n_prototypes
        assert (sizes <= np.maximum(3, orig.reindex(sizes.index))).all()
    frozen = PlanAgent(plan)
    frozen.reset()
    for x in q:
        frozen.act(x)
    assert frozen.policy.n_added_ == 0 and len(frozen.policy.prototypes_) == 20


def test_context_policy_uses_only_the_public_api():
    import inspect

    from rplan.plan import context_policy
    src = inspect.getsource(context_policy)
    assert "b._" not in src and "base_._" not in src
    plan, s = random_plan(np.random.default_rng(2), 15)
    pol = ContextPolicy().fit(plan)
    x = s[0] + 0.5
    alt = pol.nearest_excluding(x, {int(pol.predict(x[None, :])[0])})
    assert alt is None or alt.behaviour_code != int(pol.predict(x[None, :])[0])
    assert list(pol.base_.prototypes_.shape) == [15, len(STATE_COLUMNS)]
