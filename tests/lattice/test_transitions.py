import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from rplan.lattice import search, transitions
from rplan.lattice.world import World
from rplan.store import dataset


def _one(w, **cfg):
    base = dict(config_id=0, robot_i=0, robot_j=0, heading=0, box_i=1, box_j=0, goal_i=2, goal_j=0)
    base.update(cfg)
    return search.solve(w, pd.DataFrame([base]))[0]


def test_segmentation_of_a_hand_case():
    w = World(width_px=60, height_px=40, cell=20, margin=1)
    # facing away from a box right behind: turns, then forward pushes
    p = _one(w, heading=4)
    acts = p.path(0)[1].tolist()
    tab = transitions.transitions_table(p).to_pandas()
    # runs of equal behaviour reproduce the action sequence
    rebuilt = sum(([b] * s for b, s in zip(tab.behaviour.cat.codes, tab.steps)), [])
    assert rebuilt == acts
    assert tab.segment.tolist() == list(range(len(tab)))
    assert tab.segments_to_go.tolist() == list(range(len(tab), 0, -1))
    # consecutive runs chain: next state of one = start state of the next
    s_cols = ["d_rb", "a_rb", "d_rg", "a_rg", "d_bg", "a_bg"]
    n_cols = ["next_" + c for c in s_cols]
    np.testing.assert_array_equal(tab[n_cols].to_numpy()[:-1], tab[s_cols].to_numpy()[1:])
    assert tab.next_d_bg.iloc[-1] == 0
    assert tab.cost.sum() == pytest.approx(p.cost[0])
    # world poses at start and end
    assert (tab.robot_i.iloc[0], tab.heading.iloc[0]) == (0, 4)
    assert (tab.next_box_i.iloc[-1], tab.next_box_j.iloc[-1]) == (2, 0)


def test_counts_on_small_world(small_world, small_configs):
    parts = search.solve(small_world, small_configs)
    tabs = [transitions.transitions_table(p) for p in parts]
    n = sum(t.num_rows for t in tabs)
    segs = sum(int(transitions.runs(p)["n_segments"].sum()) for p in parts)
    assert n == segs
    for p, t in zip(parts, tabs):
        df = t.to_pandas()
        assert (df.groupby("config_id").steps.sum().to_numpy() == p.steps[p.steps > 0]).all()


def test_parquet_schema_round_trip(tmp_path, small_world, small_configs):
    p = search.solve(small_world, small_configs)[0]
    tab = transitions.transitions_table(p)
    f = dataset.write_partition(tab, tmp_path, "transitions", int(p.goal_i[0]), int(p.goal_j[0]))
    back = pq.read_table(f)
    assert back.schema.equals(dataset.TRANSITIONS_SCHEMA, check_metadata=False)
    assert back.schema.field("d_rb").metadata[b"unit"] == b"px"
    assert back.schema.field("a_rb").metadata[b"unit"] == b"deg"
    df = dataset.read_table(tmp_path, "transitions")
    assert len(df) == tab.num_rows and df.goal_i.dtype == np.int16
    assert set(df.behaviour.astype(str)) <= {"forward", "turn_left", "turn_right"}
    # byte-stable: writing the same rows again gives the same file
    f2 = dataset.write_partition(tab, tmp_path / "again", "transitions", int(p.goal_i[0]), int(p.goal_j[0]))
    assert f.read_bytes() == f2.read_bytes()


def test_path_steps_table(small_world, small_configs):
    p = search.solve(small_world, small_configs.head(20))[0]
    t = transitions.path_steps_table(p).to_pandas()
    assert len(t) == p.steps.sum()
    assert t.cost.sum() == pytest.approx(p.cost.sum())
