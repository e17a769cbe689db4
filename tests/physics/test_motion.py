"""Motion provenance, the executor's levers, and the rule that agent and executor read only what the robot perceives."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

import rplan

from rplan.lattice.cspace import features_one
from rplan.lattice.world import World
from rplan.physics import ablation, drive_geometry, episode
from rplan.physics.bodies import EpisodeConfig, PhysicsWorld, build_world
from rplan.physics.controller import Executor
from rplan.physics.metrics import motion_shares, summarise
from rplan.physics.motion import CORRECTION_KINDS, MOTION_COLUMNS, MOTION_KINDS, PRIMITIVE_KINDS
from rplan.physics.params import ExecutionParams, PhysicsParams
from rplan.physics.perception import PUSH_WINDOW_TICKS, LandmarkFilter
from rplan.physics.runs import METRIC_COLUMNS, run_suite
from rplan.physics.suites import unseen_suite

WORLD = World(40, 40, 20, 1)
RPLAN = Path(rplan.__file__).resolve().parent
#: Modules that may read a body's true pose: the physics engine, its tick loop (the referee and the
#: sensors) and the Gym env around it. The executor may read the robot's own pose (odometry) only.
ENGINE = {RPLAN / "physics" / m for m in ("episode.py", "bodies.py", "env.py", "wrappers.py", "perception.py")}
TRANSPARENT = {RPLAN / "physics" / "stepper.py"}  # BodyIO: an accessor, its caller counts
PYMUNK = Path(sys.modules["pymunk"].__file__).resolve().parent


@pytest.fixture(scope="module")
def starts():
    return unseen_suite(np.random.default_rng(1000), 12, map_bounds=(0, 0, 40, 40))


def _run(plan, starts, name, **over):
    agent, params = ablation.Variant(name, "rung", "", name).make(PhysicsParams(time_limit_s=30.0, **over), plan=plan)
    return run_suite(starts, agent, params, seed=1000)[0]


# --------------------------------------------------------------------------
# Nobody but the engine reads a body's true pose
# --------------------------------------------------------------------------


class Watched:
    """A body whose every attribute read is logged with the module that made it."""

    def __init__(self, body, name: str, log: list) -> None:
        object.__setattr__(self, "_w", (body, name, log))

    def __getattr__(self, attr):
        body, name, log = object.__getattribute__(self, "_w")
        frame = sys._getframe(1)
        while frame is not None and Path(frame.f_code.co_filename).resolve() in TRANSPARENT:
            frame = frame.f_back
        log.append((name, attr, Path(frame.f_code.co_filename).resolve()))
        return getattr(body, attr)

    def __setattr__(self, attr, value):
        setattr(object.__getattribute__(self, "_w")[0], attr, value)


def _watched_world(log):
    def build(config, params):
        w = build_world(config, params)
        return PhysicsWorld(space=w.space, robot=Watched(w.robot, "robot", log), control=w.control,
                            box=Watched(w.box, "box", log), walls=w.walls)
    return build


@pytest.mark.parametrize("name", ["reactive", "behaviour_faithful", "default", "raw_completion"])
def test_agent_and_executor_never_read_a_body_s_true_pose(small_plan, starts, monkeypatch, name):
    """Only the engine reads the box; the executor reads the robot's own pose (odometry), no agent reads any."""
    log: list = []
    monkeypatch.setattr(episode, "build_world", _watched_world(log))
    _run(small_plan, starts.iloc[:4], name, noise_dist_px=2.0, noise_angle_deg=5.0)
    readers = {(body, f) for body, _, f in log}
    assert ("box", RPLAN / "physics" / "episode.py") in readers  # the watch sees the engine's reads
    controller = RPLAN / "physics" / "controller.py"
    assert ("robot", controller) in readers  # ... and the executor's odometry
    bad = {(b, str(f)) for b, f in readers
           if f not in ENGINE and not f.is_relative_to(PYMUNK) and not (b == "robot" and f == controller)}
    assert not bad


def test_the_executor_is_given_no_box():
    """The executor is built from the robot and its motor alone; the box reaches it only as perceived."""
    config = EpisodeConfig.from_mapping(unseen_suite(np.random.default_rng(0), 1, map_bounds=(0, 0, 40, 40)).iloc[0])
    w = build_world(config, PhysicsParams())
    ex = Executor(PhysicsParams(), w.robot, w.control)
    assert all(v is not w.box for v in vars(ex).values())
    ex.see_box(3.0, 4.0, 1.0, 1.0)
    assert ex.seen == (3.0, 4.0, 1.0, 1.0)


# --------------------------------------------------------------------------
# Motion provenance
# --------------------------------------------------------------------------


def test_every_physics_step_is_accounted_to_one_motion_kind(small_plan, starts):
    m = _run(small_plan, starts, "reactive")
    assert set(MOTION_COLUMNS) <= set(METRIC_COLUMNS) and set(MOTION_COLUMNS) <= set(m.columns)
    assert set(PRIMITIVE_KINDS) | set(CORRECTION_KINDS) | {"idle"} == set(MOTION_KINDS)
    spt = PhysicsParams().body.steps_per_tick
    steps = m[[f"ticks_{k}" for k in MOTION_KINDS]].sum(axis=1) * spt
    # every step counted once: the episode's physics time (success may stop mid-tick)
    assert np.allclose(steps, np.round(steps)) and ((m.ticks - 1) * spt <= steps + 1e-9).all()
    assert (steps <= m.ticks * spt + 1e-9).all()
    assert np.allclose(m[[f"dist_{k}" for k in MOTION_KINDS]].sum(axis=1), m.robot_path_px, rtol=0.02, atol=2.0)
    assert m.ticks_push.sum() > 0 and m.ticks_turn.sum() > 0 and m.ticks_heading.sum() > 0  # the reactive rung corrects
    assert (m.dist_turn < 0.05 * m.robot_path_px + 1.0).all()  # a turn stays in place


def test_the_faithful_rung_spends_no_step_on_a_correction(small_plan, starts):
    m = _run(small_plan, starts, "behaviour_faithful")
    assert (m[[f"ticks_{k}" for k in CORRECTION_KINDS]].to_numpy() == 0).all()
    assert m.ticks_forward.sum() > 0 and m.ticks_turn.sum() > 0
    assert (m.prov_plan == m.decisions).all()


@pytest.mark.parametrize("lever, kind", [("heading_correction", "heading"), ("get_behind", "get_behind"),
                                          ("reverse_drive", "reverse")])
def test_each_lever_removes_its_own_correction(small_plan, starts, lever, kind):
    m = _run(small_plan, starts, "reactive", **{lever: False})
    assert m[f"ticks_{kind}"].sum() == 0


def test_summarise_reports_the_motion_shares(small_plan, starts):
    m = _run(small_plan, starts, "reactive")
    s = summarise(m, by=())["all"]["motion"]
    assert s == motion_shares(m)
    assert abs(sum(s["tick_shares"].values()) - 1.0) < 1e-9
    assert s["tick_shares"]["heading"] > 0
    assert 0 < s["forwards_with"]["heading"] <= 1


def test_a_pushed_box_is_estimated_from_the_last_offsets():
    """While pushing, the filter's box is the robot plus the mean of the last PUSH_WINDOW_TICKS box offsets."""
    lf = LandmarkFilter(2.0, 5.0)
    offsets = [(15.0 + d, 0.0) for d in (9.0, 6.0, 1.0, -1.0, 0.5, -0.5, 0.0)]
    for t, (ox, oy) in enumerate(offsets):
        rx = float(t)
        state = features_one(rx, 0.0, 0.0, rx + ox, oy, 100.0, 0.0)
        lf.update(state, rx, 0.0, 0.0, box_static=False)
    last = offsets[-PUSH_WINDOW_TICKS:]
    bx, by = lf.box(state, rx, 0.0, 0.0)
    assert bx == pytest.approx(rx + sum(o[0] for o in last) / len(last)) and by == pytest.approx(0.0, abs=1e-9)
    lf.update(state, rx, 0.0, 0.0, box_static=True)  # at rest again: the resting average, the window gone
    assert not lf.push and lf.box(state, rx, 0.0, 0.0) == pytest.approx((rx + 15.0, 0.0))


# --------------------------------------------------------------------------
# The behaviour-faithful levers: the plan decides more, the executor corrects nothing
# --------------------------------------------------------------------------

FAITHFUL_LEVERS = {"redecide_ticks": 3, "redecide_in": "any", "forward_end": "bearing", "turn_end": "bearing"}


@pytest.mark.parametrize("rung, over", [("behaviour_faithful", FAITHFUL_LEVERS), ("behaviour_faithful_redecide", {})])
def test_the_faithful_levers_correct_nothing_and_count_re_decisions_as_decisions(small_plan, starts, rung, over):
    """With the levers on, no step goes to a correction, turns stay in place (an interrupted forward brakes as a
    forward), every decision is the plan's, and re-decisions are counted as decisions."""
    m = _run(small_plan, starts, rung, **over)
    base = _run(small_plan, starts, "behaviour_faithful")
    assert (m[[f"ticks_{k}" for k in CORRECTION_KINDS]].to_numpy() == 0).all()
    assert (m.dist_turn < 0.05 * m.robot_path_px + 1.0).all()
    assert (m.prov_plan == m.decisions).all()
    assert (m.decisions / m.ticks).mean() > (base.decisions / base.ticks).mean()
    if over.get("redecide_in") == "any":  # a decision at least every redecide_ticks control ticks
        n = over["redecide_ticks"]
        assert (m.decisions * n >= m.ticks - n).all()


def test_bearing_reached_and_detour_waypoint():
    # along +x from the origin, box at (10, 5): seen at 45 deg left after 5 px, at 90 deg after 10 px
    assert drive_geometry.bearing_reached(0.0, 0.0, 0.0, 10.0, 5.0, math.radians(45.0)) == pytest.approx(5.0)
    assert drive_geometry.bearing_reached(0.0, 0.0, 0.0, 10.0, 5.0, math.radians(90.0)) == pytest.approx(10.0)
    assert drive_geometry.bearing_reached(0.0, 0.0, 0.0, 10.0, 5.0, math.radians(-45.0)) is None  # other side
    assert drive_geometry.bearing_reached(0.0, 0.0, 0.0, 10.0, 5.0, math.radians(20.0)) is None  # already passed
    assert drive_geometry.detour_waypoint(0.0, 0.0, 20.0, 0.0, 10.0, 30.0, 5.0) is None  # straight is clear
    wx, wy = drive_geometry.detour_waypoint(0.0, 0.0, 40.0, 0.0, 20.0, 1.0, 5.0)
    assert wy < 0 and drive_geometry.seg_point_distance(0.0, 0.0, wx, wy, 20.0, 1.0) >= 5.0


@pytest.mark.parametrize("bad", [{"redecide_ticks": -1}, {"redecide_ticks": 1.5}, {"forward_end": "box"},
                                 {"turn_end": "exact"}])
def test_the_faithful_levers_reject_bad_values(bad):
    with pytest.raises(ValueError):
        ExecutionParams(**bad)
