"""Similarity-filter consolidation and the scikit-learn variants."""

import numpy as np
import pandas as pd
import pytest

from rplan import plan as PL
from rplan.lattice import configurations, cspace, search, transitions
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import World
from rplan.plan import backtrack as bt
from rplan.plan import clustering as CL
from rplan.plan import consolidation as C
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.plan_params import ConsolidationParams

AW = 20.0 / 45.0


@pytest.fixture(scope="module")
def data():
    w = World(40, 40, 20, 1)
    cfg = configurations.enumerate_all(w)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg)], ignore_index=True)
    r = bt.backtrack(df)
    return w, r, r.dbms()


def groups(d):
    return d.groupby(["sbm", "behaviour_code"]).ngroups


@pytest.mark.parametrize("method", ["leader", "single", "agglomerative", "dbscan", "kmeans"])
def test_rho_zero_merges_nothing(data, method):
    _, _, d = data
    c = C.consolidate(d, ConsolidationParams(rho=0.0, method=method, prototypes="maximin"),
                      n_clusters=None if method != "kmeans" else {k: len(g) for k, g in d.groupby(["sbm", "behaviour_code"])})
    assert len(c.dbms) == len(d)
    assert (c.dbms.members == 1).all() and (c.dbms.n_prototypes == 1).all()
    assert c.dbms.support.sum() == d.support.sum()
    assert (c.dbms.diameter == 0).all()


@pytest.mark.parametrize("method", ["leader", "single", "agglomerative", "dbscan"])
def test_large_rho_one_dbm_per_sbm_and_behaviour(data, method):
    _, _, d = data
    c = C.consolidate(d, ConsolidationParams(rho=1e4, method=method, prototypes="maximin", cap=4))
    assert len(c.dbms) == groups(d)
    assert (c.dbms.n_prototypes <= 4).all()
    assert c.dbms.support.sum() == d.support.sum()
    assert c.dbms.members.sum() == len(d)
    # every source DBM is assigned to the merged DBM of its SBM and behaviour
    a = c.assignment.merge(d[["sbm", "dbm", "behaviour_code"]].rename(columns={"dbm": "source_dbm"}))
    m = a.merge(c.dbms[["sbm", "dbm", "behaviour_code"]], on=["sbm", "dbm"], suffixes=("", "_merged"))
    assert (m.behaviour_code == m.behaviour_code_merged).all() and len(m) == len(d)


def test_leader_radius_and_medoid_first(data):
    _, _, d = data
    rho = 30.0
    c = C.consolidate(d, ConsolidationParams(rho=rho, prototypes="maximin"))
    assert (c.dbms.radius <= 2 * rho + 1e-9).all()
    assert (c.dbms.diameter <= 2 * rho + 1e-9).all()
    assert c.dbms.members.max() > 1
    # the leader of each cluster lies within rho of every member (check by brute force)
    src = d.set_index(["sbm", "dbm"])
    for (sbm, dbm), g in c.assignment.groupby(["sbm", "dbm"]):
        x = src.loc[[(sbm, s) for s in g.source_dbm], list(STATE_COLUMNS)].to_numpy()
        dm = cspace.pairwise_distance(x, x, AW)
        assert dm.min(axis=1).max() <= rho + 1e-9 or len(x) == 1
        assert (dm.max(axis=0) <= 2 * rho + 1e-9).any()  # someone (the leader) is central
    # prototypes: first one is the medoid (min support-weighted sum of D)
    big = c.dbms.sort_values("members").iloc[-1]
    mem = c.assignment[(c.assignment.sbm == big.sbm) & (c.assignment.dbm == big.dbm)].source_dbm
    x = src.loc[[(big.sbm, s) for s in mem], list(STATE_COLUMNS)].to_numpy()
    w = src.loc[[(big.sbm, s) for s in mem], "support"].to_numpy()
    med = x[np.argmin((cspace.pairwise_distance(x, x, AW) * w[None, :]).sum(1))]
    p0 = c.prototypes[(c.prototypes.sbm == big.sbm) & (c.prototypes.dbm == big.dbm)].iloc[0][list(STATE_COLUMNS)]
    assert np.allclose(p0.to_numpy(float), med)


def test_condensed_reproduces_unconsolidated_decisions(data):
    w, r, d = data
    from rplan import plan as PL

    base = PL.build_plan(r, C.consolidate(d, ConsolidationParams(rho=0.0, prototypes="maximin")))
    for rho in (20.0, 60.0, 1e4):
        c = C.consolidate(d, ConsolidationParams(rho=rho))
        assert c.condense_info["disagreements"] == 0
        plan = PL.build_plan(r, c)
        x = d[list(STATE_COLUMNS)].to_numpy()
        a = FilterPolicy().fit(base).select_many(x)
        b = FilterPolicy().fit(plan).select_many(x)
        assert (a["sbm"] == b["sbm"]).all() and (a["behaviour"] == b["behaviour"]).all()
        assert len(plan.prototypes) <= len(d)
    assert len(C.consolidate(d, ConsolidationParams(rho=1e4)).dbms) == groups(d)


def test_condensed_cap_and_interior(data):
    w, r, d = data
    it = r.interior_states(w)
    c = C.consolidate(d, ConsolidationParams(rho=1e4, cap=3), interior=it)
    assert (c.dbms.n_prototypes <= 3).all()
    assert c.condense_info["disagreements"] > 0
    c2 = C.consolidate(d, ConsolidationParams(rho=40.0), interior=it)
    assert c2.condense_info["disagreements"] == 0
    with pytest.raises(ValueError, match="condensed"):
        C.consolidate(d, ConsolidationParams(prototypes="maximin"), interior=it)


def test_table1(data):
    _, r, d = data
    c = C.consolidate(d, ConsolidationParams(rho=40.0))
    t = PL.table1(d, c.dbms)
    assert list(t.columns) == ["sbm", "dbms_before", "dbms_after", "paper"]
    assert t.paper.tolist()[:8] == list(PL.PAPER_TABLE1)
    assert t.dbms_before.sum() == len(d) and t.dbms_after.sum() == len(c.dbms)
    assert (t.dbms_after <= t.dbms_before).all()


def test_embedding_wrap_and_error():
    s = np.array([[10.0, 179.0, 10.0, 0.0, 5.0, -179.0], [10.0, -179.0, 10.0, 0.0, 5.0, 179.0]])
    e = CL.circle_embedding(s, AW)
    euclid = np.hypot(AW * 2.0, AW * 2.0)  # E: two sub-spaces each 2 deg apart across the wrap
    assert np.linalg.norm(e[0] - e[1]) == pytest.approx(euclid, rel=1e-3)
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(0, 200, 500), rng.uniform(-180, 180, 500)] * 3)
    err = CL.embedding_error(x, AW, n_pairs=2000, rng=rng, scale=1.0)
    assert 0 <= err["mean_rel_error"] <= err["max_rel_error"] <= 1.0  # De <= E <= D
    assert CL.embedding_error(x, AW, n_pairs=2000, rng=np.random.default_rng(1))["mean_rel_error"] < err["mean_rel_error"]


def test_pairwise_within_matches_brute_force():
    rng = np.random.default_rng(3)
    x = np.column_stack([rng.uniform(0, 60, 300), rng.uniform(-180, 180, 300)] * 3)
    i, j, dd = CL.pairwise_within(x, 50.0, AW)
    dm = cspace.pairwise_distance(x, x, AW)
    bi, bj = np.nonzero(np.triu(dm <= 50.0, 1))
    assert set(zip(i.tolist(), j.tolist())) == set(zip(bi.tolist(), bj.tolist()))


def test_params_validation():
    with pytest.raises(ValueError):
        ConsolidationParams(rho=-1)
    with pytest.raises(ValueError):
        ConsolidationParams(method="magic")
    with pytest.raises(ValueError):
        ConsolidationParams(cap=0)
    with pytest.raises(ValueError):
        ConsolidationParams(prototypes="all")
