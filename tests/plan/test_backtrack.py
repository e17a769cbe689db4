"""Back-tracking (the paper's Fig. 5) on hand-built and real transitions."""

import numpy as np
import pandas as pd
import pytest

from rplan.lattice import configurations, search, transitions
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import World
from rplan.plan import backtrack as bt
from rplan.plan.backtrack_levels import (
    LEFTOVER_DANGLING,
    LEFTOVER_INVALID,
    LEFTOVER_MAX_LEVELS,
    LEFTOVER_UPSTREAM,
    quantise,
    state_ids,
)
from rplan.plan.paper_sample import paper_sample_configs
from rplan.plan.plan_params import BacktrackParams

NEXT = [f"next_{c}" for c in STATE_COLUMNS]


def st(d_rb, a_rb=0.0, d_bg=10.0):
    """A 6-D state; only d_rb / a_rb / d_bg matter for these tests."""
    return [d_rb, a_rb, 50.0, 0.0, d_bg, 0.0]


def frame(rows):
    """rows: (start, behaviour, next, segments_to_go)."""
    recs = []
    for s, b, n, stg in rows:
        recs.append({**dict(zip(STATE_COLUMNS, s)), **dict(zip(NEXT, n)), "behaviour": b, "segments_to_go": stg})
    df = pd.DataFrame(recs)
    df["behaviour"] = pd.Categorical(df.behaviour, categories=["forward", "turn_left", "turn_right"])
    return df


G1 = st(20.0, 0.0, 0.0)  # goal: box on goal
G2 = st(40.0, 0.0, 0.0)
A, B, C, D, E = st(1), st(2), st(3), st(4), st(5)
X, Y = st(90), st(91)


@pytest.fixture
def hand():
    return frame([
        (A, "forward", G1, 1),      # 0: SBM 1
        (B, "forward", G2, 1),      # 1: SBM 1
        (C, "turn_left", A, 2),     # 2: SBM 2
        (D, "turn_right", A, 2),    # 3: SBM 2
        (E, "forward", C, 5),       # 4: SBM 3 (segments_to_go says 5: reached via a shorter path)
        (C, "turn_left", A, 2),     # 5: SBM 2, same DBM as row 2
        (X, "forward", st(77), 3),  # 6: leftover, dangling
        (Y, "turn_left", X, 4),     # 7: leftover, upstream of a leftover
        (A, "turn_left", C, 3),     # 8: SBM 3: A also starts a left turn (a conflict with row 0? no: other SBM)
        (B, "turn_left", C, 3),     # 9: SBM 3
        (B, "forward", C, 3),       # 10: SBM 3 conflict: B starts forward and turn_left in SBM 3
    ])


def test_hand_built_levels(hand):
    r = bt.backtrack(hand)
    assert r.transitions.sbm.tolist() == [1, 1, 2, 2, 3, 2, 0, 0, 3, 3, 3]
    assert r.level_sizes == [2, 3, 4]
    assert r.n_levels == 3
    lo = r.leftover_summary().set_index("reason")["count"].to_dict()
    assert lo == {LEFTOVER_DANGLING: 1, LEFTOVER_UPSTREAM: 1}
    s = r.summary()
    assert s["leftovers"] == 2 and s["sbms"] == 3
    # level vs segments_to_go: row 4 (5 -> 3) and the leftovers (3, 4 -> 0) differ
    diff = r.differences().set_index(["sbm", "segments_to_go"])["count"].to_dict()
    assert diff == {(0, 3): 1, (0, 4): 1, (3, 5): 1}
    assert s["level_differs_from_segments_to_go"] == 3


def test_hand_built_dbms(hand):
    r = bt.backtrack(hand)
    d = r.dbms()
    got = {(int(x.sbm), x.behaviour, float(x.d_rb)): int(x.support) for x in d.itertuples()}
    assert got == {
        (1, "forward", 1.0): 1, (1, "forward", 2.0): 1,
        (2, "turn_left", 3.0): 2, (2, "turn_right", 4.0): 1,
        (3, "forward", 5.0): 1, (3, "forward", 2.0): 1, (3, "turn_left", 1.0): 1, (3, "turn_left", 2.0): 1,
    }
    # DBMs numbered 1.. within each SBM, by behaviour code then first appearance
    assert d[d.sbm == 3][["dbm", "behaviour", "d_rb"]].values.tolist() == [
        [1, "forward", 5.0], [2, "forward", 2.0], [3, "turn_left", 1.0], [4, "turn_left", 2.0]]
    assert r.dbm_counts().to_dict() == {1: 2, 2: 2, 3: 4}
    c = r.conflicts()
    assert c[["sbm", "behaviours", "support"]].values.tolist() == [[3, 2, 2]]


def test_invalid_rows_and_max_levels(hand):
    h = hand.copy()
    h.loc[0, "d_rb"] = np.nan
    r = bt.backtrack(h)
    assert r.transitions.leftover_reason[0] == LEFTOVER_INVALID
    r2 = bt.backtrack(hand, BacktrackParams(max_levels=2))
    assert (r2.transitions.leftover_reason == LEFTOVER_MAX_LEVELS).sum() == 6  # everything still queued
    with pytest.raises(ValueError):
        BacktrackParams(tolerance=0)
    with pytest.raises(ValueError, match="lack column"):
        bt.backtrack(hand.drop(columns=["next_d_rb"]))


def test_tolerance_and_wrap():
    a = np.array([[10.0, 180.0, 5.0, -180.0, 1.0, 0.0]])
    b = np.array([[10.0 + 1e-8, -180.0, 5.0, 180.0, 1.0, 1e-9]])
    qa, qb = quantise(a, 1e-6), quantise(b, 1e-6)
    assert (qa == qb).all()
    assert not (quantise(a, 1e-9) == quantise(b, 1e-9)).all()
    (ia, ib), n = state_ids(qa, qb)
    assert ia[0] == ib[0] and n == 1


@pytest.fixture(scope="module")
def small_data():
    w = World(40, 40, 20, 1)
    cfg = configurations.enumerate_all(w)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg)], ignore_index=True)
    return w, cfg, df


def test_real_transitions(small_data):
    w, cfg, df = small_data
    r = bt.backtrack(df)
    t = r.transitions
    assert (t.sbm > 0).all()  # complete optimal paths leave nothing over
    assert (t.sbm <= t.segments_to_go).all()
    assert ((t.sbm == 1) == (t.segments_to_go == 1)).all()
    assert len(t) == len(df) and (t.index == df.index).all()
    d = r.dbms()
    assert d.support.sum() == len(df)
    assert not d.duplicated(["sbm", "behaviour", "state_id"]).any()


def test_interior_states(small_data):
    w, cfg, df = small_data
    r = bt.backtrack(df)
    it = r.interior_states(w)
    # every interior state is a state some path passes through inside one run
    steps = pd.concat([transitions.path_steps_table(p).to_pandas() for p in search.solve(w, cfg)])
    (ki, ks), _ = state_ids(quantise(it[list(STATE_COLUMNS)].to_numpy(), 1e-6),
                               quantise(steps[list(STATE_COLUMNS)].to_numpy(), 1e-6))
    assert np.isin(ki, ks).all()
    # support: runs of n steps contribute n - 1 interior states (before de-duplication)
    assert it.support.sum() <= int((df.steps - 1).clip(lower=0).sum())
    assert it.support.sum() > 0
    d = r.dbms().set_index(["sbm", "dbm"])
    assert (d.loc[list(zip(it.sbm, it.dbm))].behaviour_code.to_numpy() == it.behaviour_code.to_numpy()).all()


def test_paper_sample_configs():
    w = World()
    c = paper_sample_configs(w)
    assert len(c) == 24
    assert c.groupby(["robot_i", "robot_j", "box_i", "box_j", "goal_i", "goal_j"]).heading.nunique().eq(8).all()
    assert (c.config_id.to_numpy() == configurations.config_ids(w, c)).all()
    full = configurations.enumerate_all(w).set_index("config_id")
    assert (full.loc[c.config_id, list(configurations.COLUMNS)].to_numpy() == c[list(configurations.COLUMNS)].to_numpy()).all()
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, c)])
    r = bt.backtrack(df)
    assert r.n_levels == 8
    assert r.dbm_counts().tolist() == [4, 6, 6, 8, 5, 10, 3, 8]
    small = paper_sample_configs(World(40, 40, 20, 1))
    assert len(small) > 0
