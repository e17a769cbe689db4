"""Tests of the validation suites, batch runs and metrics (rplan.physics.suites)."""

from __future__ import annotations

import json
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import norm

from rplan.physics.bodies import FAILURE_REASONS
from rplan.physics.configs import (
    ARENA_COLUMNS,
    CONFIG_COLUMNS,
    MAP_BOUNDS,
    SUITE_COLUMNS,
    arena_for,
    load_configs,
    with_arenas,
)
from rplan.physics.metrics import summarise, wilson_interval
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import METRIC_COLUMNS, episode_seed, run_chunk, run_suite
from rplan.physics.suites import (
    MIN_BOX_GOAL,
    MIN_ROBOT_BOX,
    lattice_suite,
    outside_map_suite,
    robustness_suite,
    unseen_suite,
)


class ChaseBox:
    """Cheap picklable policy: face the box, then drive (pushes it somewhere)."""

    def predict(self, states: np.ndarray) -> np.ndarray:
        a = np.asarray(states, dtype=float)[:, 1]
        return np.where(a > 10.0, 1, np.where(a < -10.0, 2, 0)).astype(np.int64)


SHORT = PhysicsParams(time_limit_s=8.0, noise_dist_px=0.5, noise_angle_deg=1.0)


def _gen(fn, seed=0, **kw):
    return fn(np.random.default_rng(seed), **kw)


# --------------------------------------------------------------------------
# Suites
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "fn,kw",
    [
        (lattice_suite, {"n": 50}),
        (unseen_suite, {"n": 50}),
        (outside_map_suite, {"n_robot": 20, "n_robot_box": 20}),
        (robustness_suite, {"n_per_subset": 10}),
    ],
)
def test_suites_deterministic_and_well_formed(fn, kw):
    a = _gen(fn, 3, **kw)
    b = _gen(fn, 3, **kw)
    c = _gen(fn, 4, **kw)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert not a[list(CONFIG_COLUMNS)].equals(c[list(CONFIG_COLUMNS)])
    assert list(a.columns) == list(SUITE_COLUMNS)
    num = a[[c for c in SUITE_COLUMNS if c not in ("suite", "subset")]]
    assert all(np.issubdtype(t, np.floating) for t in num.dtypes)
    assert np.isfinite(a[list(CONFIG_COLUMNS + ARENA_COLUMNS)].to_numpy()).all()
    h = a["heading_deg"].to_numpy()
    assert ((h > -180) & (h <= 180)).all()
    # the arena holds every start with the room to spare (40 px)
    for who in ("robot", "box", "goal"):
        assert (a[f"{who}_x"] >= a["arena_xmin"] + 40 - 1e-9).all()
        assert (a[f"{who}_x"] <= a["arena_xmax"] - 40 + 1e-9).all()
        assert (a[f"{who}_y"] >= a["arena_ymin"] + 40 - 1e-9).all()
        assert (a[f"{who}_y"] <= a["arena_ymax"] - 40 + 1e-9).all()
    assert a["suite"].nunique() == 1


def test_lattice_suite_ranges():
    df = _gen(lattice_suite, 0, n=400)
    assert len(df) == 400
    for c in ("robot_x", "box_x", "goal_x"):
        assert set(df[c]) <= {0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0}
    for c in ("robot_y", "box_y", "goal_y"):
        assert set(df[c]) <= {0.0, 20.0, 40.0, 60.0, 80.0}
    assert set(df["heading_deg"]) <= {0.0, 45.0, 90.0, 135.0, 180.0, -135.0, -90.0, -45.0}
    assert len(set(df["heading_deg"])) == 8
    assert ((df.robot_x != df.box_x) | (df.robot_y != df.box_y)).all()
    assert ((df.goal_x != df.box_x) | (df.goal_y != df.box_y)).all()
    assert not df.duplicated(list(CONFIG_COLUMNS)).any()
    assert (df[list(ARENA_COLUMNS)].to_numpy() == [-40.0, -40.0, 160.0, 120.0]).all()
    assert (df["subset"] == "lattice").all()


def test_lattice_suite_can_enumerate_a_small_map():
    # 2 x 2 map points: 4 * 8 * 3 * 3 = 288 configurations, all distinct
    df = lattice_suite(np.random.default_rng(0), n=288, map_bounds=(0.0, 0.0, 20.0, 20.0))
    assert len(df.drop_duplicates(list(CONFIG_COLUMNS))) == 288
    with pytest.raises(ValueError):
        lattice_suite(np.random.default_rng(0), n=289, map_bounds=(0.0, 0.0, 20.0, 20.0))


def test_unseen_suite_ranges():
    df = _gen(unseen_suite, 1, n=300)
    for who in ("robot", "box", "goal"):
        assert df[f"{who}_x"].between(0, 120).all() and df[f"{who}_y"].between(0, 80).all()
    assert (np.hypot(df.box_x - df.robot_x, df.box_y - df.robot_y) >= MIN_ROBOT_BOX).all()
    assert (np.hypot(df.goal_x - df.box_x, df.goal_y - df.box_y) >= MIN_BOX_GOAL).all()
    # off the lattice
    on = (df[["robot_x", "robot_y", "box_x", "box_y"]] % 20 == 0).any(axis=1)
    assert not on.any()
    assert df["heading_deg"].std() > 80  # spread over the circle


def test_outside_map_suite_ranges():
    df = _gen(outside_map_suite, 2, n_robot=60, n_robot_box=40)
    assert df["subset"].value_counts().to_dict() == {"robot_outside": 60, "robot_box_outside": 40}

    def inside(x, y):
        return (x >= 0) & (x <= 120) & (y >= 0) & (y <= 80)

    assert not inside(df.robot_x, df.robot_y).any()
    assert df.robot_x.between(-120, 240).all() and df.robot_y.between(-120, 200).all()
    a = df[df.subset == "robot_outside"]
    b = df[df.subset == "robot_box_outside"]
    assert inside(a.box_x, a.box_y).all() and not inside(b.box_x, b.box_y).any()
    assert inside(df.goal_x, df.goal_y).all()
    # arenas are enlarged per row, never smaller than the searched world
    assert (df.arena_xmin <= -40).all() and (df.arena_xmax >= 160).all()
    assert (df.arena_xmin < -40).any()


def test_robustness_suite_ranges():
    df = _gen(robustness_suite, 5, n_per_subset=30)
    subsets = set(df["subset"])
    assert {"mass", "friction", "kick", "noise_1px_2deg", "noise_2px_5deg", "noise_4px_10deg"} == subsets
    m = df[df.subset == "mass"]
    assert m.box_mass_scale.between(0.5, 2.0).all() and (m.friction_scale == 1).all()
    f = df[df.subset == "friction"]
    assert f.friction_scale.between(0.5, 2.0).all() and (f.box_mass_scale == 1).all()
    k = df[df.subset == "kick"]
    assert k.kick_t_s.between(1.0, 15.0).all()
    assert np.hypot(k.kick_ix, k.kick_iy).between(100.0, 400.0).all()
    assert df[df.subset != "kick"].kick_t_s.isna().all()
    n = df[df.subset == "noise_4px_10deg"]
    assert (n.noise_dist_px == 4).all() and (n.noise_angle_deg == 10).all()
    assert df[~df.subset.str.startswith("noise")].noise_dist_px.isna().all()


def test_arena_for():
    df = pd.DataFrame([dict(robot_x=-100.0, robot_y=10.0, heading_deg=0.0, box_x=50.0, box_y=50.0,
                            goal_x=10.0, goal_y=130.0)])
    assert arena_for(df, MAP_BOUNDS, 40.0) == (-140.0, -40.0, 160.0, 170.0)
    inside = pd.DataFrame([dict(robot_x=10.0, robot_y=10.0, heading_deg=0.0, box_x=50.0, box_y=50.0,
                                goal_x=10.0, goal_y=30.0)])
    assert arena_for(inside) == (-40.0, -40.0, 160.0, 120.0)
    both = pd.concat([df, inside], ignore_index=True)
    per_row = with_arenas(both)
    assert per_row.loc[1, list(ARENA_COLUMNS)].tolist() == [-40.0, -40.0, 160.0, 120.0]
    assert arena_for(both) == (-140.0, -40.0, 160.0, 170.0)


# --------------------------------------------------------------------------
# load_configs
# --------------------------------------------------------------------------


def _good_frame():
    return pd.DataFrame(
        {"robot_x": [0.0, 10.5], "robot_y": [40.0, 10.0], "heading_deg": [0.0, 93.0], "box_x": [20.0, 60.0],
         "box_y": [40.0, 40.0], "goal_x": [100.0, 100.0], "goal_y": [40.0, 20.0]}
    )


def test_load_configs_csv_and_parquet(tmp_path):
    df = _good_frame()
    p1 = tmp_path / "c.csv"
    df.to_csv(p1, index=False)
    p2 = tmp_path / "c.parquet"
    df.to_parquet(p2)
    a = load_configs(p1)
    b = load_configs(p2)
    pd.testing.assert_frame_equal(a, b)
    assert a[list(CONFIG_COLUMNS)].equals(df)
    assert (a[list(ARENA_COLUMNS)].to_numpy() == [-40, -40, 160, 120]).all()
    assert (a["suite"] == "user").all()
    m, _ = run_suite(a, ChaseBox(), PhysicsParams(time_limit_s=2.0))
    assert len(m) == 2


def _assert_one_line(exc, path):
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(path) in msg
    return msg


@pytest.mark.parametrize(
    "case",
    ["missing", "nan", "non_numeric", "garbage_csv", "garbage_parquet", "directory", "nonexistent", "empty",
     "unknown_column", "overlap", "bad_extension", "inf"],
)
def test_load_configs_errors(tmp_path, case):
    df = _good_frame()
    path = tmp_path / "c.csv"
    expect = None
    if case == "missing":
        df.drop(columns=["goal_y"]).to_csv(path, index=False)
        expect = "goal_y"
    elif case == "nan":
        df.loc[1, "box_x"] = np.nan
        df.to_csv(path, index=False)
        expect = "box_x"
    elif case == "inf":
        df.loc[1, "box_x"] = np.inf
        path = tmp_path / "c.parquet"
        df.to_parquet(path)
        expect = "infinite"
    elif case == "non_numeric":
        df = df.astype({"heading_deg": object})
        df.loc[0, "heading_deg"] = "north"
        df.to_csv(path, index=False)
        expect = "heading_deg"
    elif case == "garbage_csv":
        path.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8)))
    elif case == "garbage_parquet":
        path = tmp_path / "c.parquet"
        path.write_bytes(b"PAR1" + bytes(range(256)) * 8)
    elif case == "directory":
        path = tmp_path / "dir.csv"
        path.mkdir()
        expect = "not a file"
    elif case == "nonexistent":
        path = tmp_path / "nope.csv"
        expect = "no such file"
    elif case == "empty":
        path.write_text("")
    elif case == "unknown_column":
        df["heading"] = 1.0
        df.to_csv(path, index=False)
        expect = "heading"
    elif case == "overlap":
        df.loc[0, "box_x"] = 5.0
        df.to_csv(path, index=False)
        expect = "overlap"
    elif case == "bad_extension":
        path = tmp_path / "c.txt"
        df.to_csv(path, index=False)
        expect = ".txt"
    with pytest.raises(ValueError) as exc:
        load_configs(path)
    msg = _assert_one_line(exc, path)
    if expect:
        assert expect in msg


# --------------------------------------------------------------------------
# Running suites
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_suite():
    rng = np.random.default_rng(11)
    return pd.concat([lattice_suite(rng, 6), unseen_suite(rng, 6), robustness_suite(rng, 1)], ignore_index=True)


def test_run_suite_metrics(small_suite):
    m, traces = run_suite(small_suite, ChaseBox(), SHORT, seed=3, record_trace_for=[0, 5])
    assert list(m.columns) == list(METRIC_COLUMNS)
    assert list(m["config_index"]) == list(range(len(small_suite)))
    assert m["success"].dtype == bool
    assert set(m["failure"]) <= set(FAILURE_REASONS)
    assert ((m["failure"] == "") == m["success"]).all()
    assert (m["time_s"] <= SHORT.limits.time_limit_s + 1e-9).all()
    assert (m["best_distance"] <= m["final_distance"] + 1e-9).all()
    assert (m["best_distance"] <= m["initial_distance"] + 1e-9).all()
    assert sorted(traces) == [0, 5]
    assert list(m["suite"]) == list(small_suite["suite"]) and list(m["subset"]) == list(small_suite["subset"])


def test_results_independent_of_chunking(small_suite):
    full, tr_full = run_suite(small_suite, ChaseBox(), SHORT, seed=3, record_trace_for=True)
    n = len(small_suite)
    order = list(range(n))[::-1]
    parts = [run_chunk(small_suite, order[i:i + 4], ChaseBox(), SHORT, seed=3, record_trace_for=True)
             for i in range(0, n, 4)]
    m = pd.concat([p[0] for p in parts]).sort_values("config_index").reset_index(drop=True)
    pd.testing.assert_frame_equal(m, full, check_exact=True)
    for p in parts:
        for ci, t in p[1].items():
            pd.testing.assert_frame_equal(t, tr_full[ci], check_exact=True)
    other, _ = run_suite(small_suite, ChaseBox(), SHORT, seed=4)
    assert not other.equals(full)  # the seed matters (noise)


def test_config_index_column_drives_seeds(small_suite):
    df = small_suite.copy()
    df["config_index"] = np.arange(100, 100 + len(df))
    m, _ = run_suite(df.iloc[::-1].reset_index(drop=True), ChaseBox(), SHORT, seed=3)
    m2, _ = run_suite(df, ChaseBox(), SHORT, seed=3)
    pd.testing.assert_frame_equal(
        m.sort_values("config_index").reset_index(drop=True), m2, check_exact=True
    )
    dup = df.copy()
    dup.loc[1, "config_index"] = 100
    with pytest.raises(ValueError):
        run_suite(dup, ChaseBox(), SHORT)


def test_episode_seed_is_a_spawned_child():
    child = np.random.SeedSequence(42).spawn(8)[5]
    assert episode_seed(42, 5).generate_state(4).tolist() == child.generate_state(4).tolist()


def _chunk_worker(args):
    df, idx, seed = args
    return run_chunk(df, idx, ChaseBox(), SHORT, seed=seed)[0]


def test_run_chunk_over_processes(small_suite):
    full, _ = run_suite(small_suite, ChaseBox(), SHORT, seed=3)
    n = len(small_suite)
    jobs = [(small_suite, list(range(i, n, 2)), 3) for i in range(2)]
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as ex:
        parts = list(ex.map(_chunk_worker, jobs))
    m = pd.concat(parts).sort_values("config_index").reset_index(drop=True)
    pd.testing.assert_frame_equal(m, full, check_exact=True)


def test_every_suite_runs_and_summarises():
    rng = np.random.default_rng(0)
    df = pd.concat([lattice_suite(rng, 3), unseen_suite(rng, 3), outside_map_suite(rng, 2, 2),
                    robustness_suite(rng, 1)], ignore_index=True)
    assert set(df["suite"]) == {"lattice", "unseen", "outside_map", "robustness"}
    m, _ = run_suite(df, ChaseBox(), PhysicsParams(time_limit_s=1.0))
    s = summarise(m)
    assert set(s) == {"lattice", "unseen", "outside_map", "robustness"}
    assert sum(v["n"] for v in s.values()) == len(df)


# --------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------


def test_wilson_is_scipys_interval_to_the_last_bit():
    """The hand formula (no scipy.stats at import) gives binomtest's Wilson bounds as the same floats."""
    from scipy.special import ndtri
    from scipy.stats import binomtest
    from rplan.physics.metrics import NORMAL_QUANTILES

    for c, z in NORMAL_QUANTILES.items():
        assert z == float(ndtri(0.5 + 0.5 * c))
    for n in (*range(1, 60), 250, 900, 1000, 2700, 323_680):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            for c in (0.95, 0.99, 0.8):  # 0.8 is outside the table: the stdlib's quantile, within ulps of scipy's
                ci = binomtest(k, n).proportion_ci(confidence_level=c, method="wilson")
                want = (float(ci.low), float(ci.high))
                got = wilson_interval(k, n, c)
                assert got == (want if c in NORMAL_QUANTILES else pytest.approx(want, rel=1e-14, abs=1e-15)), (k, n, c)
    with pytest.raises(ValueError):
        wilson_interval(1, 2, confidence=1.0)


def test_wilson_known_values():
    # hand values: centre (p + z^2/2n) / (1 + z^2/n), half-width z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n)
    z = float(norm.ppf(0.975))
    z2 = z * z

    def hand(k, n):
        p = k / n
        c, h = (p + z2 / (2 * n)) / (1 + z2 / n), z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
        return c - h, c + h

    for k, n in ((0, 10), (10, 10), (5, 10), (37, 250)):
        assert wilson_interval(k, n) == pytest.approx(hand(k, n), abs=1e-12)
    assert wilson_interval(5, 10) == pytest.approx((0.236593, 0.763407), abs=1e-6)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(11, 10)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 5000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_properties(kn):
    k, n = kn
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    lo99, hi99 = wilson_interval(k, n, confidence=0.99)
    assert lo99 <= lo + 1e-12 and hi99 >= hi - 1e-12


def test_summarise():
    m = pd.DataFrame(
        {
            "suite": ["a"] * 4 + ["b"] * 2,
            "subset": ["x", "x", "y", "y", "b", "b"],
            "success": [True, True, False, False, True, False],
            "failure": ["", "", "timeout", "no_progress", "", "timeout"],
            "time_s": [10.0, 20.0, 60.0, 15.0, 5.0, 60.0],
            "robot_path_px": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            "box_path_px": [1.0] * 6,
            "final_distance": [1.0] * 6,
            "switches": [1] * 6,
        }
    )
    s = summarise(m)
    assert set(s) == {"a", "b"}
    a = s["a"]
    assert a["n"] == 4 and a["successes"] == 2 and a["success_rate"] == 0.5
    assert a["success_ci95"] == pytest.approx(list(wilson_interval(2, 4)))
    assert a["time_median_s"] == 15.0 and a["time_p95_s"] == pytest.approx(19.5)
    assert a["failures"] == {"timeout": 1, "no_progress": 1}
    assert a["robot_path_median_px"] == 2.5
    json.dumps(s)  # serialisable
    s2 = summarise(m, by=("suite", "subset"))
    assert set(s2) == {"a/x", "a/y", "b/b"}
    assert s2["a/y"]["time_median_s"] is None
    assert set(summarise(m.drop(columns=["suite", "subset"]))) == {"all"}


def test_summarise_accepts_object_success_column():
    m = pd.DataFrame({"suite": ["a"] * 3, "success": pd.Series([True, False, True], dtype=object),
                      "failure": ["", "timeout", ""], "time_s": [1.0, 60.0, 2.0], "robot_path_px": [1.0] * 3,
                      "box_path_px": [1.0] * 3, "final_distance": [1.0] * 3, "switches": [1] * 3})
    s = summarise(m)["a"]
    assert s["successes"] == 2 and s["failures"] == {"timeout": 1}
