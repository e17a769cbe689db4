"""The experiments beside the benchmarks still run against the library: continuous filter states
labelled through the lattice plan (bench.experiments.teacher, a negative result kept with its code)."""

import numpy as np
import pandas as pd
import pytest

from bench.experiments import teacher as T
from rplan import plan as PL
from rplan.lattice import configurations, cspace, search, transitions
from rplan.lattice.world import World
from rplan.plan.filter_policy import FilterPolicy


@pytest.fixture(scope="module")
def plan():
    w = World(40, 40, 20, 1)
    cfg = configurations.enumerate_all(w)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg)], ignore_index=True)
    return PL.make_plan(df, w, provenance={"spec": "small"})


def _state(robot, heading, box, goal=(0.0, 0.0)):
    return cspace.features(np.array(robot, float), heading, np.array(box, float), np.array(goal, float))


def test_lattice_state_is_its_own_frame():
    s = np.stack([_state((60, 0), 180.0, (40, 0)), _state((20, 40), -90.0, (20, 20)), _state((0, 20), 0.0, (40, 0))])
    f = T.lattice_frames(s, T.TeacherParams())
    np.testing.assert_allclose(T.lattice_states(f, 20.0), s, atol=1e-6)


def test_frame_ignores_the_robots_heading():
    a = T.lattice_frames(_state((61, 3), 170.0, (40, 1))[None], T.TeacherParams())
    b = T.lattice_frames(_state((61, 3), 100.0, (40, 1))[None], T.TeacherParams())
    assert (a["bij"] == b["bij"]).all() and np.allclose(a["c"], b["c"]) and (a["rij"] == b["rij"]).all()


def test_teacher_follows_the_lattice_plan_on_lattice_states(plan):
    t = T.LatticeTeacher(plan)
    s = plan.prototypes[list(cspace.STATE_COLUMNS)].to_numpy()[:200]
    lattice = FilterPolicy().fit(plan).predict(s)
    labels = t.label(s)
    turns = lattice != T.FORWARD
    assert (labels[turns] == lattice[turns]).all()
    assert (labels == lattice).mean() > 0.9


def test_turned_copies_keep_distances():
    s = np.stack([_state((60, 0), 180.0, (40, 0)), _state((20, 40), -90.0, (20, 20))])
    out = T.turned(s, 3, 30.0, np.random.default_rng(1))
    assert out.shape == (8, 6)
    expect = np.concatenate([s, np.repeat(s, 3, axis=0)])
    np.testing.assert_array_equal(out[:, [0, 2, 4]], expect[:, [0, 2, 4]])
    np.testing.assert_allclose(cspace.wrap_deg(out[:, 3] - out[:, 1]), cspace.wrap_deg(out[:, 5]), atol=1e-6)
    np.testing.assert_array_equal(out, T.turned(s, 3, 30.0, np.random.default_rng(1)))


def test_condense_decides_like_the_labels(plan):
    rng = np.random.default_rng(0)
    base = plan.prototypes[list(cspace.STATE_COLUMNS)].to_numpy()[:50]
    s = T.turned(base, 4, 40.0, rng)
    labels = T.LatticeTeacher(plan).label(s)
    grown = T.condense(plan, s, labels, passes=5)
    assert len(grown.prototypes) > len(plan.prototypes)
    assert (FilterPolicy().fit(grown).predict(s) == labels).mean() > 0.99
    assert set(map(tuple, grown.dbms[["sbm", "dbm"]].to_numpy())) == set(map(tuple, plan.dbms[["sbm", "dbm"]].to_numpy()))
    assert grown.summary["teacher_states"] == len(grown.prototypes) - len(plan.prototypes)


def test_aggregate_is_deterministic(plan, tmp_path):
    starts = plan.prototypes[list(cspace.STATE_COLUMNS)].to_numpy()[:20]

    def rollout(policy, i):  # a stand-in episode: three states around start i
        policy.reset()
        for d in (0.0, 3.0, -7.0):
            s = starts[i].copy()
            s[1] = cspace.wrap_deg(s[1] + d)
            s[3] = cspace.wrap_deg(s[3] + d) if s[2] > 0 else 0.0
            policy.step(s)

    a = T.aggregate(plan, rollout, range(20), rounds=1, copies=2, seed=3, explore=0.1)
    b = T.aggregate(plan, rollout, range(20), rounds=1, copies=2, seed=3, explore=0.1)
    assert a.plan_id == b.plan_id != plan.plan_id
    assert a.params["teacher"]["copies"] == 2
    PL.save_plan(a, tmp_path / "g")
    assert PL.load_plan(tmp_path / "g").plan_id == a.plan_id
