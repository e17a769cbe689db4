"""Growth rule (c): the local search from a relative state, and the states it labels for the plan."""

import numpy as np
import pandas as pd
import pytest

from rplan.lattice import cspace, search, transitions
from rplan.lattice import local_search as ls
from rplan.lattice.world import BEHAVIOURS, World
from rplan.physics.targets import lattice_configuration
from rplan.plan.build import make_plan
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.growth import EpisodeDecisions, growth_rule
from rplan.plan.paper_sample import paper_sample_configs
from rplan.plan.search_label import (
    SearchLabelParams,
    assign_dbm,
    covering_radius,
    episode_labeller,
    label_by_search,
    nearest_neighbour_distances,
)

AW = 20.0 / 45.0
FAR = cspace.features_one(-110.0, -70.0, 30.0, 60.0, 40.0, 100.0, 60.0)  # robot far beyond the paper's map


@pytest.fixture(scope="module")
def paper_policy():
    world = World()
    configs = paper_sample_configs(world)
    tr = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(world, configs)],
                   ignore_index=True).sort_values(["config_id", "segment"], kind="stable").reset_index(drop=True)
    return FilterPolicy().fit(make_plan(tr, world))


def test_a_lattice_state_snaps_onto_itself():
    s = cspace.features_one(40.0, 20.0, 135.0, 100.0, 60.0, 20.0, 0.0)
    snapped = ls.snap_state(s, 20, AW)
    assert snapped.error == pytest.approx(0.0, abs=1e-6)
    world, row = ls.local_world(snapped, 20, 1)
    assert world.in_map(row.robot_i, row.robot_j).all() and world.in_map(row.goal_i, row.goal_j).all()
    f = world.state_features(world.encode(row.robot_i, row.robot_j, row.heading, row.box_i, row.box_j),
                             int(row.goal_i[0]), int(row.goal_j[0]))
    assert cspace.distance(f[0], s, AW) == pytest.approx(0.0, abs=1e-6)


def test_robot_box_and_goal_within_a_cell_have_no_lattice_configuration():
    assert ls.snap_state(cspace.features_one(0.0, 0.0, 0.0, 1.0, 0.0, 2.0, 0.0), 20, AW) is None


def test_the_local_search_reaches_the_goal_from_beyond_the_map():
    status, snapped, runs = ls.search_runs(FAR, 20, AW, 2, 400)
    assert status == search.SOLVED and snapped.error < 20.0
    assert list(runs.segments_to_go) == list(range(len(runs), 0, -1))
    assert runs.next_d_bg.iloc[-1] == 0.0 and runs.d_rb.iloc[0] > 150
    assert cspace.distance(runs[list(cspace.STATE_COLUMNS)].to_numpy()[0], FAR, AW) == pytest.approx(snapped.error)


def test_a_world_beyond_max_cells_is_not_searched():
    status, snapped, runs = ls.search_runs(FAR, 20, AW, 2, 50)
    assert status == ls.TOO_LARGE and runs.empty and snapped is not None


def test_covering_radius_is_a_quantile_of_nearest_neighbour_distances(paper_policy):
    nn = nearest_neighbour_distances(paper_policy.prototypes_, AW)
    d = cspace.pairwise_distance(paper_policy.prototypes_, paper_policy.prototypes_, AW)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_allclose(nn, d.min(axis=1))
    assert covering_radius(paper_policy) == pytest.approx(nn.max())
    assert covering_radius(paper_policy, SearchLabelParams(radius_quantile=0.5)) == pytest.approx(np.median(nn))


def test_a_state_inside_the_radius_is_not_searched(paper_policy):
    s = paper_policy.prototypes_[3] + np.array([1.0, 0.5, 1.0, 0.5, 1.0, 0.0])
    labels = label_by_search(paper_policy, s[None, :])
    assert len(labels) == 0 and not labels.info.searched.any()


def test_a_far_state_is_labelled_by_the_search(paper_policy):
    radius = covering_radius(paper_policy)
    labels = label_by_search(paper_policy, np.stack([FAR, FAR + 0.5]), radius=radius)
    assert labels.info.distance.iloc[0] > radius
    assert list(labels.info.searched) == [True, False]  # the second is near what the first added
    _, _, runs = ls.search_runs(FAR, 20, AW, 2, 400)
    known = cspace.pairwise_distance(runs[list(cspace.STATE_COLUMNS)].to_numpy(), paper_policy.prototypes_, AW)
    runs = runs[known.min(axis=1) > 1e-6]  # a decision state the plan already holds is not added again
    assert 0 < len(runs) < len(known)
    np.testing.assert_allclose(labels.states, runs[list(cspace.STATE_COLUMNS)].to_numpy())
    assert (labels.target_index == -1).all() and labels.info.added.sum() == len(labels)
    codes = [BEHAVIOURS.index(b) for b in runs.behaviour]
    np.testing.assert_array_equal(paper_policy.dbm_behaviour_[labels.dbm_index], codes)
    top = paper_policy.dbm_sbm_.max()
    for g, n in zip(labels.dbm_index, runs.segments_to_go):
        level = min(int(n), int(top))
        if ((paper_policy.dbm_sbm_ == level) & (paper_policy.dbm_behaviour_ == paper_policy.dbm_behaviour_[g])).any():
            assert paper_policy.dbm_sbm_[g] == level
    for x in labels.states:  # each new state is its own target: a lattice configuration
        assert lattice_configuration(x, 20.0) is not None
    assert not label_by_search(paper_policy, FAR[None, :], radius=1e9).info.searched.any()


def test_assign_dbm_prefers_the_level_then_the_nearest(paper_policy):
    p = paper_policy
    g = assign_dbm(p, p.prototypes_[0], int(p.dbm_behaviour_[p.prototype_dbm_[0]]), int(p.dbm_sbm_[p.prototype_dbm_[0]]))
    assert g == p.prototype_dbm_[0]
    assert p.dbm_sbm_[assign_dbm(p, p.prototypes_[0], 0, 99)] == p.dbm_sbm_.max() or not (
        (p.dbm_sbm_ == p.dbm_sbm_.max()) & (p.dbm_behaviour_ == 0)).any()


@pytest.mark.parametrize("kw", [{"radius_quantile": 1.5}, {"cell": 0}, {"solver": "bfs"}, {"margin_cells": -1}])
def test_bad_parameters_fail_in_one_line(kw):
    with pytest.raises(ValueError, match="SearchLabelParams"):
        SearchLabelParams(**kw)


def test_rule_c_is_registered_and_labels_an_episode(paper_policy):
    ep = EpisodeDecisions(3, False, np.array([0, 40]), np.stack([paper_policy.prototypes_[0], FAR]),
                          np.array([0, 0]), np.array([0, 0]), np.array([0.0, 150.0]))
    assert growth_rule("search_labelled").labelling() is episode_labeller
    out = episode_labeller(paper_policy, ep, np.random.default_rng(0))
    labels = label_by_search(paper_policy, ep.states)
    np.testing.assert_array_equal(out.states, labels.states)
    assert (out.ticks == 40).all() and (out.target_index == -1).all() and out.episode == 3
    assert episode_labeller(paper_policy, ep.take(np.array([0])), np.random.default_rng(0)) is None


def full_search_runs(state, cell, aw, margin, max_cells, solver="exact", tie_tolerance=1e-7):
    """search_runs as it was before its searches were cached and stopped past the start: the whole
    goal's solve (rplan.lattice.search.solve_goal) of the snapped configuration, every time."""
    snapped = ls.snap_state(state, cell, aw)
    if snapped is None:
        return ls.NO_LATTICE, None, pd.DataFrame()
    if ls.world_cells(snapped, margin) > max_cells:
        return ls.TOO_LARGE, snapped, pd.DataFrame()
    world, row = ls.local_world(snapped, cell, margin)
    paths, _ = search.solve_goal(world, int(row.goal_i[0]), int(row.goal_j[0]), row, solver, aw, tie_tolerance)
    status = str(paths.status[0])
    if status != search.SOLVED:
        return status, snapped, pd.DataFrame()
    return status, snapped, transitions.transitions_table(paths).to_pandas()


@pytest.mark.parametrize("solver", ["exact", "astar"])
def test_the_searches_are_the_full_solves_met_again_or_not(solver):
    """Every search equals the full solve of its goal, frame for frame (dtypes included), and a state
    searched again (cached by its configuration) gives an equal frame of its own."""
    rng = np.random.default_rng(7)
    states = [FAR] + [cspace.features_one(*rng.uniform([-120, -120, 0], [120, 120, 360]),
                                          *rng.uniform(-100, 160, 4)) for _ in range(12)]
    for s in states + states[:3]:
        got = ls.search_runs(s, 20, AW, 2, 400, solver)
        want = full_search_runs(s, 20, AW, 2, 400, solver)
        assert got[0] == want[0] and got[1] == want[1]
        pd.testing.assert_frame_equal(got[2], want[2], check_exact=True)
    a, b = ls.search_runs(FAR, 20, AW, 2, 400, solver)[2], ls.search_runs(FAR, 20, AW, 2, 400, solver)[2]
    assert a is not b


def test_nearest_neighbour_distances_are_numpys_to_the_bit(paper_policy):
    """The compiled nearest-other distances (the covering radius's) equal numpy's pairwise ones bit for
    bit, angles at the wrap included; a lone state has none."""
    rng = np.random.default_rng(3)
    s = np.concatenate([paper_policy.prototypes_, rng.uniform(-200, 200, (300, 6)),
                        np.tile([40.0, 180.0, 60.0, -180.0, 20.0, 179.9999], (3, 1))])
    d = cspace.pairwise_distance(s, s, AW)
    np.fill_diagonal(d, np.inf)
    assert nearest_neighbour_distances(s, AW).tobytes() == d.min(axis=1).tobytes()
    assert np.isinf(nearest_neighbour_distances(s[:1], AW)).all()
