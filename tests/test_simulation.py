"""Tests of the pymunk validation world (rplan.simulation)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from rplan.cspace import STATE_COLUMNS, features, wrap_deg
from rplan.simulation import (
    DEFAULT_ARENA,
    FAILURE_REASONS,
    FORWARD,
    STOP,
    TRACE_COLUMNS,
    TURN_LEFT,
    TURN_RIGHT,
    EpisodeConfig,
    OpenLoopPolicy,
    PhysicsParams,
    build_world,
    run_episode,
)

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
STRAIGHT = EpisodeConfig(robot_x=0.0, robot_y=40.0, heading_deg=0.0, box_x=20.0, box_y=40.0, goal_x=100.0, goal_y=40.0)


# --------------------------------------------------------------------------
# Parameters and world
# --------------------------------------------------------------------------


def test_params_defaults_and_validation():
    p = PhysicsParams()
    assert p.dt == pytest.approx(1 / 60) and p.control_hz == 10 and p.steps_per_tick == 6
    assert p.robot_radius == 7 and p.box_side == 16 and p.time_limit_s == 60 and p.tau == 5
    # one lattice step and one 45 deg turn take comparable time
    assert 20.0 / p.v == pytest.approx(45.0 / p.omega_deg)
    assert p.robot_max_force > p.box_friction_force  # the robot can push the box
    assert p.noise_dist_px == 0 and p.noise_angle_deg == 0
    with pytest.raises(ValueError):
        PhysicsParams(control_hz=7.0)  # 60/7 steps per tick
    with pytest.raises(ValueError):
        PhysicsParams(v=0.0)
    with pytest.raises(dataclass_frozen_error()):
        p.v = 3.0  # type: ignore[misc]


def dataclass_frozen_error():
    import dataclasses

    return dataclasses.FrozenInstanceError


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
    r = run_episode(STRAIGHT, Constant(FORWARD), PhysicsParams(), record_trace=True)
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
    r = run_episode(cfg, Constant(FORWARD), PhysicsParams())
    assert r.failure == "lost_box"
    # the robot drives away at 20 px/s and is lost 100 px beyond its start distance
    assert r.time_s == pytest.approx(5.0, abs=0.3)


def test_timeout():
    r = run_episode(STRAIGHT, Constant(TURN_LEFT), PhysicsParams(time_limit_s=3.0))
    assert r.failure == "timeout" and r.time_s == pytest.approx(3.0) and r.ticks == 30


@pytest.mark.parametrize("code,sign", [(TURN_LEFT, 1.0), (TURN_RIGHT, -1.0)])
def test_turn_in_place(code, sign):
    p = PhysicsParams(time_limit_s=2.0)
    cfg = EpisodeConfig(60.0, 40.0, 10.0, 20.0, 20.0, 100.0, 60.0)
    r = run_episode(cfg, Constant(code), p, record_trace=True)
    t = r.trace
    # heading after t seconds ~ heading0 + omega * t (one physics step of lag)
    expected = wrap_deg(10.0 + sign * p.omega_deg * t["t"].to_numpy())
    err = wrap_deg(t["heading_deg"].to_numpy() - expected)
    assert np.max(np.abs(err)) <= p.omega_deg * p.dt + 1e-6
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
    p = PhysicsParams()
    k = 3
    pol = OpenLoopPolicy([FORWARD] * k, p)
    assert pol.ticks_per_forward == 10 and pol.ticks_per_turn == 10
    cfg = EpisodeConfig(0.0, 60.0, 0.0, 100.0, 10.0, 120.0, 10.0)
    r = run_episode(cfg, pol, p, record_trace=True)
    assert r.failure == "stopped"
    t = r.trace
    assert t["robot_x"].iloc[-1] == pytest.approx(k * 20.0, abs=0.5)
    assert np.allclose(t["robot_y"], 60.0)
    assert (t["behaviour"].iloc[: 10 * k] == FORWARD).all() and (t["behaviour"].iloc[10 * k:] == STOP).all()


def test_open_loop_turns_and_reuse():
    p = PhysicsParams()
    pol = OpenLoopPolicy([TURN_LEFT, TURN_LEFT, FORWARD, TURN_RIGHT, TURN_RIGHT], p)
    cfg = EpisodeConfig(0.0, 40.0, 0.0, 100.0, 10.0, 120.0, 10.0)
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
    r = run_episode(STRAIGHT, SelectPolicy(), FAST, record_trace=True)
    t = r.trace
    assert (t["sbm"] == 7).all()
    assert (t["dbm"] == 10 + t["behaviour"]).all()
    assert np.allclose(t["distance"], t["d_rb"])


def test_step_preferred_and_reset_called():
    pol = StepPolicy()
    r = run_episode(STRAIGHT, pol, PhysicsParams(time_limit_s=1.0), record_trace=True)
    assert pol.resets == 1 and pol.steps == r.ticks == 10
    assert list(r.trace["behaviour"]) == [TURN_LEFT, FORWARD] * 5
    assert r.switches == 9
    assert (r.trace["sbm"] == "s").all()
    run_episode(STRAIGHT, pol, PhysicsParams(time_limit_s=1.0))
    assert pol.resets == 2


def test_trace_state_matches_poses_without_noise():
    r = run_episode(STRAIGHT, GoalLinePusher(), FAST, record_trace=True)
    t = r.trace
    s = features(t[["robot_x", "robot_y"]].to_numpy(), t["heading_deg"].to_numpy(),
                 t[["box_x", "box_y"]].to_numpy(), np.tile([STRAIGHT.goal_x, STRAIGHT.goal_y], (len(t), 1)))
    np.testing.assert_allclose(t[list(STATE_COLUMNS)].to_numpy(), s, atol=1e-6)


def test_noise_perturbs_perception_only():
    p = PhysicsParams(time_limit_s=5.0, noise_dist_px=2.0, noise_angle_deg=5.0)
    r = run_episode(STRAIGHT, Constant(FORWARD), p, np.random.default_rng(1), record_trace=True)
    t = r.trace
    # physics unaffected by noise for a constant policy: same poses as noise-free
    r0 = run_episode(STRAIGHT, Constant(FORWARD), PhysicsParams(time_limit_s=5.0), record_trace=True)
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


def _run(cfg, seed, noise=True):
    p = PhysicsParams(time_limit_s=60.0, noise_dist_px=1.0 if noise else 0.0, noise_angle_deg=2.0 if noise else 0.0)
    return run_episode(cfg, GoalLinePusher(), p, np.random.default_rng(seed), record_trace=True)


def test_determinism_every_tick_equal():
    for cfg in REACTIVE_CFGS:
        a = _run(cfg, 5)
        _ = _run(REACTIVE_CFGS[0], 99)  # unrelated episode in between
        b = _run(cfg, 5)
        pd.testing.assert_frame_equal(a.trace, b.trace, check_exact=True)
        assert a.to_record() == b.to_record()
    c = _run(REACTIVE_CFGS[0], 6)
    a = _run(REACTIVE_CFGS[0], 5)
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
    p = PhysicsParams()
    # heading 45 deg, forward, left (90), forward, right (45), forward: lattice moves
    # (+1,+1), (0,+1), (+1,+1) -> (2, 3) cells = (40, 60) px
    seq = [FORWARD, TURN_LEFT, FORWARD, TURN_RIGHT, FORWARD]
    pol = OpenLoopPolicy(seq, p, initial_heading_deg=45.0)
    assert pol.ticks_per_diagonal == 14
    assert pol.duration_s == pytest.approx((14 + 10 + 10 + 10 + 14) / 10)
    cfg = EpisodeConfig(0.0, 0.0, 45.0, 100.0, 0.0, 120.0, 40.0)
    r = run_episode(cfg, pol, p, record_trace=True)
    t = r.trace
    assert t["robot_x"].iloc[-1] == pytest.approx(40.0, abs=1.0)
    assert t["robot_y"].iloc[-1] == pytest.approx(60.0, abs=1.0)
    # without the lattice heading every forward is one cell
    r2 = run_episode(cfg, OpenLoopPolicy([FORWARD], p), p, record_trace=True)
    assert math.hypot(r2.trace["robot_x"].iloc[-1], r2.trace["robot_y"].iloc[-1]) == pytest.approx(20.0, abs=0.5)
    with pytest.raises(ValueError):
        OpenLoopPolicy(seq, p, initial_heading_deg=10.0)


class ContextPolicy:
    """The rplan.closedloop stateful protocol: a per-episode tick counter."""

    def init_context(self, n):
        return np.zeros(n, dtype=np.int64)

    def predict_context(self, states, context):
        codes = np.where(context < 5, TURN_LEFT, FORWARD)
        return codes, context + 1


def test_context_protocol():
    r = run_episode(STRAIGHT, ContextPolicy(), PhysicsParams(time_limit_s=1.0), record_trace=True)
    assert list(r.trace["behaviour"]) == [TURN_LEFT] * 5 + [FORWARD] * 5
    r2 = run_episode(STRAIGHT, ContextPolicy(), PhysicsParams(time_limit_s=1.0), record_trace=True)
    pd.testing.assert_frame_equal(r.trace, r2.trace, check_exact=True)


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
    """``select`` returning an object with attributes (like rplan.policy.Selection)."""

    class Sel:
        def __init__(self, b):
            self.behaviour, self.sbm, self.dbm, self.distance = b, 1, 2, 0.5

    def select(self, state):
        return self.Sel(self._one(state))


def test_select_may_return_an_object():
    r = run_episode(STRAIGHT, SelectObjectPolicy(), FAST, record_trace=True)
    assert r.success
    assert (r.trace["sbm"] == 1).all() and (r.trace["distance"] == 0.5).all()
