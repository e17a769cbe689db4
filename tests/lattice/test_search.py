import heapq

import numpy as np
import pandas as pd
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from rplan.lattice import configurations, cspace, search
from rplan.lattice.world import World
from rplan.lattice.world_cache import WorldCache

LAM = 20 / 45


def brute_force_cost(w: World, cfg) -> float:
    """Independent uniform-cost search over poses with World.step and cspace.features."""
    goal = np.array([cfg.goal_i * w.cell, cfg.goal_j * w.cell], float)

    def feat(p):
        ri, rj, k, bi, bj = p
        return cspace.features([ri * w.cell, rj * w.cell], k * 45.0, [bi * w.cell, bj * w.cell], goal)

    start = (cfg.robot_i, cfg.robot_j, cfg.heading, cfg.box_i, cfg.box_j)
    best = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        c, p = heapq.heappop(heap)
        if c > best[p]:
            continue
        if (p[3], p[4]) == (cfg.goal_i, cfg.goal_j):
            return c
        fp = feat(p)
        for a in range(3):
            *q, ok = (int(x) for x in w.step(*p, a))
            if not ok:
                continue
            q = tuple(q)
            nc = c + float(cspace.distance(fp, feat(q), LAM))
            if nc < best.get(q, np.inf) - 1e-12:
                best[q] = nc
                heapq.heappush(heap, (nc, q))
    return np.inf


@pytest.fixture(scope="module")
def sample(small_world, small_configs):
    return small_configs.sample(40, random_state=3).sort_values("config_id")


def _costs(parts):
    return pd.concat([pd.DataFrame({"config_id": p.config_ids, "cost": p.cost, "status": p.status}) for p in parts]) \
        .set_index("config_id").sort_index()


def test_exact_matches_brute_force(small_world, sample):
    got = _costs(search.solve(small_world, sample, "exact", LAM))
    for cfg in sample.itertuples():
        assert got.cost[cfg.config_id] == pytest.approx(brute_force_cost(small_world, cfg), abs=1e-9)


def test_astar_zero_heuristic_equals_exact(small_world, sample):
    ex = _costs(search.solve(small_world, sample, "exact", LAM))
    az = _costs(search.solve(small_world, sample, "astar", LAM, heuristic="zero"))
    np.testing.assert_allclose(az.cost.to_numpy(), ex.cost.to_numpy(), atol=1e-9)


def test_exact_never_worse_than_paper_astar(small_configs, small_world):
    ex = _costs(search.solve(small_world, small_configs, "exact", LAM))
    ap = _costs(search.solve(small_world, small_configs, "astar", LAM))
    assert (ex.status == "solved").all() and (ap.status == "solved").all()
    assert (ex.cost.to_numpy() <= ap.cost.to_numpy() + 1e-9).all()


def test_paths_are_valid_and_end_on_goal(small_world, small_configs):
    for p in search.solve(small_world, small_configs.head(300), "exact", LAM):
        for n in range(len(p.config_ids)):
            states, actions = p.path(n)
            assert len(states) == len(actions) + 1
            for s, a, t in zip(states[:-1], actions, states[1:]):
                assert small_world.successors[s, a] == t
            _, _, _, bi, bj = small_world.decode(states[-1])
            assert (bi, bj) == (p.goal_i[n], p.goal_j[n])
            # reported cost is the sum of the step costs
            assert p.cost[n] == pytest.approx(p.step_costs[p.action_offsets[n]:p.action_offsets[n + 1]].sum())


def test_tie_breaking_prefers_forward_then_left():
    # Robot at (0,0) facing +x, box right ahead, goal one further: push is the only optimum.
    w = World(width_px=60, height_px=20, cell=20, margin=1)
    cf = pd.DataFrame([dict(config_id=0, robot_i=0, robot_j=0, heading=0, box_i=1, box_j=0, goal_i=2, goal_j=0)])
    p = search.solve(w, cf)[0]
    assert p.path(0)[1].tolist() == [0]
    # Facing away (heading 4): turning left or right four times costs the same; left wins.
    cf.loc[0, "heading"] = 4
    acts = search.solve(w, cf)[0].path(0)[1].tolist()
    assert acts[:4] == [1, 1, 1, 1]


def test_unsolvable_configurations_are_kept_with_status():
    w = World(width_px=40, height_px=20, cell=20, margin=0)
    cf = configurations.enumerate_all(w)
    parts = search.solve(w, cf)
    status = np.concatenate([p.status for p in parts])
    assert len(status) == len(cf)
    assert (status == search.NO_SOLUTION).sum() > 0 and (status == search.SOLVED).sum() > 0
    costs = np.concatenate([p.cost for p in parts])
    assert np.isinf(costs[status == search.NO_SOLUTION]).all()


def test_astar_audit_reports_excess(small_world, small_configs):
    df = search.audit_astar(small_world, small_configs.head(50), LAM)
    assert len(df) == 50
    assert (df.excess >= -1e-12).all()
    assert (df.astar_cost >= df.optimal_cost - 1e-9).all()


def test_paper_costs_against_networkx_on_two_goals(paper_world):
    nx = pytest.importorskip("networkx")
    cf = configurations.enumerate_all(paper_world)
    for gi, gj in [(0, 0), (3, 2)]:
        sub = cf[(cf.goal_i == gi) & (cf.goal_j == gj)]
        p = search.solve(paper_world, sub)[0]
        g = search.goal_graph(paper_world, gi, gj, LAM)
        G = nx.DiGraph()
        G.add_nodes_from(np.flatnonzero(g.is_goal).tolist())
        src, act = np.nonzero(np.isfinite(g.costs))
        dst = g.successors[src, act]
        # reversed edges, multi-source from all goal states
        G.add_weighted_edges_from(zip(dst.tolist(), src.tolist(), g.costs[src, act].tolist()))
        dist = nx.multi_source_dijkstra_path_length(G, set(np.flatnonzero(g.is_goal).tolist()))
        starts = search.start_states(paper_world, sub)
        ref = np.array([dist.get(int(s), np.inf) for s in starts])
        np.testing.assert_allclose(p.cost, ref, atol=1e-6)


def test_goal_graph_matches_cspace_on_every_state(paper_world):
    g = search.goal_graph(paper_world, 2, 3, LAM)
    s = np.arange(paper_world.n_states)
    np.testing.assert_array_equal(g.features, paper_world.state_features(s, 2, 3))
    src, act = np.nonzero(np.isfinite(g.costs))
    ref = cspace.distance(g.features[src], g.features[g.successors[src, act]], LAM)
    np.testing.assert_array_equal(g.costs[src, act], ref)


@pytest.mark.parametrize("goal", [(0, 0), (3, 2), (6, 4)])
def test_goal_graph_shortcuts_are_exact(paper_world, goal):
    """The heuristic term by term and the Dijkstra on the world's reversed CSR (edges out of goal
    states kept, at +inf) are the plain computations to the bit."""
    g = search.goal_graph(paper_world, *goal, LAM)
    want_h = cspace.distance(g.features, cspace.goal_state(paper_world.cell), LAM)
    np.testing.assert_array_equal(search.heuristic_values(g, LAM), want_h)
    np.testing.assert_array_equal(g.feature_rows, g.features.T)
    src, act = np.nonzero(np.isfinite(g.costs))
    n = paper_world.n_states
    rev = csr_matrix((g.costs[src, act], (g.successors[src, act], src)), shape=(n, n))
    want_v = dijkstra(rev, directed=True, indices=np.flatnonzero(g.is_goal), min_only=True)
    np.testing.assert_array_equal(search.cost_to_go(g), want_v)


def _same_paths(a, b) -> None:
    for f in search.PATH_FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and np.array_equal(x, y), f
    assert a.state_features is b.state_features


@pytest.mark.parametrize("margin", [0, 1])
def test_one_start_solved_from_the_stopped_dijkstra_is_the_full_solve_to_the_bit(margin):
    """solve_exact_one (rule (c)'s single start, a Dijkstra stopped past the start) gives solve_exact's
    Paths field for field, for every configuration of a few goals, unsolvable ones included."""
    w = World(width_px=60, height_px=40, cell=20, margin=margin)
    for gi, gj in ((0, 0), (3, 2), (1, 1)):
        cf = configurations.enumerate_goal(w, gi, gj)
        g = search.goal_graph(w, gi, gj, LAM)
        starts = search.start_states(w, cf)
        full = search.solve_exact(g, cf.config_id.to_numpy(), starts)
        for n in range(len(cf)):
            one = search.solve_exact_one(g, int(cf.config_id.iat[n]), int(starts[n]))
            ref = search.solve_exact(g, cf.config_id.to_numpy()[n:n + 1], starts[n:n + 1])
            _same_paths(one, ref)
            assert np.array_equal(one.path(0)[0], full.path(n)[0])


def test_a_partial_cost_to_go_resumed_is_the_whole_one_where_settled():
    """PartialCostToGo settled for one start, then resumed for others (nearer and farther), holds
    cost_to_go's values to the bit on every settled state, and beyond its limit otherwise."""
    w = World(width_px=80, height_px=40, cell=20, margin=1)
    g = search.goal_graph(w, 2, 1, LAM)
    full = search.cost_to_go(g)
    part = search.PartialCostToGo(g)
    rng = np.random.default_rng(0)
    for target in rng.choice(np.flatnonzero(np.isfinite(full)), 6, replace=False):
        limit = part.settle(int(target), 1e-7)
        assert part.settled[target] and limit == full[target] + 1e-7
        assert np.array_equal(part.v[part.settled], full[part.settled])
        assert (full[~part.settled] > limit).all()
    assert np.isinf(part.settle(-1, 0.0)) and part.settled[np.isfinite(full)].all()
    assert np.array_equal(part.v, full)


def test_the_world_cache_keeps_the_latest_and_the_rest_within_its_budget():
    c = WorldCache(100)
    made = []
    for k in range(12):
        c.get(k, 40, lambda k=k: made.append(k) or k)
    assert len(c) == 8 and made == list(range(12))  # 8 kept whatever their size (over budget)
    assert c.get(11, 40, lambda: "again") == 11 and c.get(3, 40, lambda: "again") == "again"
    small = WorldCache(1000)
    for k in range(20):
        small.get(k, 40, lambda k=k: k)
    assert len(small) == 20  # within budget: more than 8
