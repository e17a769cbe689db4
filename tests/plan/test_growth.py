"""Growth rules (rplan.plan.growth), the growing policy (rplan.plan.growth_policy) and the provenance
of a grown plan through plan.json / filters.parquet."""

import numpy as np
import pandas as pd
import pytest

from rplan import plan as PL
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.plan import growth as G
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.growth_policy import Growth
from rplan.plan.plan_params import PolicyParams

AW = 20.0 / 45.0


def two_dbm_plan():
    """Two DBMs (forward, turn left), one filter state each, far apart."""
    states = np.array([[20.0, 0, 40, 0, 20, 0], [60.0, 90, 80, 90, 20, 90]])
    protos = pd.DataFrame(states, columns=list(STATE_COLUMNS))
    protos.insert(0, "sbm", [1, 1])
    protos.insert(1, "dbm", [1, 2])
    protos.insert(2, "support", 1)
    dbms = pd.DataFrame({"sbm": [1, 1], "dbm": [1, 2], "behaviour_code": [0, 1], "support": [1, 1],
                         "n_prototypes": [1, 1]})
    return PL.Plan(dbms, protos, {"angle_weight": AW})


def episode(i, success, n=3, dbm=0, start=1.0):
    """``n`` decisions of episode ``i``, all in DBM ``dbm``'s filter, states near its filter state."""
    base = np.array([20.0, 0, 40, 0, 20, 0]) if dbm == 0 else np.array([60.0, 90, 80, 90, 20, 90])
    states = base + np.arange(n)[:, None] * np.array([start, 0, 0, 0, 0, 0]) + start
    return G.EpisodeDecisions(i, success, np.arange(n) * 10, states, np.full(n, dbm), np.full(n, dbm),
                              np.linalg.norm(states - base, axis=1))


def test_registry_names_every_rule_once():
    assert G.GROWTH_RULES[:2] == ("literal", "success_gated")
    assert len(set(G.GROWTH_RULES)) == len(G.GROWTH_RULES)
    assert {"success_capped", "success_forgetting", "search_labelled"} <= set(G.GROWTH_RULES)
    with pytest.raises(ValueError, match="unknown growth rule 'nope'"):
        G.growth_rule("nope")


def test_literal_keeps_every_decision_success_gated_only_a_success():
    rng = np.random.default_rng(0)
    win, lose = episode(0, True), episode(1, False)
    lit, gated = G.growth_rule("literal"), G.growth_rule("success_gated")
    assert len(lit.chosen(None, lose, rng)) == 3 and len(lit.chosen(None, win, rng)) == 3
    assert gated.chosen(None, lose, rng) is None
    assert len(gated.chosen(None, win, rng)) == 3
    assert not lit.batched and gated.batched  # the literal rule learns episode by episode


def test_novelty_gate_keeps_far_states_only():
    from dataclasses import replace

    ep = episode(0, True, n=4)
    far = replace(G.growth_rule("success_gated"), novelty=2.5).chosen(None, ep, np.random.default_rng(0))
    assert np.all(far.distance > 2.5) and 0 < len(far) < len(ep)


def test_labelled_rule_calls_the_labeller_it_names(monkeypatch):
    import sys
    import types
    from dataclasses import replace

    rule = G.growth_rule("search_labelled")
    with pytest.raises(ValueError, match="no labeller"):
        replace(rule, labeller=None).chosen(None, episode(0, False), np.random.default_rng(0))
    fake = types.SimpleNamespace(first=lambda policy, ep, rng: ep.take(np.array([0])))
    monkeypatch.setitem(sys.modules, "fake_labellers", fake)
    first = replace(rule, labeller="fake_labellers:first")
    assert len(first.chosen(None, episode(0, False), np.random.default_rng(0))) == 1


def test_growth_adds_with_origins_and_never_changes_the_plan():
    plan = two_dbm_plan()
    before = plan.prototypes.copy()
    g = Growth(plan, G.growth_rule("success_gated"))
    assert g.learn([episode(0, False), episode(1, True), episode(2, True, dbm=1)], np.random.default_rng(0)) == 6
    add = g.additions()
    assert list(add.columns) == [*G.ADDITION_COLUMNS, *G.TARGET_COLUMNS]
    assert add.episode.tolist() == [1, 1, 1, 2, 2, 2] and set(add.rule) == {"success_gated"}
    assert add.tick.tolist() == [0, 10, 20] * 2 and add.dbm.tolist() == [1, 1, 1, 2, 2, 2]
    pd.testing.assert_frame_equal(plan.prototypes, before)
    # a learnt state keeps the target of the filter state it was matched to (row 0 / 1 of the plan)
    assert g.policy.target_index_[2:].tolist() == [0, 0, 0, 1, 1, 1]


def test_cap_refuses_and_forgetting_drops_the_oldest_added():
    plan = two_dbm_plan()
    eps = [episode(i, True, n=2, start=1.0 + i) for i in range(4)]  # 8 distinct states, all in DBM 0
    capped = Growth(plan, G.growth_rule("success_capped"), PolicyParams())
    capped.learn(eps * 3, np.random.default_rng(0))
    assert capped.filter_states <= G.SMALL_CAP + 1  # DBM 0 full at the cap, DBM 1 untouched
    many = [episode(i, True, n=3, start=1.0 + 0.5 * i) for i in range(12)]  # 36 distinct states
    fifo = Growth(plan, G.growth_rule("success_forgetting"))
    fifo.learn(many, np.random.default_rng(0))
    add = fifo.additions()
    assert len(add) == G.SMALL_CAP - 1  # the filter holds its plan state and the newest additions
    assert add.episode.max() == 11 and add.episode.min() > 0  # the oldest were forgotten
    assert fifo.policy.prototypes_[0].tolist() == plan.prototypes[list(STATE_COLUMNS)].to_numpy()[0].tolist()


def test_grown_plan_round_trips_its_provenance(tmp_path):
    plan = two_dbm_plan()
    g = Growth(plan, G.growth_rule("literal"))
    g.learn([episode(3, False, n=2)], np.random.default_rng(0))
    grown = g.policy.to_plan(plan, provenance={"growth": {"rule": "literal"}})
    assert grown.plan_id != plan.plan_id and grown.provenance["parent_plan_id"] == plan.plan_id
    PL.save_plan(grown, tmp_path)
    back = PL.load_plan(tmp_path)
    assert back.plan_id == grown.plan_id
    added = back.prototypes.dropna(subset=["episode"])
    assert added.episode.astype(int).tolist() == [3, 3] and added.tick.astype(int).tolist() == [0, 10]
    assert set(added.rule) == {"literal"} and back.provenance["growth"]["rule"] == "literal"
    fresh = FilterPolicy().fit(back)  # each added state runs to the plan state it was matched to, as it grew
    rows = np.flatnonzero(back.prototypes.episode.notna().to_numpy())
    own = back.prototypes[list(STATE_COLUMNS)].to_numpy()[fresh.target_index_[rows]]
    np.testing.assert_array_equal(own, np.repeat(plan.prototypes[list(STATE_COLUMNS)].to_numpy()[:1], 2, axis=0))
