"""The direct pymunk stepper and body access give exactly what pymunk's own Space.step and properties give."""

from __future__ import annotations

import pymunk

from rplan.physics.bodies import EpisodeConfig, build_world
from rplan.physics.params import PhysicsParams
from rplan.physics.stepper import BodyIO, stepper


def _world():
    w = build_world(EpisodeConfig(10.0, 10.0, 30.0, 60.0, 40.0, 100.0, 20.0), PhysicsParams())
    w.control.velocity = (40.0, 0.0)
    w.control.angular_velocity = 0.3
    return w


def _state(w):
    return [(tuple(b.position), tuple(b.velocity), b.angle, b.angular_velocity) for b in (w.robot, w.box, w.control)]


def test_direct_steps_equal_space_step_bit_for_bit():
    a, b = _world(), _world()
    dt = PhysicsParams().body.dt
    assert stepper(a.space) == a.space.step, "new bodies are checked by pymunk's own step"
    a.space.step(dt)  # the first step clears the newly added bodies' checks
    b.space.step(dt)
    fast = stepper(b.space)
    assert fast != b.space.step
    for i in range(600):
        if i == 200:  # a kick, as the robustness suite gives
            for w in (a, b):
                w.box.apply_impulse_at_world_point((150.0, -80.0), w.box.position)
        a.space.step(dt)
        fast(dt)
    assert _state(a) == _state(b)


def test_pending_work_or_callbacks_fall_back_to_space_step():
    w = _world()
    w.space.step(PhysicsParams().body.dt)
    w.space.add_post_step_callback(lambda s, k: None, "k")
    assert stepper(w.space) == w.space.step
    s = pymunk.Space(threaded=True)
    assert stepper(s) == s.step


def test_body_io_reads_and_writes_what_the_properties_do():
    w = _world()
    w.space.step(PhysicsParams().body.dt)
    io = BodyIO(w.robot)
    assert (io.pos().x, io.pos().y) == tuple(w.robot.position)
    assert (io.vel().x, io.vel().y) == tuple(w.robot.velocity)
    assert io.angle() == w.robot.angle and io.angvel() == w.robot.angular_velocity
    c = BodyIO(w.control)
    c.set_vel((12.5, -3.25))
    c.set_angvel(0.75)
    assert tuple(w.control.velocity) == (12.5, -3.25) and w.control.angular_velocity == 0.75
