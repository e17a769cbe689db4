"""Tests of the Gymnasium environment rplan/BoxPush-v0 and its agents (rplan.physics)."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env

from rplan import plan as PL
from rplan.lattice import configurations, search, transitions
from rplan.lattice.cspace import features
from rplan.lattice.world import FORWARD, STOP, TURN_LEFT, TURN_RIGHT, World
from rplan.physics import ENV_ID
from rplan.physics.agents import PlanAgent, PolicyAgent, RandomAgent, run_episode
from rplan.physics.bodies import FAILURE_REASONS, EpisodeConfig
from rplan.physics.decisions import Decision
from rplan.physics.env import BoxPushEnv
from rplan.physics.openloop import OpenLoopPolicy
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import episode_seed
from rplan.physics.suites import draw_config, make_env, unseen_suite
from rplan.physics.wrappers import RecordEpisode
from rplan.plan.filter_policy import FilterPolicy

STRAIGHT = EpisodeConfig(robot_x=0.0, robot_y=40.0, heading_deg=0.0, box_x=20.0, box_y=40.0, goal_x=100.0, goal_y=40.0)


@pytest.fixture(scope="module")
def small_plan():
    w = World(40, 40, 20, 1)
    cfg = configurations.enumerate_all(w)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg)], ignore_index=True)
    return PL.make_plan(df, w)


class Alternate:
    """Turn left, then right, then left...: every second turn would undo the last."""

    def __init__(self) -> None:
        self.n = 0

    def step(self, state):
        self.n += 1
        return (TURN_LEFT if self.n % 2 else TURN_RIGHT), {"sbm": 0, "dbm": self.n, "distance": 0.0}


def _rollout(env, agent, seed=None, options=None):
    obs, info = env.reset(seed=seed, options=options)
    agent.reset()
    infos = [info]
    done = info["success"] or bool(info["failure"])
    while not done:
        obs, reward, terminated, truncated, info = env.step(agent.act(obs))
        assert env.observation_space.contains(obs)
        assert reward == (1.0 if info["success"] else 0.0)
        infos.append(info)
        done = terminated or truncated
    return infos


# --------------------------------------------------------------------------
# The Gymnasium contract
# --------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [{}, {"world_poses": True, "render_mode": "rgb_array", "suite": "robustness"},
                                    {"suite": "lattice", "params": PhysicsParams(execution="tick")},
                                    {"suite": "outside_map", "config": None}])
def test_check_env_passes(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        check_env(env.unwrapped)


def test_make_by_module_prefix_and_reset_draws_from_the_suite():
    env = gym.make("rplan:" + ENV_ID)
    a, _ = env.reset(seed=4)
    b, _ = env.reset(seed=4)
    c, _ = env.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    cfg = env.unwrapped.episode.config
    assert cfg == draw_config("unseen", np.random.default_rng(5), (0.0, 0.0, 120.0, 80.0), 20.0)  # the last reset
    assert 0 <= cfg.box_x <= 120 and 0 <= cfg.box_y <= 80


def test_world_poses_and_config_options():
    env = gym.make(ENV_ID, world_poses=True)
    row = {"robot_x": 0.0, "robot_y": 20.0, "heading_deg": 90.0, "box_x": 40.0, "box_y": 20.0,
           "goal_x": 80.0, "goal_y": 60.0}  # lattice points: the perceived state is the true one
    obs, info = env.reset(options={"config": row})
    np.testing.assert_allclose(obs["poses"], [0, 20, 90, 40, 20, 80, 60])
    np.testing.assert_allclose(obs["state"], features(np.array([0.0, 20.0]), 90.0, np.array([40.0, 20.0]),
                                                      np.array([80.0, 60.0])), atol=1e-9)
    off, _ = env.reset(options={"config": {**row, "robot_x": 7.0}})  # snapped back to the lattice point
    np.testing.assert_allclose(off["state"], obs["state"], atol=1e-9)
    assert off["poses"][0] == 7.0
    assert info["decisions"] == 0 and info["provenance"] is None and not info["success"]


def test_errors():
    env = BoxPushEnv(config=STRAIGHT)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(FORWARD)
    env.reset()
    with pytest.raises(ValueError, match="behaviour"):
        env.step(7)
    with pytest.raises(ValueError, match="suite"):
        make_env(suite="nowhere")
    with pytest.raises(ValueError, match="arena"):
        BoxPushEnv(config=EpisodeConfig(0, 0, 0, 30, 0, 60, 0, arena=(-1e6, -10, 100, 10)))
    done = BoxPushEnv(config=EpisodeConfig(0.0, 0.0, 0.0, 40.0, 0.0, 42.0, 0.0))  # box already on the goal
    _, info = done.reset()
    assert info["success"] and done.episode_stats()["ticks"] == 0
    with pytest.raises(RuntimeError, match="ended"):
        done.step(FORWARD)


# --------------------------------------------------------------------------
# Semantics of one step, info
# --------------------------------------------------------------------------


def test_a_lattice_step_runs_one_behaviour_to_completion():
    env = BoxPushEnv(config=STRAIGHT)
    env.reset()
    obs, _, terminated, truncated, info = env.step(TURN_LEFT)
    # a 45 deg turn at 90 deg/s: 10 ticks at 20 Hz, plus braking and the wait for the next tick
    assert 10 <= info["ticks"] <= 12 and info["decisions"] == 1
    assert math.degrees(env.episode.world.robot.angle) == pytest.approx(45.0, abs=1e-6)
    assert obs[1] == pytest.approx(-45.0, abs=1e-9)  # the box now 45 deg to the right
    assert not (terminated or truncated) and info["provenance"] == "plan" and info["dbm"] is None
    tick = BoxPushEnv(config=STRAIGHT, params=PhysicsParams(execution="tick"))
    tick.reset()
    _, _, _, _, info = tick.step(TURN_LEFT)
    assert info["ticks"] == 1  # tick execution: one control tick per step


def test_stop_is_accepted_and_ends_the_episode():
    env = BoxPushEnv(config=STRAIGHT, params=PhysicsParams(stop_s=0.5))
    infos = _rollout(env, PolicyAgent(OpenLoopPolicy([], PhysicsParams())))
    assert infos[-1]["failure"] == "stopped" and infos[-1]["ticks"] == 10
    assert all(i["behaviour"] == STOP for i in infos[1:])


def test_reversal_guard_provenance():
    env = BoxPushEnv(config=STRAIGHT)
    infos = _rollout(env, PolicyAgent(Alternate()))
    first, second = infos[1], infos[2]
    assert (first["requested"], first["behaviour"], first["provenance"]) == (TURN_LEFT, TURN_LEFT, "plan")
    assert (second["requested"], second["behaviour"], second["provenance"]) == (TURN_RIGHT, FORWARD, "reversal_guard")
    assert second["dbm"] == 2  # the agent's DBM, whatever the guard did
    off = BoxPushEnv(config=STRAIGHT, params=PhysicsParams(no_reversal="off"))
    assert _rollout(off, PolicyAgent(Alternate()))[2]["provenance"] == "plan"


def test_blocked_alternative_and_perception_clamp_provenance():
    # perceived on the lattice point x = 0 on the arena's edge, facing the wall (inner face at -8)
    cfg = EpisodeConfig(8.0, 20.0, 180.0, 40.0, 20.0, 60.0, 40.0, arena=(0.0, 0.0, 80.0, 60.0))
    env = BoxPushEnv(config=cfg)
    env.reset()
    alt = Decision(FORWARD, {"dbm": 1}, lambda exclude: (TURN_LEFT, {"sbm": 3, "dbm": 9, "distance": 0.5}))
    info = env.step(alt)[-1]
    assert info["blocked"] and info["behaviour"] == FORWARD and info["provenance"] == "plan"
    info = env.step(alt)[-1]
    assert (info["behaviour"], info["provenance"], info["dbm"], info["sbm"]) == (TURN_LEFT, "blocked_alternative", 9, 3)
    far = BoxPushEnv(config=EpisodeConfig(-200.0, 20.0, 0.0, 20.0, 20.0, 40.0, 20.0, arena=(-220, -20, 60, 60)))
    far.reset()
    info = far.step(TURN_LEFT)[-1]
    assert info["clamped"] == ("robot_box",) and info["provenance"] == "perception_clamp"


def test_render_draws_the_world():
    env = BoxPushEnv(config=STRAIGHT, render_mode="rgb_array")
    assert BoxPushEnv(config=STRAIGHT).render() is None
    env.reset()
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    scale, m = 3.0, 8.0 + 5.0  # pixels per px; wall margin + thickness
    xmin, ymax = STRAIGHT.arena[0] - m, STRAIGHT.arena[3] + m

    def pixel(img, x, y):
        return tuple(img[int((ymax - y) * scale), int((x - xmin) * scale)])

    robot, box, goal, floor = (pixel(img, 0.0, 36.0), pixel(img, 20.0, 40.0), pixel(img, 100.0, 40.0),
                               pixel(img, 60.0, 0.0))
    assert len({robot, box, goal, floor}) == 4
    env.step(FORWARD)  # a push: the box moves one cell on
    after = env.render()
    assert pixel(after, 20.0, 40.0) != box and pixel(after, 40.0, 40.0) == box


# --------------------------------------------------------------------------
# Agents, tracing and run_episode
# --------------------------------------------------------------------------


def test_plan_agent_in_the_env_equals_run_episode_tick_by_tick(small_plan):
    """A hand-written loop over gymnasium.make + RecordEpisode gives run_episode's result and trace."""
    rng = np.random.default_rng(1)
    rows = unseen_suite(rng, 4, map_bounds=(0.0, 0.0, 40.0, 40.0))
    params = PhysicsParams(noise_dist_px=1.0, noise_angle_deg=2.0, time_limit_s=20.0)
    for i, row in rows.iterrows():
        cfg = EpisodeConfig.from_mapping(row)
        ref = run_episode(cfg, FilterPolicy().fit(small_plan), params, np.random.default_rng(episode_seed(0, i)),
                          record_trace=True)
        env = RecordEpisode(gym.make(ENV_ID, params=params))
        env.unwrapped.np_random = np.random.default_rng(episode_seed(0, i))
        infos = _rollout(env, PlanAgent(small_plan), options={"config": row})
        stats = env.unwrapped.episode_stats()
        flat = {**{k: v for k, v in stats.items() if k != "motion"}, **stats["motion"]}  # to_record's motion columns
        assert flat == ref.to_record()
        pd.testing.assert_frame_equal(env.trace, ref.trace, check_exact=True)
        assert len(env.trace) == stats["ticks"] and env.trace["decision"].sum() == stats["decisions"]
        assert infos[-1]["failure"] == ref.failure and infos[-1]["success"] == ref.success
        fired = [i["dbm"] for i in infos[1:]]
        assert fired == ref.trace.loc[ref.trace["decision"], "dbm"].tolist()


def test_random_agent_episode_ends_with_a_reason():
    env = gym.make(ENV_ID, params=PhysicsParams(time_limit_s=10.0))
    infos = _rollout(env, RandomAgent(3), seed=3)
    last = infos[-1]
    assert last["failure"] in FAILURE_REASONS and (last["success"] or last["failure"])
    assert set(i["behaviour"] for i in infos[1:]) <= {FORWARD, TURN_LEFT, TURN_RIGHT}
    assert [i["behaviour"] for i in _rollout(env, RandomAgent(3), seed=3)[1:]] == [i["behaviour"] for i in infos[1:]]
