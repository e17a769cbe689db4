"""A pymunk ``Space.step`` without its per-call Python bookkeeping, where that bookkeeping has nothing to do.

``pymunk.Space.step`` wraps ``cpSpaceStep`` in Python: it checks newly added bodies, flags the
space locked, then adds and removes what collision callbacks queued and runs post-step
callbacks. An episode's space has no collision handlers or post-step callbacks and changes no
bodies while it runs, so after its first step all of that is empty work, about a fifth of an
episode's time at 3,600 steps. :func:`stepper` returns a function that calls ``cpSpaceStep``
directly while that holds (the same C call with the same arguments: identical results) and
``Space.step`` otherwise. It reads pymunk's private attributes; if they are not there (another
pymunk version), it returns ``Space.step``.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import pymunk

_lib = getattr(getattr(pymunk, "_chipmunk", None), "lib", None)
_PENDING = ("_bodies_to_check", "_add_later", "_remove_later", "_post_step_callbacks")


def _idle(space: pymunk.Space) -> bool:
    """Nothing for the Python wrapper to do around the next step (and nothing that could queue any)."""
    try:
        if space.threaded or getattr(space, "_handlers", None):
            return False
        return not any(getattr(space, a) for a in _PENDING)
    except AttributeError:
        return False


def stepper(space: pymunk.Space) -> Callable[[float], None]:
    """``step(dt)`` for ``space``: ``cpSpaceStep`` directly while the space is idle, else ``space.step``.

    Take a new one whenever bodies, shapes, constraints or callbacks may have changed.
    """
    if _lib is None or not hasattr(space, "_space") or not _idle(space):
        return space.step
    cp, raw = _lib.cpSpaceStep, space._space

    def step(dt: float) -> None:
        cp(raw, dt)

    return step


class BodyIO:
    """One body's position, velocity, angle and angular velocity read and set by the same C calls its
    pymunk properties make, without building a ``Vec2d`` each time (``pos()`` and ``vel()`` return
    objects with ``.x`` and ``.y``). Falls back to the properties where pymunk's internals differ."""

    __slots__ = ("angle", "angvel", "pos", "set_angvel", "set_vel", "vel")

    def __init__(self, body: pymunk.Body) -> None:
        raw = getattr(body, "_body", None)
        if _lib is None or raw is None:
            self.pos, self.vel = (lambda: body.position), (lambda: body.velocity)
            self.angle, self.angvel = (lambda: body.angle), (lambda: body.angular_velocity)
            self.set_vel = lambda v: setattr(body, "velocity", v)
            self.set_angvel = lambda w: setattr(body, "angular_velocity", w)
            return
        self.pos, self.vel = partial(_lib.cpBodyGetPosition, raw), partial(_lib.cpBodyGetVelocity, raw)
        self.angle, self.angvel = partial(_lib.cpBodyGetAngle, raw), partial(_lib.cpBodyGetAngularVelocity, raw)
        self.set_vel, self.set_angvel = partial(_lib.cpBodySetVelocity, raw), partial(_lib.cpBodySetAngularVelocity, raw)
