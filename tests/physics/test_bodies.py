"""Tests of the pymunk validation world (rplan.physics.bodies)."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pandas as pd
import pytest

from rplan.lattice.cspace import STATE_COLUMNS, features, wrap_deg
from rplan.lattice.world import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from rplan.physics.agents import run_episode
from rplan.physics.bodies import DEFAULT_ARENA, FAILURE_REASONS, TRACE_COLUMNS, EpisodeConfig, build_world
from rplan.physics.decisions import guard_reversal
from rplan.physics.openloop import OpenLoopPolicy
from rplan.physics.params import BodyParams, ExecutionParams, LimitParams, PhysicsParams
from rplan.physics.perception import LandmarkFilter, LatticePerception, noisy_state

# --------------------------------------------------------------------------
# Test fixtures: policies
# --------------------------------------------------------------------------


class GoalLinePusher:
    """A hand-written reactive controller on the 6-D state only (test fixture).

    In the robot frame it reconstructs box and goal from ``(d_rb, a_rb)`` and
    ``(d_rg, a_rg)``. Push direction ``u`` = box -> goal. If the robot is
    behind the box on the goal line (a lane of +-5 px, +-10 px when touching),
    it steers at the goal and pushes. If it is behind but off the lane it
    drives to a staging point ``standoff`` px behind the box; if it is beside
    or in front, to a side point ``side`` px off the goal line on its own side
    (so it walks around the box instead of through it). Steering is
    bang-bang: turn when the target bearing exceeds the tolerance, else go.
    """

    def __init__(self, standoff: float = 30.0, side: float = 32.0, tol_deg: float = 12.0,
                 lane: float = 5.0, contact_lane: float = 10.0, push_tol_deg: float = 6.0) -> None:
        self.standoff = standoff
        self.side = side
        self.tol = tol_deg
        self.lane = lane
        self.contact_lane = contact_lane
        self.push_tol = push_tol_deg

    def _one(self, s: np.ndarray) -> int:
        d_rb, a_rb, d_rg, a_rg, d_bg, _ = (float(x) for x in s)
        if d_bg < 1e-9:
            return FORWARD
        ar, ag = math.radians(a_rb), math.radians(a_rg)
        bx, by = d_rb * math.cos(ar), d_rb * math.sin(ar)
        gx, gy = d_rg * math.cos(ag), d_rg * math.sin(ag)
        ux, uy = (gx - bx) / d_bg, (gy - by) / d_bg
        along = -(bx * ux + by * uy)  # robot's position along u, box at 0
        lat = -(ux * by - uy * bx)  # signed offset from the goal line
        tol = self.tol
        if along < -8 and (abs(lat) < self.lane or (d_rb < 20 and abs(lat) < self.contact_lane)):
            tx, ty, tol = gx, gy, self.push_tol
        elif along < -8:
            tx, ty = bx - ux * self.standoff, by - uy * self.standoff
        else:
            sgn = 1.0 if lat >= 0 else -1.0
            nx, ny = -uy * sgn, ux * sgn
            tx, ty = bx + nx * self.side - ux * 12, by + ny * self.side - uy * 12
        bearing = math.degrees(math.atan2(ty, tx))
        if bearing > tol:
            return TURN_LEFT
        if bearing < -tol:
            return TURN_RIGHT
        return FORWARD

    def predict(self, states: np.ndarray) -> np.ndarray:
        states = np.atleast_2d(np.asarray(states, dtype=float))
        return np.array([self._one(s) for s in states], dtype=np.int64)


class Constant:
    def __init__(self, b: int) -> None:
        self.b = b

    def predict(self, states: np.ndarray) -> np.ndarray:
        return np.full(len(states), self.b, dtype=np.int64)


class SelectPolicy(GoalLinePusher):
    """Exposes ``select`` like the BM-tree policy: info recorded in the trace."""

    def select(self, state: np.ndarray) -> dict:
        b = self._one(state)
        return {"behaviour": b, "sbm": 7, "dbm": 10 + b, "distance": float(state[0])}


class StepPolicy:
    """Stateful: counts resets and steps."""

    def __init__(self) -> None:
        self.resets = 0
        self.steps = 0

    def reset(self) -> None:
        self.resets += 1
        self.steps = 0

    def step(self, state: np.ndarray):
        self.steps += 1
        return (TURN_LEFT if self.steps % 2 else FORWARD), {"sbm": "s", "dbm": "d"}

    def predict(self, states):  # pragma: no cover - must not be used when step exists
        raise AssertionError("predict used although step exists")


class BadPolicy:
    def predict(self, states):
        return np.array([7])


FAST = PhysicsParams(time_limit_s=20.0)
#: The original tick semantics and speeds: the behaviour held for one 0.1 s tick,
#: 20 px/s and 45 deg/s (the physics tests below were calibrated on it).
TICK = PhysicsParams(execution="tick", v=20.0, omega_deg=45.0, control_hz=10.0)
STRAIGHT = EpisodeConfig(robot_x=0.0, robot_y=40.0, heading_deg=0.0, box_x=20.0, box_y=40.0, goal_x=100.0, goal_y=40.0)


# --------------------------------------------------------------------------
# Parameters and world
# --------------------------------------------------------------------------


def test_params_defaults_and_validation():
    p = PhysicsParams()
    assert p.body.dt == pytest.approx(1 / 60) and p.body.control_hz == 20 and p.body.steps_per_tick == 3
    assert p.body.robot_radius == 7 and p.body.box_side == 16 and p.limits.time_limit_s == 60 and p.limits.tau == 5
    # one lattice step and one 45 deg turn take comparable time
    assert 20.0 / p.body.v == pytest.approx(45.0 / p.body.omega_deg)
    assert p.body.robot_max_force > p.body.box_friction_force  # the robot can push the box
    assert p.limits.noise_dist_px == 0 and p.limits.noise_angle_deg == 0
    assert p.executor.execution == "lattice" and p.executor.perception == "lattice" and p.executor.lattice_cell_px == 20
    assert p.body.wall_margin_px == p.body.box_side / 2
    with pytest.raises(ValueError):
        PhysicsParams(control_hz=7.0)  # 60/7 steps per tick
    with pytest.raises(ValueError):
        PhysicsParams(v=0.0)
    for bad in ({"execution": "step"}, {"perception": "exact"}, {"push_backoff": "sometimes"},
                {"no_reversal": "yes"}, {"cell_min_frac": 1.2}, {"range_box_goal_px": 0.0},
                {"phase_timeout_factor": 0.0}, {"wall_margin_px": -1.0}):
        with pytest.raises(ValueError):
            PhysicsParams(**bad)
    assert PhysicsParams(range_robot_box_px=math.inf).executor.range_robot_box_px == math.inf
    with pytest.raises(dataclass_frozen_error()):
        p.body = BodyParams(v=3.0)  # type: ignore[misc]
    with pytest.raises(dataclass_frozen_error()):
        p.body.v = 3.0  # type: ignore[misc]


def dataclass_frozen_error():
    return dataclasses.FrozenInstanceError


def test_execution_modes_have_one_meaning():
    modes = [(e.decides_per_behaviour, e.perceives_lattice, e.filters_landmarks) for e in (
        ExecutionParams(), ExecutionParams(perception="raw"), ExecutionParams(landmark_filter=False),
        ExecutionParams(execution="tick"))]
    assert modes == [(True, True, True), (True, False, True), (True, True, False), (False, False, False)]


def test_params_split_into_groups_with_flat_construction():
    p = PhysicsParams(v=30.0, execution="tick", time_limit_s=9.0)
    assert p.body == BodyParams(v=30.0) and p.executor == ExecutionParams(execution="tick")
    assert p.limits == LimitParams(time_limit_s=9.0)
    assert (p.body.v, p.executor.execution, p.limits.time_limit_s) == (30.0, "tick", 9.0)
    # fields read through their group only: no flat aliases
    assert not any(hasattr(p, k) for k in p.to_dict())
    assert not hasattr(p, "steps_per_tick") and not hasattr(p, "contact_distance")
    # every flat key round-trips, in the historical order
    assert PhysicsParams(**p.to_dict()) == p
    assert list(PhysicsParams().to_dict())[:3] == ["dt", "control_hz", "robot_radius"]
    assert set(PhysicsParams().to_dict()) == {f.name for g in (BodyParams, ExecutionParams, LimitParams)
                                             for f in dataclasses.fields(g)}
    # groups plus flat overrides of them; dataclasses.replace works the same way
    q = PhysicsParams(body=BodyParams(v=30.0), omega_deg=45.0)
    assert (q.body.v, q.body.omega_deg) == (30.0, 45.0)
    assert dataclasses.replace(p, omega_deg=45.0).body == BodyParams(v=30.0, omega_deg=45.0)
    assert pickle.loads(pickle.dumps(p)) == p and hash(p) == hash(PhysicsParams(**p.to_dict()))
    with pytest.raises(TypeError, match="unexpected keyword argument 'bogus'"):
        PhysicsParams(bogus=1.0)
    with pytest.raises(TypeError, match="BodyParams"):
        PhysicsParams(body=LimitParams())
    with pytest.raises(ValueError, match="LimitParams.stop_s"):
        PhysicsParams(stop_s=0.0)
    with pytest.raises(dataclass_frozen_error()):
        p.body = BodyParams()  # type: ignore[misc]


def test_world_construction():
    w = build_world(STRAIGHT, PhysicsParams())
    assert w.space.threads == 1
    assert tuple(w.space.gravity) == (0.0, 0.0)
    assert w.robot.mass == pytest.approx(10.0) and w.box.mass == pytest.approx(2.0)
    assert w.control.body_type == w.control.KINEMATIC
    joints = w.space.constraints
    assert len(joints) == 4 and all(j.max_bias == 0 for j in joints)
    assert len(w.walls) == 4


def test_config_validation():
    with pytest.raises(ValueError, match="overlap"):
        run_episode(EpisodeConfig(0, 0, 0, 10, 0, 50, 50), Constant(0))
    with pytest.raises(ValueError, match="arena"):
        run_episode(EpisodeConfig(-100, 0, 0, 50, 0, 50, 50), Constant(0))
    with pytest.raises(ValueError, match="behaviour"):
        run_episode(STRAIGHT, BadPolicy())
    with pytest.raises(ValueError, match="rng"):
        run_episode(STRAIGHT, Constant(0), PhysicsParams(noise_dist_px=1.0))


# --------------------------------------------------------------------------
# Physics behaviour
# --------------------------------------------------------------------------


def test_straight_push_succeeds():
    r = run_episode(STRAIGHT, Constant(FORWARD), TICK, record_trace=True)
    assert r.success and r.failure == ""
    # box starts 80 px from the goal and must come within 5 px: ~75 px at 20 px/s
    # after closing the 5 px gap
    assert 3.5 < r.time_s < 4.5
    assert r.final_distance <= 5.0 and r.best_distance <= r.final_distance + 1e-9
    assert r.initial_distance == pytest.approx(80.0)
    assert r.switches == 0 and r.box_path_px == pytest.approx(80 - r.final_distance, abs=0.5)
    t = r.trace
    assert list(t.columns) == list(TRACE_COLUMNS)
    # straight, centred push: nothing moves sideways
    assert np.allclose(t["robot_y"], 40.0) and np.allclose(t["box_y"], 40.0)
    assert np.allclose(t["heading_deg"], 0.0)


def test_straight_push_lattice_execution():
    r = run_episode(STRAIGHT, Constant(FORWARD), PhysicsParams(), record_trace=True)
    assert r.success and r.switches == 0
    # 80 px in 20 px lattice pushes at 40 px/s, stopping on every lattice point
    assert 2.0 < r.time_s < 3.5
    t = r.trace
    assert np.allclose(t["robot_y"], 40.0) and np.allclose(t["box_y"], 40.0)
    assert np.allclose(t["heading_deg"], 0.0)
    d = t[t["decision"]]
    # the box rests on a lattice point at every decision: 20, 40, 60, 80 (then success at 95)
    np.testing.assert_allclose(d["box_x"].to_numpy(), [20.0, 40.0, 60.0, 80.0], atol=0.05)
    assert r.decisions == len(d) == 4


def test_corner_gives_failure_in_bounded_time():
    cfg = EpisodeConfig(40.0, 40.0, -135.0, 10.0, 10.0, 100.0, 60.0, arena=(0.0, 0.0, 120.0, 80.0))
    r = run_episode(cfg, Constant(FORWARD), PhysicsParams())
    assert not r.success
    assert r.failure == "no_progress"
    # contact after ~1 s, then no_progress_s = 15 s without progress
    assert r.time_s < 20.0
    assert r.failure in FAILURE_REASONS


def test_box_in_corner_with_reactive_policy_terminates():
    cfg = EpisodeConfig(60.0, 40.0, 0.0, 8.5, 8.5, 100.0, 60.0, arena=(0.0, 0.0, 120.0, 80.0))
    r = run_episode(cfg, GoalLinePusher(), PhysicsParams())
    assert r.failure in FAILURE_REASONS
    assert r.time_s <= 60.0 + 1e-9
    if not r.success:
        assert r.failure != ""


def test_lost_box():
    cfg = EpisodeConfig(60.0, 40.0, 0.0, 30.0, 40.0, 0.0, 0.0, arena=(-40.0, -40.0, 400.0, 120.0))
    r = run_episode(cfg, Constant(FORWARD), TICK)
    assert r.failure == "lost_box"
    # the robot drives away at 20 px/s and is lost 100 px beyond its start distance
    assert r.time_s == pytest.approx(5.0, abs=0.3)
    # lattice execution: 20 px steps at 40 px/s with a stop on every lattice point
    r = run_episode(cfg, Constant(FORWARD), PhysicsParams())
    assert r.failure == "lost_box" and 2.5 < r.time_s < 4.0


def test_timeout():
    r = run_episode(STRAIGHT, Constant(TURN_LEFT), PhysicsParams(time_limit_s=3.0))
    assert r.failure == "timeout" and r.time_s == pytest.approx(3.0) and r.ticks == 60
    r = run_episode(STRAIGHT, Constant(TURN_LEFT), TICK.__class__(**{**TICK.to_dict(), "time_limit_s": 3.0}))
    assert r.failure == "timeout" and r.ticks == 30


@pytest.mark.parametrize("code,sign", [(TURN_LEFT, 1.0), (TURN_RIGHT, -1.0)])
def test_turn_in_place(code, sign):
    p = PhysicsParams(**{**TICK.to_dict(), "time_limit_s": 2.0})
    cfg = EpisodeConfig(60.0, 40.0, 10.0, 20.0, 20.0, 100.0, 60.0)
    r = run_episode(cfg, Constant(code), p, record_trace=True)
    t = r.trace
    # heading after t seconds ~ heading0 + omega * t (one physics step of lag)
    expected = wrap_deg(10.0 + sign * p.body.omega_deg * t["t"].to_numpy())
    err = wrap_deg(t["heading_deg"].to_numpy() - expected)
    assert np.max(np.abs(err)) <= p.body.omega_deg * p.body.dt + 1e-6
    assert np.allclose(t["robot_x"], 60.0) and np.allclose(t["robot_y"], 40.0)
    assert r.robot_path_px == pytest.approx(0.0, abs=1e-9)


def test_kick_changes_box_velocity():
    p = PhysicsParams(time_limit_s=3.0)
    cfg = EpisodeConfig(0.0, 40.0, 90.0, 60.0, 40.0, 110.0, 70.0, kick_t_s=1.0, kick_impulse=(0.0, 200.0))
    r = run_episode(cfg, Constant(TURN_LEFT), p, record_trace=True)
    assert r.kicked
    t = r.trace.set_index("t")
    before = t.loc[t.index < 1.0]
    assert np.allclose(before[["box_vx", "box_vy"]], 0.0) and np.allclose(before["box_y"], 40.0)
    # at the tick right after the kick: up to impulse/mass = 100 px/s, slowed by friction
    after = t.loc[t.index > 1.0].iloc[0]
    assert 10.0 < after["box_vy"] <= 100.0 + 1e-9
    assert abs(after["box_vx"]) < 1e-6
    # the free box then slides and stops: v^2 / (2 a) with a = 981/2 px/s^2 ~ 10 px
    assert 5.0 < t["box_y"].iloc[-1] - 40.0 < 15.0
    assert t["box_vy"].iloc[-1] == pytest.approx(0.0, abs=1e-9)
    # an episode shorter than the kick time is not kicked
    r2 = run_episode(cfg, Constant(TURN_LEFT), PhysicsParams(time_limit_s=0.5))
    assert not r2.kicked


def test_mass_and_friction_scale_change_the_kick():
    p = PhysicsParams(time_limit_s=2.0)
    base = dict(robot_x=0.0, robot_y=40.0, heading_deg=90.0, box_x=60.0, box_y=40.0, goal_x=110.0,
                goal_y=70.0, kick_t_s=0.5, kick_impulse=(200.0, 0.0))
    slide = {}
    for key, kw in {"base": {}, "heavy": {"box_mass_scale": 2.0}, "slippery": {"friction_scale": 0.5}}.items():
        r = run_episode(EpisodeConfig(**base, **kw), Constant(TURN_LEFT), p, record_trace=True)
        slide[key] = r.trace["box_x"].iloc[-1] - 60.0
    assert slide["heavy"] < slide["base"] < slide["slippery"]


def test_open_loop_forward_replay_moves_k_cells():
    k = 3
    cfg = EpisodeConfig(0.0, 60.0, 0.0, 100.0, 10.0, 120.0, 10.0)
    # tick execution: each forward held for 10 ticks of 0.1 s
    pol = OpenLoopPolicy([FORWARD] * k, TICK)
    assert pol.ticks_per_forward == 10 and pol.ticks_per_turn == 10 and not pol.per_decision
    r = run_episode(cfg, pol, TICK, record_trace=True)
    assert r.failure == "stopped"
    t = r.trace
    assert t["robot_x"].iloc[-1] == pytest.approx(k * 20.0, abs=0.5)
    assert np.allclose(t["robot_y"], 60.0)
    assert (t["behaviour"].iloc[: 10 * k] == FORWARD).all() and (t["behaviour"].iloc[10 * k:] == STOP).all()
    # lattice execution: one lattice step per decision, exactly
    p = PhysicsParams()
    pol = OpenLoopPolicy([FORWARD] * k, p)
    assert pol.per_decision
    r = run_episode(cfg, pol, p, record_trace=True)
    assert r.failure == "stopped"
    t = r.trace
    d = t[t["decision"]]
    assert list(d["behaviour"].iloc[:k]) == [FORWARD] * k and (d["behaviour"].iloc[k:] == STOP).all()
    np.testing.assert_allclose(d["robot_x"].iloc[: k + 1], [0.0, 20.0, 40.0, 60.0], atol=0.05)
    assert t["robot_x"].iloc[-1] == pytest.approx(k * 20.0, abs=0.05)


def test_open_loop_turns_and_reuse():
    p = PhysicsParams()
    pol = OpenLoopPolicy([TURN_LEFT, TURN_LEFT, FORWARD, TURN_RIGHT, TURN_RIGHT], p)
    # box and goal on the lattice through the robot (the perceived lattice is anchored at the goal)
    cfg = EpisodeConfig(0.0, 40.0, 0.0, 100.0, 0.0, 120.0, 0.0)
    r1 = run_episode(cfg, pol, p, record_trace=True)
    t = r1.trace
    assert t["heading_deg"].iloc[-1] == pytest.approx(0.0, abs=0.5)
    assert t["robot_x"].iloc[-1] == pytest.approx(0.0, abs=0.5)
    assert t["robot_y"].iloc[-1] == pytest.approx(60.0, abs=0.5)
    r2 = run_episode(cfg, pol, p)  # reset() restarts the replay
    assert r2.to_record() == r1.to_record()
    with pytest.raises(ValueError):
        OpenLoopPolicy([0, 5])


# --------------------------------------------------------------------------
# Policy protocol and trace
# --------------------------------------------------------------------------


def test_select_info_recorded():
    r = run_episode(STRAIGHT, SelectPolicy(), TICK.__class__(**{**TICK.to_dict(), "time_limit_s": 20.0}),
                    record_trace=True)
    t = r.trace
    assert (t["sbm"] == 7).all()
    assert (t["dbm"] == 10 + t["behaviour"]).all()
    assert np.allclose(t["distance"], t["d_rb"])
    # lattice execution: the info of a decision is kept while its behaviour runs
    r = run_episode(STRAIGHT, SelectPolicy(), FAST, record_trace=True)
    t = r.trace
    assert (t["sbm"] == 7).all() and (t["dbm"] == 10 + t["behaviour"]).all()
    assert t["decision"].iloc[0] and t["decision"].sum() == r.decisions < len(t)


def test_step_preferred_and_reset_called():
    pol = StepPolicy()
    p = PhysicsParams(**{**TICK.to_dict(), "time_limit_s": 1.0})
    r = run_episode(STRAIGHT, pol, p, record_trace=True)
    assert pol.resets == 1 and pol.steps == r.ticks == r.decisions == 10
    assert list(r.trace["behaviour"]) == [TURN_LEFT, FORWARD] * 5
    assert r.switches == 9
    assert (r.trace["sbm"] == "s").all()
    run_episode(STRAIGHT, pol, p)
    assert pol.resets == 2
    # lattice execution: one query per completed behaviour
    r = run_episode(STRAIGHT, pol, PhysicsParams(time_limit_s=2.0), record_trace=True)
    assert pol.resets == 3 and pol.steps == r.decisions < r.ticks


def test_trace_state_matches_poses_without_noise():
    r = run_episode(STRAIGHT, GoalLinePusher(), FAST, record_trace=True)
    t = r.trace
    s = features(t[["robot_x", "robot_y"]].to_numpy(), t["heading_deg"].to_numpy(),
                 t[["box_x", "box_y"]].to_numpy(), np.tile([STRAIGHT.goal_x, STRAIGHT.goal_y], (len(t), 1)))
    np.testing.assert_allclose(t[list(STATE_COLUMNS)].to_numpy(), s, atol=1e-6)


def test_noise_perturbs_perception_only():
    base = {**TICK.to_dict(), "time_limit_s": 5.0}
    p = PhysicsParams(**{**base, "noise_dist_px": 2.0, "noise_angle_deg": 5.0})
    r = run_episode(STRAIGHT, Constant(FORWARD), p, np.random.default_rng(1), record_trace=True)
    t = r.trace
    # physics unaffected by noise for a constant policy: same poses as noise-free
    r0 = run_episode(STRAIGHT, Constant(FORWARD), PhysicsParams(**base), record_trace=True)
    np.testing.assert_array_equal(t["box_x"].to_numpy(), r0.trace["box_x"].to_numpy())
    err = t["d_rb"].to_numpy() - r0.trace["d_rb"].to_numpy()
    assert 1.0 < np.std(err) < 3.0
    # the perceived state stays consistent: a_bg = wrap(a_rg - a_rb)
    np.testing.assert_allclose(wrap_deg(t["a_rg"] - t["a_rb"] - t["a_bg"]), 0.0, atol=1e-6)
    # a per-episode override beats the params
    cfg = EpisodeConfig(**{**STRAIGHT.__dict__, "noise_dist_px": 0.0, "noise_angle_deg": 0.0})
    r1 = run_episode(cfg, Constant(FORWARD), p, np.random.default_rng(1), record_trace=True)
    np.testing.assert_array_equal(r1.trace["d_rb"].to_numpy(), r0.trace["d_rb"].to_numpy())


# --------------------------------------------------------------------------
# Determinism
# --------------------------------------------------------------------------

REACTIVE_CFGS = [
    EpisodeConfig(10.0, 10.0, 30.0, 60.0, 40.0, 100.0, 20.0),
    EpisodeConfig(100.0, 70.0, -170.0, 40.0, 60.0, 80.0, 20.0),
    EpisodeConfig(-30.0, 100.0, 90.0, 20.0, 20.0, 110.0, 70.0),
]


def _run(cfg, seed, noise=True, params=None):
    p = params or PhysicsParams(**{**TICK.to_dict(), "time_limit_s": 60.0})
    p = PhysicsParams(**{**p.to_dict(), "noise_dist_px": 1.0 if noise else 0.0, "noise_angle_deg": 2.0 if noise else 0.0})
    return run_episode(cfg, GoalLinePusher(), p, np.random.default_rng(seed), record_trace=True)


@pytest.mark.parametrize("params", [None, PhysicsParams()], ids=["tick", "lattice"])
def test_determinism_every_tick_equal(params):
    for cfg in REACTIVE_CFGS:
        a = _run(cfg, 5, params=params)
        _ = _run(REACTIVE_CFGS[0], 99, params=params)  # unrelated episode in between
        b = _run(cfg, 5, params=params)
        pd.testing.assert_frame_equal(a.trace, b.trace, check_exact=True)
        assert a.to_record() == b.to_record()
    c = _run(REACTIVE_CFGS[0], 6, params=params)
    a = _run(REACTIVE_CFGS[0], 5, params=params)
    assert not a.trace[list(STATE_COLUMNS)].equals(c.trace[list(STATE_COLUMNS)])


def test_reactive_fixture_solves_the_easy_cases():
    # sanity of the test fixture itself: a good policy can succeed
    for cfg in REACTIVE_CFGS:
        r = _run(cfg, 0, noise=False)
        assert r.success, (cfg, r.to_record())
        assert r.failure == "" and r.time_s < 60.0


def test_default_arena_is_the_searched_world():
    assert DEFAULT_ARENA == (-40.0, -40.0, 160.0, 120.0)


def test_open_loop_lattice_diagonals():
    # heading 45 deg, forward, left (90), forward, right (45), forward: lattice moves
    # (+1,+1), (0,+1), (+1,+1) -> (2, 3) cells = (40, 60) px
    seq = [FORWARD, TURN_LEFT, FORWARD, TURN_RIGHT, FORWARD]
    cfg = EpisodeConfig(0.0, 0.0, 45.0, 100.0, 0.0, 120.0, 40.0)
    for p, tol in ((TICK, 1.0), (PhysicsParams(), 0.05)):
        pol = OpenLoopPolicy(seq, p, initial_heading_deg=45.0)
        assert pol.ticks_per_diagonal == 14
        assert pol.duration_s == pytest.approx((14 + 10 + 10 + 10 + 14) / p.body.control_hz)
        r = run_episode(cfg, pol, p, record_trace=True)
        t = r.trace
        assert t["robot_x"].iloc[-1] == pytest.approx(40.0, abs=tol)
        assert t["robot_y"].iloc[-1] == pytest.approx(60.0, abs=tol)
    # tick execution without the lattice heading: every forward is one cell
    r2 = run_episode(cfg, OpenLoopPolicy([FORWARD], TICK), TICK, record_trace=True)
    assert math.hypot(r2.trace["robot_x"].iloc[-1], r2.trace["robot_y"].iloc[-1]) == pytest.approx(20.0, abs=0.5)
    # lattice execution: a forward at a diagonal heading is the lattice's diagonal step anyway
    r3 = run_episode(cfg, OpenLoopPolicy([FORWARD], PhysicsParams()), PhysicsParams(), record_trace=True)
    assert (r3.trace["robot_x"].iloc[-1], r3.trace["robot_y"].iloc[-1]) == pytest.approx((20.0, 20.0), abs=0.05)
    with pytest.raises(ValueError):
        OpenLoopPolicy(seq, TICK, initial_heading_deg=10.0)


class ContextPolicy:
    """The rplan.plan.closedloop stateful protocol: a per-episode tick counter."""

    def init_context(self, n):
        return np.zeros(n, dtype=np.int64)

    def predict_context(self, states, context):
        codes = np.where(context < 5, TURN_LEFT, FORWARD)
        return codes, context + 1


def test_context_protocol():
    p = PhysicsParams(**{**TICK.to_dict(), "time_limit_s": 1.0})
    r = run_episode(STRAIGHT, ContextPolicy(), p, record_trace=True)
    assert list(r.trace["behaviour"]) == [TURN_LEFT] * 5 + [FORWARD] * 5
    r2 = run_episode(STRAIGHT, ContextPolicy(), p, record_trace=True)
    pd.testing.assert_frame_equal(r.trace, r2.trace, check_exact=True)
    # lattice execution: the context advances once per decision (5 x 45 deg, then forward)
    r = run_episode(STRAIGHT, ContextPolicy(), PhysicsParams(time_limit_s=3.5), record_trace=True)
    d = r.trace[r.trace["decision"]]
    assert list(d["behaviour"].iloc[:6]) == [TURN_LEFT] * 5 + [FORWARD]
    np.testing.assert_allclose(wrap_deg(d["heading_deg"].iloc[:6].to_numpy()), wrap_deg(45.0 * np.arange(6)), atol=1e-6)


def test_left_arena_on_tunnelling():
    # an absurd kick (2.5e5 px/s, 4e3 px per step) tunnels the box through the wall
    cfg = EpisodeConfig(0.0, 40.0, 90.0, 60.0, 40.0, 110.0, 70.0, kick_t_s=0.5, kick_impulse=(5.0e5, 0.0))
    r = run_episode(cfg, Constant(TURN_LEFT), PhysicsParams(time_limit_s=3.0))
    assert r.kicked and r.failure == "left_arena" and not r.success


def test_start_on_goal_is_immediate_success():
    cfg = EpisodeConfig(0.0, 40.0, 0.0, 60.0, 40.0, 62.0, 41.0)
    r = run_episode(cfg, Constant(FORWARD), PhysicsParams())
    assert r.success and r.time_s == 0.0 and r.ticks == 0


class SelectObjectPolicy(GoalLinePusher):
    """``select`` returning an object with attributes (like rplan.plan.context_policy.Selection)."""

    class Sel:
        def __init__(self, b):
            self.behaviour, self.sbm, self.dbm, self.distance = b, 1, 2, 0.5

    def select(self, state):
        return self.Sel(self._one(state))


def test_select_may_return_an_object():
    r = run_episode(STRAIGHT, SelectObjectPolicy(), FAST, record_trace=True)
    assert r.success
    r = run_episode(STRAIGHT, SelectObjectPolicy(), PhysicsParams(**{**TICK.to_dict(), "time_limit_s": 20.0}),
                    record_trace=True)
    assert r.success
    assert (r.trace["sbm"] == 1).all() and (r.trace["distance"] == 0.5).all()


# --------------------------------------------------------------------------
# Lattice execution semantics (rplan.physics.controller)
# --------------------------------------------------------------------------


class Alternating:
    """Turns left, right, left, ... on successive queries (the chattering pattern)."""

    def reset(self) -> None:
        self.n = 0

    def step(self, state):
        self.n += 1
        return (TURN_LEFT if self.n % 2 else TURN_RIGHT), None


FAR = EpisodeConfig(60.0, 40.0, 0.0, 0.0, 80.0, 120.0, 0.0)  # box and goal well away from the robot


def test_no_chattering_with_an_alternating_policy():
    p = PhysicsParams(time_limit_s=5.0)
    # tick execution: the behaviour flips every tick and the heading only jitters
    rt = run_episode(FAR, Alternating(), PhysicsParams(**{**p.to_dict(), "execution": "tick"}), record_trace=True)
    assert rt.switches == rt.ticks - 1
    assert np.ptp(rt.trace["heading_deg"]) < 10.0
    # lattice execution without the reversal guard: every turn is a whole 45 deg quantum
    r = run_episode(FAR, Alternating(), PhysicsParams(**{**p.to_dict(), "no_reversal": "off"}), record_trace=True)
    d = r.trace[r.trace["decision"]]
    assert r.decisions == len(d) <= 5.0 / 0.5 + 1
    assert r.switches <= r.decisions
    np.testing.assert_allclose(wrap_deg(d["heading_deg"].to_numpy()), [0.0, 45.0] * (len(d) // 2) + [0.0] * (len(d) % 2),
                               atol=1e-6)
    runs = np.diff(np.flatnonzero(np.r_[True, np.diff(r.trace["behaviour"].to_numpy()) != 0, True]))
    assert runs[:-1].min() >= 10  # each behaviour held for its whole quantum (0.5 s = 10 ticks)
    # default guard: a turn undoing the last turn becomes a forward step
    r = run_episode(FAR, Alternating(), p, record_trace=True)
    d = r.trace[r.trace["decision"]]
    assert list(d["behaviour"].iloc[:4]) == [TURN_LEFT, FORWARD, TURN_LEFT, FORWARD]
    assert r.switches <= r.decisions


def test_guard_reversal():
    assert guard_reversal(TURN_RIGHT, TURN_LEFT, "forward") == FORWARD
    assert guard_reversal(TURN_LEFT, TURN_RIGHT, "continue") == TURN_RIGHT
    assert guard_reversal(TURN_LEFT, TURN_RIGHT, "off") == TURN_LEFT
    assert guard_reversal(TURN_LEFT, TURN_LEFT, "forward") == TURN_LEFT
    assert guard_reversal(TURN_RIGHT, FORWARD, "forward") == TURN_RIGHT
    assert guard_reversal(TURN_RIGHT, None, "forward") == TURN_RIGHT


@pytest.mark.parametrize("h0,first", [(0.0, 45.0), (10.0, 45.0), (30.0, 90.0)])
def test_held_turn_rotates_45_deg_per_decision(h0, first):
    cfg = EpisodeConfig(60.0, 40.0, h0, 0.0, 80.0, 120.0, 0.0)
    r = run_episode(cfg, Constant(TURN_LEFT), PhysicsParams(time_limit_s=3.0), record_trace=True)
    d = r.trace[r.trace["decision"]]
    # the first turn goes to the next lattice heading (the nearest one + 45), then 45 deg per decision
    expected = wrap_deg(np.r_[h0, first + 45.0 * np.arange(len(d) - 1)])
    np.testing.assert_allclose(wrap_deg(d["heading_deg"].to_numpy() - expected), 0.0, atol=1e-6)
    assert np.allclose(r.trace["robot_x"], 60.0) and np.allclose(r.trace["robot_y"], 40.0)
    # a 45 deg turn at 90 deg/s: 0.5 s, decided at the next 20 Hz tick
    assert np.all(np.diff(d["t"].to_numpy()[1:]) == pytest.approx(0.55))


@pytest.mark.parametrize("heading,step", [(0.0, (20.0, 0.0)), (90.0, (0.0, 20.0)), (45.0, (20.0, 20.0)),
                                          (-135.0, (-20.0, -20.0))])
def test_forward_is_one_lattice_step(heading, step):
    cfg = EpisodeConfig(60.0, 40.0, heading, 140.0, 100.0, 160.0, 100.0, arena=(-60.0, -60.0, 180.0, 140.0))
    r = run_episode(cfg, Constant(FORWARD), PhysicsParams(time_limit_s=2.0), record_trace=True)
    d = r.trace[r.trace["decision"]]
    n = np.arange(len(d))
    np.testing.assert_allclose(d["robot_x"], 60.0 + step[0] * n, atol=0.02)
    np.testing.assert_allclose(d["robot_y"], 40.0 + step[1] * n, atol=0.02)
    np.testing.assert_allclose(wrap_deg(r.trace["heading_deg"] - heading), 0.0, atol=1e-9)


@pytest.mark.parametrize("backoff", ["lazy", "always"])
def test_push_moves_the_box_one_cell_and_backs_off(backoff):
    # robot one cell behind the box (20 px, 5 px short of contact): push, then turn
    cfg = EpisodeConfig(0.0, 40.0, 0.0, 20.0, 40.0, 120.0, 40.0)
    p = PhysicsParams(push_backoff=backoff)
    r = run_episode(cfg, OpenLoopPolicy([FORWARD, FORWARD, TURN_LEFT], p), p, record_trace=True)
    d = r.trace[r.trace["decision"]]
    # the box, not the robot, moves exactly one lattice step per push
    np.testing.assert_allclose(d["box_x"].iloc[:4], [20.0, 40.0, 60.0, 60.0], atol=0.05)
    assert np.allclose(r.trace["box_y"], 40.0) and np.allclose(r.trace["robot_y"], 40.0)
    # lazy: the robot pushes on from contact and backs off only before the turn
    expected = [0.0, 25.0, 45.0] if backoff == "lazy" else [0.0, 20.0, 40.0]
    np.testing.assert_allclose(d["robot_x"].iloc[:3], expected, atol=0.2)  # contact: ~0.1 px solver overlap
    # before turning it stands on its lattice point, one cell behind the box
    assert r.trace["robot_x"].iloc[-1] == pytest.approx(40.0, abs=0.05)
    assert wrap_deg(r.trace["heading_deg"].iloc[-1]) == pytest.approx(45.0, abs=1e-6)
    # the policy saw lattice states only: d_rb = 20 at every push decision
    assert r.decisions >= 3


def test_diagonal_push_closes_the_corner_gap():
    # diagonal adjacency is 28.3 px, corner contact 18.3 px: the push must cover 38.3 px
    cfg = EpisodeConfig(0.0, 0.0, 45.0, 20.0, 20.0, 60.0, 60.0)
    r = run_episode(cfg, Constant(FORWARD), PhysicsParams(), record_trace=True)
    assert r.success
    d = r.trace[r.trace["decision"]]
    np.testing.assert_allclose(d[["box_x", "box_y"]].iloc[:2].to_numpy(), [[20.0, 20.0], [40.0, 40.0]], atol=0.1)


def test_lattice_perception_is_the_identity_on_the_lattice():
    rng = np.random.default_rng(0)
    p = PhysicsParams()
    for _ in range(200):
        pts = rng.choice(35, size=3, replace=True)
        r_ij, b_ij, g_ij = [(int(q // 5), int(q % 5)) for q in pts]
        if r_ij == b_ij or b_ij == g_ij:
            continue
        k = int(rng.integers(8))
        robot, box, goal = (np.array(q, float) * 20.0 for q in (r_ij, b_ij, g_ij))
        s = features(robot, k * 45.0, box, goal)
        v = LatticePerception(p).view(s, robot[0], robot[1], math.radians(k * 45.0))
        assert v.phi == pytest.approx(0.0, abs=1e-9) and v.c == pytest.approx(20.0)
        np.testing.assert_allclose(v.state, s, atol=1e-9)
        assert (v.ri, v.rj, v.bi, v.bj) == tuple(np.subtract(r_ij + b_ij, g_ij + g_ij))
        assert v.k == k


def test_lattice_perception_of_continuous_states():
    rng = np.random.default_rng(1)
    p = PhysicsParams()
    for _ in range(300):
        robot, box, goal = rng.uniform([0, 0], [120, 80], size=(3, 2))
        if np.hypot(*(box - robot)) < 20 or np.hypot(*(goal - box)) < 5:
            continue
        h = rng.uniform(-180, 180)
        s = features(robot, h, box, goal)
        v = LatticePerception(p).view(s, robot[0], robot[1], math.radians(h))
        # box and goal are lattice points of the perceived lattice
        assert v.point(0, 0) == pytest.approx(tuple(goal), abs=1e-9)
        assert v.point(v.bi, v.bj) == pytest.approx(tuple(box), abs=1e-9)
        assert (v.ri, v.rj) != (v.bi, v.bj)
        if np.hypot(*(goal - box)) >= p.executor.cell_min_frac * 20:
            assert p.executor.cell_min_frac * 20 - 1e-9 <= v.c <= p.executor.cell_max_frac * 20 + 1e-9
            # the robot snaps to its nearest lattice point (half a diagonal at most)
            assert math.dist(v.point(v.ri, v.rj), robot) <= v.c / math.sqrt(2) + 1e-9
        assert abs(wrap_deg(h - math.degrees(v.heading(v.k)))) <= 22.5 + 1e-9
        # the policy's state is the lattice configuration's, in plan units
        lat = features(np.array([v.ri, v.rj]) * 20.0, v.k * 45.0, np.array([v.bi, v.bj]) * 20.0, np.zeros(2))
        np.testing.assert_allclose(v.state, lat, atol=1e-9)


def test_range_limit_keeps_far_objects_in_the_plans_range():
    p = PhysicsParams()
    robot, box, goal = np.array([-100.0, 0.0]), np.array([150.0, 40.0]), np.array([60.0, 60.0])
    s = features(robot, 0.0, box, goal)
    v = LatticePerception(p).view(s, robot[0], robot[1], 0.0)
    assert v.state[0] <= p.executor.range_robot_box_px + 20.0  # within range, up to the snap
    assert v.state[1] == pytest.approx(s[1], abs=10.0)  # same direction, up to the snap
    # motion targets still come from where the robot really is
    assert math.dist(v.point(v.ri, v.rj), robot) <= v.c
    v_inf = LatticePerception(PhysicsParams(range_robot_box_px=math.inf)).view(s, robot[0], robot[1], 0.0)
    assert v_inf.state[0] > 240.0


def test_landmark_filter_averages_noise():
    rng = np.random.default_rng(2)
    robot, box, goal = np.array([10.0, 20.0]), np.array([60.0, 40.0]), np.array([100.0, 70.0])
    true = features(robot, 30.0, box, goal)
    lf = LandmarkFilter(4.0, 10.0)
    raw_err = []
    for _ in range(40):
        s = noisy_state(true, rng, 4.0, 10.0)
        raw_err.append(abs(s[4] - true[4]))
        lf.update(s, robot[0], robot[1], math.radians(30.0), box_static=True)
    est = lf.estimate(s, robot[0], robot[1], math.radians(30.0))
    assert abs(est[4] - true[4]) < 0.3 * np.mean(raw_err)
    np.testing.assert_allclose(est[[0, 2]], true[[0, 2]], atol=3.0)
    lf.new_decision()  # the box estimate restarts; the goal's is kept
    assert lf.b[2] == 0.0 and lf.g[2] > 0.0


def test_wall_margin_lets_centres_reach_the_arena_edge():
    # the world lattice's edge point x = -40 is reachable by the robot's centre
    cfg = EpisodeConfig(0.0, 40.0, 180.0, 100.0, 40.0, 120.0, 0.0)
    r = run_episode(cfg, Constant(FORWARD), PhysicsParams(time_limit_s=4.0), record_trace=True)
    d = r.trace[r.trace["decision"]]
    assert np.isclose(d["robot_x"], -40.0, atol=0.05).any()
    # the next step is blocked by the wall (inner face at -48: the robot's centre stops at -41)
    assert r.trace["robot_x"].min() == pytest.approx(-41.0, abs=0.5)
    assert r.failure == "timeout" and r.blocked >= 1 and not (r.trace["robot_x"] < -42).any()
    r0 = run_episode(cfg, Constant(FORWARD), PhysicsParams(time_limit_s=4.0, wall_margin_px=0.0), record_trace=True)
    assert r0.trace["robot_x"].min() == pytest.approx(-33.0, abs=0.5)  # cannot reach the edge point
    assert not np.isclose(r0.trace["robot_x"], -40.0, atol=5.0).any()


# --- against the lattice world, with a real (small) plan ----------------------


@pytest.fixture(scope="module")
def small_plan():
    from rplan import plan as PL
    from rplan.lattice import configurations, search, transitions
    from rplan.lattice.world import World
    from rplan.plan.filter_policy import FilterPolicy

    w = World(40, 40, 20, 1)
    cfg = configurations.enumerate_all(w)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg)], ignore_index=True)
    plan = PL.make_plan(df, w)
    return w, cfg, FilterPolicy().fit(plan)


def _lattice_rollout(w, row, pol, n_max=60):
    ri, rj, k, bi, bj, gi, gj = (int(row[c]) for c in ("robot_i", "robot_j", "heading", "box_i", "box_j",
                                                        "goal_i", "goal_j"))
    out = []
    for _ in range(n_max):
        if (bi, bj) == (gi, gj):
            return out, True
        s = features(np.array([ri, rj]) * 20.0, k * 45.0, np.array([bi, bj]) * 20.0, np.array([gi, gj]) * 20.0)
        b = int(pol.predict(s[None, :])[0])
        out.append((ri - gi, rj - gj, k, bi - gi, bj - gj, b))
        ri, rj, k, bi, bj, ok = (int(x) for x in w.step(ri, rj, k, bi, bj, b))
        if not ok:
            return out, False
    return out, False


@pytest.mark.parametrize("detour", [True, False])
def test_physics_reproduces_the_lattice_closed_loop(small_plan, detour):
    """On lattice starts, every physics decision is the lattice world's: same lattice state, same behaviour.

    The 3 x 3 map with a one-cell margin is cramped: the plan often walks diagonally
    round the box, clipping its corner twice in a row. With ``detour`` every episode
    matches; without, a few clipped boxes end up off the lattice (on the paper's map,
    1,000 lattice-suite episodes matched the lattice world one for one either way).
    """
    w, cfg, pol = small_plan
    rows = cfg.sample(25, random_state=3)
    p = PhysicsParams(detour=detour)
    agree = 0
    for _, row in rows.iterrows():
        seq, lat_ok = _lattice_rollout(w, row, pol)
        c = EpisodeConfig(row.robot_i * 20.0, row.robot_j * 20.0, row.heading * 45.0, row.box_i * 20.0,
                          row.box_j * 20.0, row.goal_i * 20.0, row.goal_j * 20.0, arena=(-20.0, -20.0, 60.0, 60.0))
        r = run_episode(c, pol, p, record_trace=True)
        d = r.trace[r.trace["decision"]]
        phys = list(zip(*(d[col].astype(int) for col in ("lattice_robot_i", "lattice_robot_j", "lattice_heading",
                                                          "lattice_box_i", "lattice_box_j", "behaviour"))))
        same = phys == seq if lat_ok else phys[: len(seq)] == seq  # a lattice dead end: followed to the wall
        if same and lat_ok:
            assert r.success, row.to_dict()
            np.testing.assert_allclose(d["lattice_cell_px"], 20.0)
            np.testing.assert_allclose(d["lattice_rot_deg"], 0.0, atol=1e-9)
        agree += same
        if detour:
            assert same, row.to_dict()
    assert agree >= (25 if detour else 20)


def test_blocked_behaviour_takes_the_plans_alternative(small_plan):
    from rplan.physics.decisions import alternative_behaviour

    _, _, pol = small_plan
    s = features(np.array([0.0, 0.0]), 0.0, np.array([20.0, 20.0]), np.array([40.0, 0.0]))
    b = int(pol.predict(s[None, :])[0])
    alt = alternative_behaviour(pol, s, {b})
    assert alt is not None and alt[0] != b and alt[1]["distance"] >= 0
    assert alternative_behaviour(pol, s, {0, 1, 2}) is None
    assert alternative_behaviour(Constant(0), s, {0}) is None  # not a plan policy
