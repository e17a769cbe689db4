"""Nearest-filter action selection: exactness, ties, context (online growth: test_partial_fit.py)."""

import pickle

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from rplan import plan as PL
from rplan.lattice import cspace
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.plan import context_policy as P
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.plan_params import ContextParams, PolicyParams

AW = 20.0 / 45.0


def make_plan(states, sbm, dbm, beh, aw=AW):
    protos = pd.DataFrame(states, columns=list(STATE_COLUMNS))
    protos.insert(0, "sbm", sbm)
    protos.insert(1, "dbm", dbm)
    protos.insert(2, "support", 1)
    keys = protos[["sbm", "dbm"]].drop_duplicates().sort_values(["sbm", "dbm"])
    bmap = {(s, d): b for s, d, b in zip(sbm, dbm, beh)}
    dbms = keys.assign(behaviour_code=[bmap[(s, d)] for s, d in zip(keys.sbm, keys.dbm)],
                       support=1, n_prototypes=protos.groupby(["sbm", "dbm"]).size().loc[list(zip(keys.sbm, keys.dbm))].to_numpy())
    return PL.Plan(dbms, protos, {"angle_weight": aw})


def random_plan(rng, m, n_sbm=4, per=3):
    d = rng.uniform(0, 120, (m, 3))
    a = rng.choice([-180.0, -179.5, -90.0, 0.0, 45.0, 179.5, 180.0], (m, 3)) + rng.uniform(-3, 3, (m, 3)) * rng.integers(0, 2, (m, 3))
    s = np.empty((m, 6))
    s[:, 0::2], s[:, 1::2] = np.round(d, 1), cspace.wrap_deg(a)
    sbm = rng.integers(1, n_sbm + 1, m)
    dbm = rng.integers(1, per + 1, m)
    beh_of = {(i, j): int(rng.integers(0, 3)) for i in range(1, n_sbm + 1) for j in range(1, per + 1)}
    # renumber dbms 1.. within each sbm
    df = pd.DataFrame({"sbm": sbm, "dbm": dbm})
    df["dbm"] = df.groupby("sbm").dbm.rank(method="dense").astype(int)
    beh = [beh_of[(s_, d_)] for s_, d_ in zip(df.sbm, df.dbm)]
    return make_plan(s, df.sbm.to_numpy(), df.dbm.to_numpy(), beh), s


def brute(plan, q, aw=AW, tol=1e-9):
    x = plan.prototypes[list(STATE_COLUMNS)].to_numpy()
    key = plan.prototypes.sbm.to_numpy() * 10**6 + plan.prototypes.dbm.to_numpy()
    dm = cspace.pairwise_distance(q, x, aw)
    out = []
    for row in dm:
        m = row.min()
        near = np.flatnonzero(row <= m + tol)
        j = near[np.argmin(key[near])]
        other = key != key[j]
        ru = np.inf if not other.any() else row[other].min()
        out.append((key[j] // 10**6, key[j] % 10**6, row[j], ru))
    return out


@settings(max_examples=40, deadline=None)
@given(seed=hst.integers(0, 10**6), m=hst.integers(1, 60), k0=hst.sampled_from([1, 2, 8]))
def test_select_many_matches_brute_force(seed, m, k0):
    rng = np.random.default_rng(seed)
    plan, s = random_plan(rng, m)
    # queries: exact prototypes, jittered ones and ones across the angle wrap
    q = np.concatenate([s[rng.integers(0, m, 5)], s[rng.integers(0, m, 5)] + rng.normal(0, 2, (5, 6))])
    q[:, 1::2] = cspace.wrap_deg(q[:, 1::2] + rng.choice([0, 359.0, -359.0], (len(q), 3)))
    q[:, 0::2] = np.abs(q[:, 0::2])
    pol = FilterPolicy(PolicyParams(k_candidates=k0)).fit(plan)
    got = pol.select_many(q, runner_up=True)
    for i, (sb, db, dist, ru) in enumerate(brute(plan, q)):
        assert got["distance"][i] == pytest.approx(dist, abs=1e-9)
        assert (got["sbm"][i], got["dbm"][i]) == (sb, db)
        assert got["runner_up_distance"][i] == pytest.approx(ru, abs=1e-9) or (np.isinf(ru) and np.isinf(got["runner_up_distance"][i]))
    codes = pol.predict(q)
    assert codes.dtype == np.int64 and codes.shape == (len(q),)


def test_wrap_around_nearest():
    s = np.array([[50.0, 179.0, 50.0, 0.0, 10.0, 0.0], [50.0, 150.0, 50.0, 0.0, 10.0, 0.0]])
    plan = make_plan(s, [1, 1], [1, 2], [1, 2])
    pol = FilterPolicy().fit(plan)
    r = pol.select([50.0, -179.0, 50.0, 0.0, 10.0, 0.0])
    assert (r.sbm, r.dbm, r.behaviour) == (1, 1, "turn_left")
    assert r.distance == pytest.approx(2.0 * AW)
    assert r.runner_up["dbm"] == 2 and r.runner_up["distance"] == pytest.approx(31.0 * AW)


def test_ties_go_to_lower_sbm():
    s = np.array([[30.0, 10.0, 40.0, 0.0, 10.0, -10.0]] * 3)
    plan = make_plan(s, [3, 1, 2], [1, 1, 1], [2, 0, 1])
    pol = FilterPolicy().fit(plan)
    r = pol.select(s[0])
    assert (r.sbm, r.behaviour, r.distance) == (1, "forward", 0.0)
    assert r.runner_up["sbm"] == 2 and r.runner_up["distance"] == 0.0
    b, info = pol.step(s[0])
    assert b == 0 and info["sbm"] == 1


def test_input_checks():
    plan = make_plan(np.zeros((1, 6)) + 1, [1], [1], [0])
    pol = FilterPolicy().fit(plan)
    with pytest.raises(ValueError):
        pol.predict(np.zeros((2, 5)))
    with pytest.raises(ValueError):
        pol.predict(np.full((1, 6), np.nan))
    with pytest.raises(RuntimeError):
        FilterPolicy().predict(np.zeros((1, 6)))


def test_pickle_round_trip():
    rng = np.random.default_rng(9)
    plan, s = random_plan(rng, 30)
    q = s + rng.normal(0, 3, s.shape)
    q[:, 0::2] = np.abs(q[:, 0::2])
    for pol in (FilterPolicy().fit(plan), P.ContextPolicy().fit(plan)):
        again = pickle.loads(pickle.dumps(pol))
        assert (again.predict(q) == pol.predict(q)).all()


def test_context_policy_prefers_its_sbm():
    s = np.array([[30.0, 10.0, 40.0, 0.0, 10.0, -10.0]] * 3 + [[90.0, 0.0, 90.0, 0.0, 50.0, 0.0]])
    plan = make_plan(s, [1, 2, 3, 4], [1, 1, 1, 1], [0, 1, 2, 0])
    x = np.repeat(s[:1], 4, axis=0)
    cur = P.ContextPolicy(ContextParams(margin=0.0, prefer="current-then-lower")).fit(plan)
    low = P.ContextPolicy(ContextParams(margin=0.0, prefer="lower")).fit(plan)
    ctx = np.array([0, 2, 3, 4])
    codes, new = cur.predict_context(x, ctx)
    assert new.tolist() == [1, 2, 3, 3] and codes.tolist() == [0, 1, 2, 2]
    codes, new = low.predict_context(x, ctx)
    assert new.tolist() == [1, 1, 2, 3]
    # no context: the memoryless choice
    assert (cur.predict(x) == FilterPolicy().fit(plan).predict(x)).all()
    cur.reset()
    b, info = cur.step(s[3])
    assert info["sbm"] == 4
    b, info = cur.step(s[0])
    assert info["sbm"] == 3  # SBM 4 is not among the tied candidates; SBM 3 = current - 1
    cur.reset()
    b, info = cur.step(s[0])
    assert info["sbm"] == 1


def test_context_margin_exactness():
    rng = np.random.default_rng(11)
    plan, s = random_plan(rng, 50)
    pol = P.ContextPolicy(ContextParams(margin=5.0, prefer="current-then-lower"), PolicyParams(k_candidates=1)).fit(plan)
    q = s + rng.normal(0, 2, s.shape)
    q[:, 0::2] = np.abs(q[:, 0::2])
    ctx = rng.integers(0, 5, len(q))
    out, _ = pol.select_context(q, ctx)
    x = plan.prototypes[list(STATE_COLUMNS)].to_numpy()
    dm = cspace.pairwise_distance(q, x, AW)
    psbm = plan.prototypes.sbm.to_numpy()
    for i in range(len(q)):
        near = dm[i] <= dm[i].min() + 5.0 + 1e-9
        c = ctx[i]
        cls = np.where(psbm == c, 0, np.where(psbm == c - 1, 1, 2)) if c > 0 else np.full(len(psbm), 2)
        best_cls = cls[near].min()
        cand = near & (cls == best_cls)
        assert out["distance"][i] == pytest.approx(dm[i][cand].min(), abs=1e-9)
