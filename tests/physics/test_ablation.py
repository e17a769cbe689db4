"""Tests of the ablation ladder, the fair open loop, the lattice oracle and decision provenance."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import rplan_cli

from rplan import plan as PL
from rplan.lattice import search
from rplan.lattice.world import World
from rplan.physics import ablation, rungs
from rplan.physics.agents import PlanAgent, run_agent_episode
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.decisions import PROVENANCES
from rplan.physics.env import BoxPushEnv
from rplan.physics.metrics import summarise
from rplan.physics.oracle import FairOpenLoopAgent, LatticeOracle
from rplan.physics.params import PhysicsParams
from rplan.plan.filter_policy import FilterPolicy
from rplan.physics.runs import PROVENANCE_COLUMNS, run_suite
from rplan.physics.suites import lattice_suite, outside_map_suite, unseen_suite

WORLD = World(40, 40, 20, 1)
BOUNDS = (0.0, 0.0, 40.0, 40.0)
AW = 20.0 / 45.0


@pytest.fixture(scope="module")
def oracle():
    return LatticeOracle(WORLD, AW)


@pytest.fixture(scope="module")
def starts():
    rng = np.random.default_rng(4)
    return pd.concat([lattice_suite(rng, 5, cell=20.0, map_bounds=BOUNDS), unseen_suite(rng, 5, map_bounds=BOUNDS),
                      outside_map_suite(rng, 1, 1, map_bounds=BOUNDS)], ignore_index=True)


def _first_view(config: EpisodeConfig, small_plan) -> np.ndarray:
    env = BoxPushEnv(config=config)
    env.reset()
    v = env.unwrapped.episode.view
    assert PlanAgent(small_plan).act(v.state) is not None  # the plan decides on this very view
    return np.array([v.vi, v.vj, v.k, v.bi, v.bj, v.ox, v.oy], dtype=float)


def test_fair_open_loop_perceives_the_plans_first_configuration(small_plan, oracle, starts):
    for _, row in starts[starts.suite.isin(["lattice", "unseen"])].iterrows():
        cfg = EpisodeConfig.from_mapping(row)
        agent = FairOpenLoopAgent(oracle)
        run_agent_episode(cfg, agent, PhysicsParams())
        np.testing.assert_array_equal(agent.first_view, _first_view(cfg, small_plan))
        assert agent.sequence is not None
        if row.suite != "lattice":
            continue
        # lattice starts: the perceived configuration is the world's own, and so is its optimal sequence
        gi, gj = int(round(cfg.goal_x / 20)), int(round(cfg.goal_y / 20))
        expect = [int(round((cfg.robot_x - cfg.goal_x) / 20)), int(round((cfg.robot_y - cfg.goal_y) / 20)),
                  int(round(cfg.heading_deg / 45)) % 8, int(round((cfg.box_x - cfg.goal_x) / 20)),
                  int(round((cfg.box_y - cfg.goal_y) / 20)), cfg.goal_x, cfg.goal_y]
        np.testing.assert_allclose(agent.first_view, expect, atol=1e-9)
        one = pd.DataFrame({"config_id": [0], "robot_i": [gi + expect[0]], "robot_j": [gj + expect[1]],
                            "heading": [expect[2]], "box_i": [gi + expect[3]], "box_j": [gj + expect[4]],
                            "goal_i": [gi], "goal_j": [gj]})
        (paths,) = search.solve(WORLD, one, "exact", AW)
        assert agent.sequence == [int(a) for a in paths.path(0)[1]]


def test_oracle_has_no_counterpart_beyond_the_world(oracle):
    far = np.array([-9, 0, 0, 1, 0, 20.0, 20.0])  # robot nine cells from the goal: wider than the world
    assert oracle.place(far) is None and oracle.action(far) is None and oracle.sequence(far) is None
    cfg = EpisodeConfig(-150.0, 20.0, 0.0, 20.0, 20.0, 40.0, 20.0, arena=(-170, -20, 60, 60))
    agent = FairOpenLoopAgent(oracle)
    res = run_agent_episode(cfg, agent, PhysicsParams(range_robot_box_px=1e4))
    assert res.failure == "stopped" and res.prov_no_counterpart == res.decisions > 0


def _rung_metrics(r, small_plan, configs, seed):
    agent, params = ablation.Variant.of_rung(r, "", WORLD, AW).make(
        PhysicsParams(noise_dist_px=0.5, noise_angle_deg=1.0, time_limit_s=20.0), plan=small_plan)
    return run_suite(configs, agent, params, seed=seed)[0]


@pytest.mark.parametrize("name", rungs.RUNG_NAMES)
def test_each_rung_is_deterministic_and_its_provenance_adds_up(name, small_plan, starts):
    r = rungs.rung(name)
    m = _rung_metrics(r, small_plan, starts, seed=3)
    pd.testing.assert_frame_equal(m, _rung_metrics(r, small_plan, starts, seed=3), check_exact=True)
    assert not m.equals(_rung_metrics(r, small_plan, starts, seed=4))  # the seed draws the noise
    assert (m[list(PROVENANCE_COLUMNS)].sum(axis=1) == m.decisions).all() and (m.decisions > 0).all()
    s = summarise(m)["unseen"]
    assert sum(s["provenance_counts"].values()) == s["decisions"] == m.decisions[m.suite == "unseen"].sum()
    assert sum(s["provenance_shares"].values()) == pytest.approx(1.0)
    if name in ("paper_execution", "reactive", "raw_completion", "canonical_no_rules"):  # nothing may rewrite one
        assert set(s["provenance_counts"]) == set(PROVENANCES) and s["plan_decision_share"] == 1.0


def test_rung_parameters():
    base = PhysicsParams(v=30.0, range_robot_box_px=120.0)
    assert rungs.rung("paper_execution").params(base).executor.execution == "tick"
    raw = rungs.rung("raw_completion").params(base)
    rx = raw.executor
    assert (rx.perception, rx.execution, rx.no_reversal, rx.blocked_alternative) == ("raw", "lattice", "off", False)
    canon = rungs.rung("canonical_no_rules").params(base)
    assert canon.executor.perception == "lattice" and canon.executor.range_robot_box_px == float("inf")
    assert canon.body.v == 30.0
    assert rungs.rung("default").params(base) == base
    json.dumps([r.describe() for r in rungs.RUNGS])
    with pytest.raises(ValueError, match="unknown rung"):
        rungs.rung("ceiling")
    with pytest.raises(ValueError, match="default_build"):
        rungs.Rung("x", "plan", default_build="sometimes")
    assert {r.name: r.default_build for r in rungs.RUNGS if r.default_build} == {"reactive": "main",
                                                                                  "open_loop": "shared"}


def test_a_variant_makes_its_agent_and_parameters_from_its_plan(small_plan, tmp_path):
    PL.save_plan(small_plan, tmp_path / "p")
    base = PhysicsParams(v=30.0)
    for r in rungs.RUNGS:
        v = ablation.Variant.of_rung(r, str(tmp_path / "p"), WORLD, AW)
        agent, params = v.make(base)
        assert params == r.params(base, FilterPolicy().fit(small_plan).execution_)
        assert params.plan.cell_px == WORLD.cell and params.body.v == 30.0
        assert isinstance(agent, PlanAgent) == (r.agent == "plan")
    ctx = ablation.Variant("context", "plan", str(tmp_path / "p"), policy="context")
    a1, _ = ctx.make(base, online=True)
    a2, _ = ctx.make(base, online=True)
    assert a1.policy is not a2.policy and a1.online  # each chunk grows a copy of its own
    assert ctx.make(base)[0].policy is ctx.make(base)[0].policy  # a frozen policy is shared
    with pytest.raises(ValueError, match="search world"):
        ablation.Variant("o", "rung", "", "open_loop").make(base)


def test_default_rung_counts_every_rule(small_plan):
    """An outside start far from the box: decisions on clamped states are counted as such."""
    cfg = EpisodeConfig(-150.0, 20.0, 0.0, 20.0, 20.0, 40.0, 20.0, arena=(-170, -20, 60, 60))
    res = run_agent_episode(cfg, PlanAgent(small_plan), PhysicsParams(time_limit_s=20.0))
    counts = {p: getattr(res, f"prov_{p}") for p in PROVENANCES}
    assert counts["perception_clamp"] > 0 and sum(counts.values()) == res.decisions


def test_ablation_through_the_cli(tiny_data, tmp_path):
    out = tmp_path / "ladder"
    r = rplan_cli("validate", "--preset", "tiny", "--suite", "unseen", "--ablation", "--out", str(out), data=tiny_data)
    assert r.returncode == 0, r.stderr[-3000:]
    m = pd.read_parquet(out / "metrics.parquet")
    suites = pd.read_parquet(out / "suites.parquet")
    assert sorted(set(m.variant)) == sorted(rungs.RUNG_NAMES)  # the rows are sorted by variant before writing
    for name, grp in m.groupby("variant", sort=False):
        assert grp.config_index.tolist() == suites.config_index.tolist()  # the input's order
    assert (m[list(PROVENANCE_COLUMNS)].sum(axis=1) == m.decisions).all()
    summ = json.loads((out / "summary.json").read_text())
    assert summ["ablation"] and [x["name"] for x in summ["rungs"]] == list(rungs.RUNG_NAMES)
    d = summ["variants"]["default"]["suites"]["unseen"]
    assert {"plan_decision_share", "provenance_shares", "provenance_counts", "decisions"} <= set(d)
    assert summ["variants"]["open_loop"]["suites"]["unseen"]["n"] == len(suites)
    assert 0.0 <= d["success_ci95"][0] <= d["success_rate"] <= d["success_ci95"][1] <= 1.0


