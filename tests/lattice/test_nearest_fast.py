"""The fast exact nearest-prototype search: brute force and the original algorithm agree bit for bit."""

import numpy as np
import pytest

from rplan.lattice import cspace
from rplan.lattice import nearest as N
from rplan.lattice import nearest_kernel as K
from rplan.lattice.nearest_bounds import LeafTree

AW = 20.0 / 45.0
TOL = 1e-9


def brute_query(points, priority, group, states, runner_up, keep=None):
    """Reference: best / runner-up over every prototype, ties to the lowest priority then index."""
    keep = np.arange(len(points)) if keep is None else keep
    d = cspace.pairwise_distance(states, points[keep], AW)
    big = np.iinfo(np.int64).max
    pri, grp = priority[keep], group[keep]
    out = []
    for row in d:
        j = int(np.argmin(np.where(row <= row.min() + TOL, pri, big)))
        res = [int(keep[j]), row[j], -1, np.inf]
        if runner_up:
            other = grp != grp[j]
            if other.any():
                r2 = np.where(other, row, np.inf)
                j2 = int(np.argmin(np.where(other & (r2 <= r2.min() + TOL), pri, big)))
                res[2:] = [int(keep[j2]), row[j2]]
        out.append(res)
    out = np.array(out, dtype=object).reshape(-1, 4)
    return (out[:, 0].astype(np.int64), out[:, 1].astype(float), out[:, 2].astype(np.int64), out[:, 3].astype(float))


def legacy_query(idx, states, runner_up):
    """The original algorithm (torus KD-tree K nearest, then ball / brute force) for every row."""
    s = np.asarray(states, float)
    n = len(s)
    best, bestd = np.full(n, -1, np.int64), np.full(n, np.inf)
    ru, rud = np.full(n, -1, np.int64), np.full(n, np.inf)

    def radius(d, i):
        _, bd, _, rd, _, _ = idx._pick(d, i, runner_up)
        return np.where(np.isfinite(rd), rd, np.inf) + TOL if runner_up else bd + TOL

    if idx.m and n:
        for rows, i, d in idx._legacy_candidates(s, radius):
            _, bd, _, rd, bi, ri = idx._pick(d, i, runner_up)
            best[rows], bestd[rows], ru[rows], rud[rows] = bi, bd, ri, rd
    best = np.where(best >= 0, idx.orig_index[np.maximum(best, 0)], -1)
    ru = np.where(ru >= 0, idx.orig_index[np.maximum(ru, 0)], -1)
    return best, bestd, ru, (rud if runner_up else np.full(n, np.inf))


def lattice_points(rng, m):
    """Lattice-like prototypes: distances on a 20 px grid, angles at atan2 of small offsets."""
    ang = np.array([0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0, 26.565051177, -63.434948823])
    s = np.empty((m, 6))
    s[:, 0::2] = rng.integers(0, 12, (m, 3)) * 20.0
    s[:, 1::2] = rng.choice(ang, (m, 3))
    return s


def dataset(rng, m, n_groups=6):
    pts = lattice_points(rng, m)
    pts[: m // 5] = pts[rng.integers(0, m, m // 5)]  # exact duplicates
    group = rng.integers(0, n_groups, m)
    priority = group.copy()  # one priority per group, as in the policy
    return pts, priority, group


def queries(rng, pts, kind, n):
    base = pts[rng.integers(0, len(pts), n)]
    if kind == "lattice":
        return base
    if kind == "noisy":
        q = base + rng.normal(0, 3.0, base.shape)
        q[:, 0::2] = np.abs(q[:, 0::2])
        return q
    if kind == "far":
        q = base.copy()
        q[:, 0::2] += 400.0
        return q
    return np.column_stack([rng.uniform(0, 250, n), rng.uniform(-180, 180, n)] * 3)


def same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("kind", ["lattice", "noisy", "far", "uniform"])
@pytest.mark.parametrize("runner_up", [False, True])
@pytest.mark.parametrize("dedupe", [False, True])
def test_matches_brute_force_and_original(kind, runner_up, dedupe):
    rng = np.random.default_rng(hash((kind, runner_up, dedupe)) % 2**32)
    pts, pri, grp = dataset(rng, 600)
    q = queries(rng, pts, kind, 300)
    idx = N.FilterIndex(pts, pri, grp, AW, k0=8, tie_tolerance=TOL, dedupe=dedupe)
    got = idx.query(q, runner_up)
    assert same(got, legacy_query(idx, q, runner_up))
    want = brute_query(pts, pri, grp, q, runner_up, keep=idx.orig_index)
    # the winner's distance and group are unique; the index too except among equal priorities
    assert np.array_equal(got[1], want[1])
    assert np.array_equal(grp[got[0]], grp[want[0]])
    if runner_up:
        assert np.array_equal(got[3], want[3])
        assert np.array_equal(np.where(got[2] >= 0, grp[got[2]], -1), np.where(want[2] >= 0, grp[want[2]], -1))


@pytest.mark.parametrize("kind", ["lattice", "noisy", "far", "uniform"])
@pytest.mark.parametrize("dedupe", [False, True])
def test_one_state_at_a_time_is_the_batch_answer(kind, dedupe, monkeypatch):
    """An agent's decision (one state, best only) takes the brute-force path up to ``_BRUTE_ONE``
    prototypes: the same answer, bit for bit, as the batch path, ties on the lattice included."""
    rng = np.random.default_rng(hash((kind, dedupe, 1)) % 2**32)
    pts, pri, grp = dataset(rng, 600)
    q = queries(rng, pts, kind, 200)
    idx = N.FilterIndex(pts, pri, grp, AW, k0=8, tie_tolerance=TOL, dedupe=dedupe)
    one = [idx.query(x[None]) for x in q]
    assert sum(idx._query_one(x) is not None for x in q) > len(q) // 2  # the brute-force path answers most
    monkeypatch.setattr(N, "_BRUTE_ONE", 0)  # every state through the batch path
    for x, got in zip(q, one):
        assert same(got, idx.query(x[None]))


@pytest.mark.parametrize("k0", [1, 2, 8, 32])
def test_unique_priorities_give_brute_force_indices(k0):
    rng = np.random.default_rng(k0)
    pts, _, grp = dataset(rng, 400)
    pri = rng.permutation(len(pts))  # all distinct: the answer is unique
    q = np.concatenate([queries(rng, pts, k, 60) for k in ("lattice", "noisy", "far", "uniform")])
    idx = N.FilterIndex(pts, pri, grp, AW, k0=k0, tie_tolerance=TOL)
    for ru in (False, True):
        got = idx.query(q, ru)
        assert same(got, brute_query(pts, pri, grp, q, ru))
        assert same(got, legacy_query(idx, q, ru))


def test_equal_distances_and_wrap():
    # prototypes symmetric about the query (equal D), on both sides of the +-180 seam
    q = np.array([[100.0, 180.0, 50.0, 0.0, 30.0, -179.0]])
    pts = np.array([[100.0, 170.0, 50.0, 0.0, 30.0, -179.0], [100.0, -170.0, 50.0, 0.0, 30.0, -179.0],
                    [100.0, 180.0, 50.0, 10.0, 30.0, -179.0], [100.0, 180.0, 50.0, -10.0, 30.0, -179.0],
                    [100.0, 180.0, 50.0, 0.0, 30.0, 171.0]])
    for pri in ([3, 1, 2, 1, 0], [0, 0, 0, 0, 0], [4, 3, 2, 1, 0]):
        pri = np.array(pri)
        grp = np.array([0, 1, 2, 1, 0])
        idx = N.FilterIndex(pts, pri, grp, AW)
        for ru in (False, True):
            got = idx.query(q, ru)
            assert same(got, legacy_query(idx, q, ru))
            assert np.array_equal(got[1], brute_query(pts, pri, grp, q, ru)[1])


@pytest.mark.parametrize("m", [1, 2, 3])
def test_tiny_prototype_sets(m):
    rng = np.random.default_rng(m)
    pts = lattice_points(rng, m)
    grp = np.arange(m) % 2
    idx = N.FilterIndex(pts, grp, grp, AW, dedupe=True)
    q = np.concatenate([queries(rng, pts, k, 20) for k in ("lattice", "noisy", "uniform")])
    for ru in (False, True):
        assert same(idx.query(q, ru), brute_query(pts, grp, grp, q, ru))


def test_empty_inputs():
    idx = N.FilterIndex(np.zeros((0, 6)), np.zeros(0), np.zeros(0), AW)
    b, d, r, rd = idx.query(np.zeros((3, 6)), True)
    assert (b == -1).all() and np.isinf(d).all() and (r == -1).all() and np.isinf(rd).all()
    rng = np.random.default_rng(0)
    pts, pri, grp = dataset(rng, 50)
    idx = N.FilterIndex(pts, pri, grp, AW)
    out = idx.query(np.zeros((0, 6)), True)
    assert all(len(x) == 0 for x in out)
    assert list(idx.candidates(np.zeros((0, 6)), lambda d, i: d.min(axis=1))) == []


def test_candidates_cover_the_radius():
    rng = np.random.default_rng(5)
    pts, pri, grp = dataset(rng, 500)
    q = np.concatenate([queries(rng, pts, k, 80) for k in ("lattice", "noisy", "far", "uniform")])
    idx = N.FilterIndex(pts, pri, grp, AW, k0=2)
    margin = 7.0
    seen = np.zeros(len(q), int)
    for rows, i, d in idx.candidates(q, lambda d, i: d.min(axis=1) + margin):
        seen[rows] += 1
        full = cspace.pairwise_distance(q[rows], pts, AW)
        need = np.where(i >= 0, d, np.inf).min(axis=1) + margin
        for r, row in enumerate(rows):
            want = set(np.flatnonzero(full[r] <= need[r]).tolist())
            assert want <= set(i[r][i[r] >= 0].tolist())
        ok = i >= 0
        assert np.array_equal(d[ok], cspace.distance(q[rows][:, None, :].repeat(i.shape[1], 1)[ok], pts[i[ok]], AW))
    assert (seen == 1).all()


def brute_radius(full, grp, margin, two_groups):
    """Nearest distance (or nearest of another group than the nearest's) plus the margin, per row."""
    j = np.argmin(full, axis=1)
    if not two_groups:
        return full[np.arange(len(full)), j] + margin
    other = grp[None, :] != grp[j][:, None]
    return np.where(other, full, np.inf).min(axis=1) + margin


@pytest.mark.parametrize("margin", [0.0, TOL, 7.0])
@pytest.mark.parametrize("two_groups", [False, True])
def test_kernel_lists_every_prototype_within_the_radius(margin, two_groups):
    rng = np.random.default_rng(int(margin * 10) + two_groups)
    pts, _, grp = dataset(rng, 700)
    q = np.concatenate([queries(rng, pts, k, 50) for k in ("lattice", "noisy", "far", "uniform")])
    q[::7, 1::2] += 720.0  # unwrapped angles: D wraps the difference, so must the kernel
    q[::11, 1::2] -= 1080.0
    kt = K.KernelTree(LeafTree(pts, AW, leaf_size=8), grp)
    searched, rows, protos = K.candidate_lists(kt, q, margin, two_groups)
    full = cspace.pairwise_distance(q, pts, AW)
    np.testing.assert_allclose(searched, brute_radius(full, grp, margin, two_groups), rtol=0, atol=1e-6)
    got = set(zip(rows.tolist(), protos.tolist()))
    want = set(map(tuple, np.argwhere(full <= searched[:, None]).tolist()))
    assert want <= got
    assert np.all(np.diff(rows) >= 0)
    # beyond the radius, only the rounding slack
    assert np.all(full[rows, protos] <= searched[rows] + K.SLACK)


def test_kernel_threads_give_the_single_thread_lists():
    rng = np.random.default_rng(11)
    pts, _, grp = dataset(rng, 400)
    q = np.concatenate([queries(rng, pts, k, 2500) for k in ("noisy", "uniform")])
    kt = K.KernelTree(LeafTree(pts, AW, leaf_size=8), grp)
    threaded = K.candidate_lists(kt, q, TOL, True)
    assert len(q) >= K._THREADED
    radius, count, proto = K._run(kt, np.ascontiguousarray(q), TOL, True)
    assert np.array_equal(threaded[0], radius + 0.5 * K.SLACK)
    assert np.array_equal(threaded[1], np.repeat(np.arange(len(q)), count))
    assert np.array_equal(threaded[2], proto)
