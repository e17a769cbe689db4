"""The reactive rung: targets laid from the winning filter state, and the plan in charge in physics."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from rplan import plan as PL
from rplan.lattice import configurations, cspace, search, transitions
from rplan.lattice.cspace import distance
from rplan.lattice.world import TURN_LEFT, TURN_RIGHT, World
from rplan.physics import ablation, rungs
from rplan.physics.agents import PlanAgent
from rplan.physics.env import BoxPushEnv
from rplan.physics.params import ExecutionParams, PhysicsParams
from rplan.physics.runs import run_suite
from rplan.physics.suites import unseen_suite
from rplan.physics.targets import forward_start, lattice_configuration, target_view, turn_index
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.model import PlanExecution
from rplan.plan.plan_params import PolicyParams

WORLD = World(40, 40, 20, 1)
CELL = 20.0


@pytest.fixture(scope="module")
def small_plan():
    cfg = configurations.enumerate_all(WORLD)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(WORLD, cfg)], ignore_index=True)
    return PL.make_plan(df, WORLD)


def _features(ri, rj, k, bi, bj, cell=CELL):
    return cspace.features_one(ri * cell, rj * cell, 45.0 * k, bi * cell, bj * cell, 0.0, 0.0)


def test_lattice_configuration_rebuilds_every_paper_state(paper_world):
    """Any lattice state's configuration (up to the lattice's symmetries) gives back the same state."""
    cfg = configurations.enumerate_all(paper_world).sample(3000, random_state=1)
    gi, gj = cfg.goal_i.to_numpy(), cfg.goal_j.to_numpy()
    for ri, rj, k, bi, bj in zip(cfg.robot_i - gi, cfg.robot_j - gj, cfg.heading, cfg.box_i - gi, cfg.box_j - gj):
        s = _features(ri, rj, k, bi, bj)
        conf = lattice_configuration(s, CELL)
        assert conf is not None and conf[2] in (0, 1)
        assert distance(np.asarray(_features(*conf))[None, :], np.asarray(s)[None, :], 1.0)[0] < 1e-7
    assert lattice_configuration(np.array([23.0, 10.0, 40.0, 3.0, 20.0, -7.0]), CELL) is None  # off the lattice


@pytest.mark.parametrize("box_weight", [0.0, 0.5, 1.0])
def test_target_view_lays_the_prototype_on_the_perceived_scene(box_weight):
    rng = np.random.default_rng(0)
    proto = _features(-2, 1, 3, 1, 1)
    for _ in range(20):  # the same relative scene anywhere, at any heading: the frame fits it exactly
        rx, ry, theta = *rng.uniform(-50, 50, 2), rng.uniform(-math.pi, math.pi)
        view = target_view(proto, proto, rx, ry, theta, CELL, box_weight)
        ab, ag = theta + math.radians(proto[1]), theta + math.radians(proto[3])
        box = (rx + proto[0] * math.cos(ab), ry + proto[0] * math.sin(ab))
        goal = (rx + proto[2] * math.cos(ag), ry + proto[2] * math.sin(ag))
        np.testing.assert_allclose(view.point(view.bi, view.bj), box, atol=1e-9)
        np.testing.assert_allclose(view.point(0, 0), goal, atol=1e-9)
        np.testing.assert_allclose(view.point(view.ri, view.rj), (rx, ry), atol=1e-9)
        assert math.remainder(view.heading(view.k) - theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert view.c == CELL and view.clamped == ()


def test_target_view_shares_a_distance_mismatch_by_box_weight():
    proto = _features(-2, 0, 0, 1, 0)            # box one cell from the goal
    seen = np.array([40.0, 0.0, 65.0, 0.0, 25.0, 0.0])  # the box 25 px from the goal
    for w, box_err, goal_err in ((0.0, 5.0, 0.0), (1.0, 0.0, 5.0), (0.5, 2.5, 2.5)):
        v = target_view(proto, seen, 0.0, 0.0, 0.0, CELL, w)
        assert math.dist(v.point(v.bi, v.bj), (40.0, 0.0)) == pytest.approx(box_err)
        assert math.dist(v.point(0, 0), (65.0, 0.0)) == pytest.approx(goal_err)


def test_a_forward_always_moves():
    v = target_view(_features(-3, 0, 0, 1, 0), _features(-3, 0, 0, 1, 0), 0.0, 0.0, 0.0, CELL, 0.5)
    assert forward_start(v, 0.0, 0.0, 10.0) == (-3, 0)         # the robot on the prototype's point: one step
    assert forward_start(v, 19.0, 0.0, 10.0) == (-2, 0)        # already at that step's end: the one after
    assert forward_start(v, 19.0, 0.0, 0.0) == (-3, 0)         # min_forward 0: the prototype's step
    assert forward_start(v, 33.0, 0.0, 10.0) == (-1, 0)        # beyond it: never back, twice at most
    assert forward_start(v, 60.0, 0.0, 10.0) == (-1, 0)
    near = target_view(_features(-2, 0, 0, -1, 0), _features(-2, 0, 0, -1, 0), 0.0, 0.0, 0.0, CELL, 0.5)
    assert forward_start(near, 19.0, 0.0, 10.0) == (-2, 0)     # the next step reaches the box: a push


@pytest.mark.parametrize("min_turn", [0.0, 10.0, 30.0])
def test_a_turn_always_turns_its_way_to_a_heading_of_the_frame(min_turn):
    v = target_view(_features(-2, 1, 0, 1, 1), _features(-2, 1, 0, 1, 1), 0.0, 0.0, 0.0, CELL, 0.5)
    for theta in np.radians(np.linspace(-200, 200, 81)):
        for b, sign in ((TURN_LEFT, 1), (TURN_RIGHT, -1)):
            k = turn_index(v, theta, sign, min_turn)
            turn = math.degrees(sign * (v.heading(k + sign) - theta))
            assert min_turn - 1e-9 <= turn < min_turn + 45.0 + 1e-9
            assert math.remainder(v.heading(k + sign) - v.phi, math.pi / 4) == pytest.approx(0.0, abs=1e-9)


def test_selection_target_is_the_nearest_filter_state(small_plan):
    pol = FilterPolicy(PolicyParams()).fit(small_plan)
    rng = np.random.default_rng(2)
    for s in unseen_suite(rng, 40, map_bounds=(0, 0, 40, 40)).itertuples():
        state = cspace.features_one(s.robot_x, s.robot_y, s.heading_deg, s.box_x, s.box_y, s.goal_x, s.goal_y)
        sel = pol.select(state)
        d = distance(np.asarray(state)[None, :], pol.prototypes_, pol.angle_weight_)
        assert distance(np.asarray(state)[None, :], np.asarray(sel.target)[None, :], pol.angle_weight_)[0] == \
            pytest.approx(d.min(), abs=1e-9)
        assert pol.step(state)[1]["target"] == sel.target


def test_the_plan_carries_its_execution_parameters(small_plan):
    assert small_plan.params["execution"] == {"box_weight": 0.5, "min_turn_deg": 10.0, "min_forward_px": 10.0}
    r = rungs.rung("reactive")
    p = r.params(PhysicsParams(v=30.0), small_plan.params["execution"])
    e = p.executor
    assert (e.perception, e.target_frame, e.no_reversal, e.blocked_alternative, p.body.v) == \
        ("raw", "prototype", "off", False, 30.0)
    e = r.params(PhysicsParams(), {"box_weight": 0.0, "min_turn_deg": 20.0, "min_forward_px": 5.0}).executor
    assert (e.target_box_weight, e.target_min_turn_deg, e.target_min_forward_px) == (0.0, 20.0, 5.0)
    assert rungs.rung("raw_completion").params(PhysicsParams(), {"box_weight": 0.0}).executor.target_box_weight == 0.5
    with pytest.raises(ValueError, match="unknown"):
        rungs.plan_overrides({"commitment": 3.0})
    with pytest.raises(ValueError, match="box_weight"):
        PlanExecution(box_weight=2.0)
    with pytest.raises(ValueError, match="perception 'raw'"):
        ExecutionParams(target_frame="prototype")


def test_a_different_target_parameter_is_a_different_plan(small_plan, tmp_path):
    PL.save_plan(small_plan, tmp_path / "a")
    again = PL.load_plan(tmp_path / "a")
    assert again.params["execution"] == small_plan.params["execution"] and again.plan_id == small_plan.plan_id
    other = PL.Plan(small_plan.dbms, small_plan.prototypes, {**small_plan.params, "execution": {
        **small_plan.params["execution"], "box_weight": 0.0}}, small_plan.provenance, small_plan.table1,
        small_plan.summary, {})
    assert other.plan_id != small_plan.plan_id


def _episode_decisions(config, plan, params):
    env = BoxPushEnv(config=config, params=params)
    agent = PlanAgent(plan)
    agent.reset()
    obs, info = env.reset()
    views, done = [], info["success"] or bool(info["failure"])
    while not done:
        obs, _, term, trunc, info = env.step(agent.act(obs))
        views.append(env.unwrapped.episode.view)
        done = term or trunc
    return env.unwrapped.episode, views


def test_reactive_runs_every_behaviour_to_its_target_and_beats_the_robot_frame(small_plan):
    """The plan decides everything itself; laying its targets on the scene is what makes it work."""
    starts = unseen_suite(np.random.default_rng(1000), 40, map_bounds=(0, 0, 40, 40))
    r = rungs.rung("reactive")
    params = r.params(PhysicsParams(time_limit_s=30.0), small_plan.params["execution"])
    ep, views = _episode_decisions(starts.iloc[0], small_plan, params)
    assert ep.untargeted == 0 and ep.provenance_counts["plan"] == ep.decisions > 0
    assert all(v.c == CELL and v.clamped == () for v in views)
    react = run_suite(starts, ablation.make_agent(r, small_plan), params, seed=1000)[0]
    raw = rungs.rung("raw_completion")
    base = run_suite(starts, ablation.make_agent(raw, small_plan), raw.params(PhysicsParams(time_limit_s=30.0)),
                     seed=1000)[0]
    assert (react.prov_plan == react.decisions).all()
    assert react.success.mean() >= 0.8 and react.success.sum() > base.success.sum() + 5


def test_a_state_learnt_online_keeps_the_target_it_was_matched_to(small_plan):
    pol = FilterPolicy(PolicyParams(online=True, rebuild_every=4)).fit(small_plan)
    n0 = len(pol.prototypes_)
    rng = np.random.default_rng(3)
    states = [cspace.features_one(*rng.uniform(0, 40, 2), rng.uniform(-180, 180), *rng.uniform(0, 40, 4))
              for _ in range(12)]
    first = []
    for s in states:                                          # each joins the filter that won it
        info = pol.step(s)[1]
        first.append(info["target"])
        pol.partial_fit(s[None, :], [info["dbm_index"]], [info["prototype"]])
    assert pol.n_added_ > 4 and pol.n_indexed_ > n0            # some merged into the index already
    assert (pol.target_index_ < n0).all()                       # every target is one of the plan's states
    again = [pol.step(s)[1]["target"] for s in states]        # now each state's own copy wins (distance 0)
    assert again == first
