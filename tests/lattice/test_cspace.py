import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rplan.lattice import cspace


def test_hand_computed_straight_ahead():
    s = cspace.features([0, 0], 0, [20, 0], [40, 0])
    np.testing.assert_allclose(s, [20, 0, 40, 0, 20, 0])


def test_box_to_the_left_and_goal_behind():
    # heading 90 deg (up); box at +x is to the robot's right: bearing -90
    s = cspace.features([0, 0], 90, [20, 0], [0, -20])
    # goal straight behind: 180; a_bg = wrap(180 - (-90)) = wrap(270) = -90
    np.testing.assert_allclose(s, [20, -90, 20, 180, np.hypot(20, 20), -90])


def test_wrap_half_open_interval():
    np.testing.assert_array_equal(cspace.wrap_deg([180, -180, 540, -540, 0, 360, 181, -181]),
                                  [180, 180, 180, 180, 0, 0, -179, 179])


def test_goal_bearing_is_zero_on_the_goal():
    s = cspace.features([20, 20], 135, [40, 20], [20, 20])
    assert s[2] == 0 and s[3] == 0
    assert s[5] == cspace.wrap_deg(0 - s[1])


def test_diagonal_heading_bearings_exact():
    s = cspace.features([0, 0], 45, [20, 20], [40, 0])
    assert s[1] == 0.0
    assert s[3] == -45.0
    assert s[5] == -45.0


def test_distance_weights_a_45_degree_turn_like_one_step():
    a = cspace.features([0, 0], 0, [20, 0], [40, 0])
    b = cspace.features([0, 0], 45, [20, 0], [40, 0])
    # two sub-spaces rotate by 45 deg; box-goal sub-space does not
    assert cspace.distance(a, b, 20 / 45) == pytest.approx(40.0)


def test_distance_wraps_angles():
    a = np.array([10, 179, 10, 0, 10, 0.0])
    b = np.array([10, -179, 10, 0, 10, 0.0])
    assert cspace.distance(a, b, 1.0) == pytest.approx(2.0)


def test_goal_state():
    np.testing.assert_array_equal(cspace.goal_state(20), [20, 0, 20, 0, 0, 0])
    s = cspace.features([0, 0], 0, [20, 0], [20, 0])
    np.testing.assert_allclose(s, cspace.goal_state(20))


angles = st.floats(-720, 720, allow_nan=False)
states = st.lists(st.floats(-500, 500, allow_nan=False), min_size=6, max_size=6).map(np.array)


@given(angles)
def test_wrap_range_property(a):
    w = float(cspace.wrap_deg(a))
    assert -180 < w <= 180
    assert np.isclose(np.cos(np.radians(w)), np.cos(np.radians(a)), atol=1e-9)


@given(states, states, states)
def test_distance_is_a_metric(s, t, u):
    lam = 20 / 45
    d = lambda x, y: float(cspace.distance(x, y, lam))  # noqa: E731
    assert d(s, s) == pytest.approx(0, abs=1e-9)
    assert d(s, t) == pytest.approx(d(t, s), rel=1e-9, abs=1e-9)
    assert d(s, u) <= d(s, t) + d(t, u) + 1e-6


def test_pairwise_matches_distance():
    rng = np.random.default_rng(0)
    a = rng.uniform(-180, 180, (5, 6))
    b = rng.uniform(-180, 180, (4, 6))
    m = cspace.pairwise_distance(a, b, 0.5)
    for i in range(5):
        for j in range(4):
            assert m[i, j] == pytest.approx(cspace.distance(a[i], b[j], 0.5))


def test_features_one_agrees_with_vectorised():
    rng = np.random.default_rng(5)
    for _ in range(500):
        r, b, g = rng.uniform(-100, 200, (3, 2))
        h = rng.uniform(-400, 400)
        if rng.random() < 0.2:
            g = r.copy()
        np.testing.assert_allclose(cspace.features_one(*r, h, *b, *g), cspace.features(r, h, b, g), atol=1e-8)
