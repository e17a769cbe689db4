"""Streamed back-tracking (issue 12) equals back-tracking the whole table, row for row."""

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from rplan.lattice import configurations, search, transitions
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import World
from rplan.plan import backtrack as bt
from rplan.plan import backtrack_keys as bk
from rplan.plan import backtrack_stream as bs
from rplan.plan.backtrack_levels import LEFTOVER_DANGLING, LEFTOVER_INVALID, state_ids
from rplan.plan.plan_params import BacktrackParams
from rplan.store import dataset
from tests.plan.test_backtrack import G1, G2, A, B, C, D, E, X, Y, frame, st

NEXT = [f"next_{c}" for c in STATE_COLUMNS]
WORLD = World(40, 40, 20, 1)


def write_dataset(df: pd.DataFrame, root) -> None:
    """One partition per goal; columns the schema needs and ``df`` lacks are zeros."""
    df = df.copy()
    for f in dataset.TRANSITIONS_SCHEMA:
        if f.name not in df:
            df[f.name] = np.arange(len(df)) if f.name == "config_id" else 1 if f.name == "steps" else 0
    for (gi, gj), g in df.groupby(["goal_i", "goal_j"]):
        dataset.write_partition(pa.Table.from_pandas(g, preserve_index=False), root, "transitions", gi, gj)


def assert_same(root, world=None, params=None):
    params = params or BacktrackParams()
    a = bt.backtrack(dataset.read_table(root), params)
    b = bs.backtrack_dataset(root, params)
    sa, sb = a.summary(), b.summary()
    sa.pop("seconds"), sb.pop("seconds")
    assert sa == sb
    assert (b.sbm == 0).sum() == len(a.leftovers)
    pd.testing.assert_frame_equal(a.dbms(), b.dbms(), check_exact=True)
    pd.testing.assert_frame_equal(a.conflicts(), b.conflicts(), check_exact=True)
    pd.testing.assert_frame_equal(a.leftover_summary().sort_values("reason").reset_index(drop=True),
                                  b.leftover_summary().sort_values("reason").reset_index(drop=True))
    pd.testing.assert_frame_equal(a.differences(), b.differences())
    assert a.level_vs_segments().to_numpy().tolist() == b.level_vs_segments().to_numpy().tolist()
    if world is not None:
        pd.testing.assert_frame_equal(a.interior_states(world), b.interior_states(world), check_exact=True)
    return a, b


@pytest.fixture(scope="module")
def small_df():
    cfg = configurations.enumerate_all(WORLD)
    return pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(WORLD, cfg)],
                     ignore_index=True)


def test_real_dataset_equal(small_df, tmp_path):
    write_dataset(small_df, tmp_path)
    a, b = assert_same(tmp_path, WORLD)
    assert len(b.parts) == small_df.groupby(["goal_i", "goal_j"]).ngroups > 1
    assert len(a.interior_states(WORLD)) > 0 and b.n_levels > 3


def test_perturbed_dataset_equal(small_df, tmp_path):
    """Leftovers, infinite features, +-180 aliases, floats equal only after quantising, rows out of order."""
    rng = np.random.default_rng(7)
    df = small_df.sample(frac=0.9, random_state=3).reset_index(drop=True)  # shuffled; gaps leave leftovers
    nudge = rng.random(len(df)) < 0.3
    df.loc[nudge, "d_rb"] += rng.choice([-3e-8, 3e-8], nudge.sum())  # same 1e-6 key, other float
    for c in ("a_rb", "next_a_rg"):
        flip = (df[c] == 180.0) & (rng.random(len(df)) < 0.5)
        df.loc[flip, c] = -180.0
    df.loc[rng.choice(len(df), 3, replace=False), "next_d_bg"] = np.inf  # NaN would be a null in Parquet
    away = rng.choice(np.flatnonzero(df.next_d_bg.to_numpy() > 0), 5, replace=False)
    df.loc[away, "next_d_rb"] += 0.37  # a next state no transition starts from
    write_dataset(df, tmp_path)
    a, b = assert_same(tmp_path, WORLD)
    reasons = set(a.leftover_summary().reason)
    assert {LEFTOVER_INVALID, LEFTOVER_DANGLING} <= reasons
    assert any(p.perm is not None for p in b.parts)
    assert_same(tmp_path, WORLD, BacktrackParams(max_levels=3))
    assert_same(tmp_path, None, BacktrackParams(tolerance=1e-3))


def test_hand_built_across_partitions(tmp_path):
    df = frame([(A, "forward", G1, 1), (B, "forward", G2, 1), (C, "turn_left", A, 2), (D, "turn_right", A, 2),
                (E, "forward", C, 5), (C, "turn_left", A, 2), (X, "forward", st(77), 3), (Y, "turn_left", X, 4),
                (A, "turn_left", C, 3), (B, "turn_left", C, 3), (B, "forward", C, 3)])
    df["goal_i"], df["goal_j"] = np.arange(len(df)) % 3, 0  # every level joins across partitions
    write_dataset(df, tmp_path)
    _, b = assert_same(tmp_path)
    assert b.level_sizes == [2, 3, 4] and len(b.conflicts()) == 1


def test_state_keys_exact():
    rng = np.random.default_rng(0)
    q = rng.integers(-3, 3, size=(5000, 6)).astype(np.int64) * 10**8
    q[rng.random(q.shape) < 0.05] = np.iinfo(np.int64).min
    keys = bk.StateKeys()
    k1 = keys.keys(q[:2500])
    k2 = keys.keys(q[2500:])
    k = np.concatenate([k1, k2])
    (ids,), n = state_ids(q)
    assert len(np.unique(k)) == n
    # equal keys exactly when equal rows
    pairs = pd.DataFrame({"k": k, "id": ids}).drop_duplicates()
    assert pairs.k.is_unique and pairs.id.is_unique
    with pytest.raises(ValueError, match="2\\*\\*31"):
        keys.keys(np.full((1, 6), 2**31, np.int64))


def test_state_keys_refuse_to_overflow(monkeypatch):
    monkeypatch.setattr(bk, "PAIR_BITS", 2)
    with pytest.raises(ValueError, match="distinct values"):
        bk.StateKeys().keys(np.arange(60, dtype=np.int64).reshape(10, 6))
