import numpy as np
import pytest

from rplan.lattice.world import FORWARD, TURN_LEFT, TURN_RIGHT, World


def step1(w, pose, a):
    out = w.step(*pose, a)
    return tuple(int(x) for x in out[:5]), bool(out[5])


def test_paper_sizes():
    w = World()
    assert (w.nx_map, w.ny_map) == (7, 5) and w.nx_map * w.ny_map == 35
    assert (w.nx, w.ny) == (11, 9)


@pytest.mark.parametrize("k,di,dj", [(0, 1, 0), (1, 1, 1), (2, 0, 1), (3, -1, 1), (4, -1, 0), (5, -1, -1), (6, 0, -1), (7, 1, -1)])
def test_forward_moves_along_heading(k, di, dj):
    w = World()
    (ri, rj, kk, bi, bj), ok = step1(w, (3, 2, k, 6, 4), FORWARD)
    assert ok and (ri, rj, kk) == (3 + di, 2 + dj, k) and (bi, bj) == (6, 4)


def test_turns_wrap_heading():
    w = World()
    assert step1(w, (0, 0, 7, 3, 3), TURN_LEFT)[0][2] == 0
    assert step1(w, (0, 0, 0, 3, 3), TURN_RIGHT)[0][2] == 7


def test_push_moves_box_the_same_way():
    w = World()
    assert step1(w, (1, 1, 0, 2, 1), FORWARD) == ((2, 1, 0, 3, 1), True)
    assert step1(w, (1, 1, 1, 2, 2), FORWARD) == ((2, 2, 1, 3, 3), True)  # diagonal push


def test_walls_block_robot_and_box():
    w = World()  # world i in -2..8, j in -2..6
    assert step1(w, (8, 0, 0, 0, 0), FORWARD)[1] is False  # robot would leave
    assert step1(w, (7, 0, 0, 8, 0), FORWARD)[1] is False  # box would leave
    assert step1(w, (6, 0, 0, 7, 0), FORWARD)[1] is True  # box may enter the margin
    # not applicable leaves the pose unchanged
    assert step1(w, (8, 0, 0, 0, 0), FORWARD)[0] == (8, 0, 0, 0, 0)


def test_margin_zero_box_on_edge_cannot_be_pushed_inward_from_outside():
    w = World(margin=0)
    # robot cannot stand left of a box at i = 0, so pushing it +x is impossible from there
    assert not w.in_world(-1, 0)


def test_encode_decode_roundtrip():
    w = World()
    s = np.arange(w.n_states)
    np.testing.assert_array_equal(w.encode(*w.decode(s)), s)


def test_successors_consistent_with_step():
    w = World(width_px=40, height_px=20, cell=20, margin=1)
    succ = w.successors
    rng = np.random.default_rng(1)
    for s in rng.choice(w.n_states, 200, replace=False):
        pose = w.decode(s)
        for a in range(3):
            out = w.step(*pose, a)
            valid = not (pose[0] == pose[3] and pose[1] == pose[4])
            expect = int(w.encode(*out[:5])) if (out[5] and valid) else -1
            assert succ[s, a] == expect


def test_robot_passes_over_goal_and_goal_states():
    w = World()
    g = w.goal_states(3, 2)
    _, _, _, bi, bj = w.decode(g)
    assert (bi == 3).all() and (bj == 2).all() and len(g) == (w.n_cells - 1) * 8
