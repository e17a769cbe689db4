"""Motion provenance: which kind of motion every physics step of an episode was spent on.

A behaviour the plan names is one motion primitive (``forward``: drive straight, ``turn``: rotate
in place, ``push``: drive the box straight); the lattice executor
(:class:`rplan.physics.controller.Executor`) may add corrections around it. Every phase it plans
carries one kind of :data:`MOTION_KINDS`:

* ``forward``, ``turn``, ``push`` -- the named primitive;
* ``heading`` -- a turn inside a forward (facing an off-line target, facing the lattice heading
  again after the drive, or before a push);
* ``reverse`` -- a straight drive backwards to a target behind the robot;
* ``get_behind`` -- the drive (and its turns) to the push point behind the box;
* ``detour`` -- the drive round a box the straight path would clip (and its turns);
* ``backoff`` -- the drive back to the robot's lattice point after a push;
* ``idle`` -- no phase commanded (a decision's tick, a stop, a tick-time behaviour not moving).

:class:`MotionLog` counts physics steps and the robot's path per kind, and per behaviour which
kinds it contained. :data:`MOTION_COLUMNS` are the per-episode columns of ``metrics.parquet``:
``ticks_<kind>`` (physics steps / steps per tick), ``dist_<kind>`` (px), ``beh_<kind>`` (the
behaviours that spent at least one step on that kind) and ``forwards`` (the forward behaviours).
"""

from __future__ import annotations

import math

from rplan.lattice.world import FORWARD

#: The motion kinds, named primitives first (the one home of these names).
MOTION_KINDS = ("forward", "turn", "push", "heading", "reverse", "get_behind", "detour", "backoff", "idle")
PRIMITIVE_KINDS = ("forward", "turn", "push")
CORRECTION_KINDS = ("heading", "reverse", "get_behind", "detour", "backoff")
(FORWARD_MOTION, TURN_MOTION, PUSH_MOTION, HEADING, REVERSE, GET_BEHIND, DETOUR, BACKOFF,
 IDLE) = range(len(MOTION_KINDS))
MOTION_STAT_PREFIXES = ("ticks", "dist", "beh")
#: The per-episode motion columns, ``<prefix>_<kind>``, and the forward behaviours begun.
MOTION_COLUMNS = tuple(f"{p}_{k}" for p in MOTION_STAT_PREFIXES for k in MOTION_KINDS) + ("forwards",)


class MotionLog:
    """Steps and path per motion kind over an episode, and the kinds each behaviour contained.

    ``step(kind, x, y)`` after each physics step (the robot's odometry position then);
    ``begin(behaviour)`` when a behaviour starts. ``behaviours``: one ``(behaviour, steps per kind)``
    per behaviour begun.
    """

    def __init__(self, x: float, y: float, steps_per_tick: int) -> None:
        n = len(MOTION_KINDS)
        self.steps = [0] * n
        self.dist = [0.0] * n
        self.beh = [0] * n
        self.spt = steps_per_tick
        self.x, self.y = x, y
        self.behaviours: list[tuple[int, list[int]]] = []
        self.forwards = 0
        self._cur: list[int] | None = None

    def begin(self, behaviour: int) -> None:
        """A new behaviour starts: the previous one's kinds are counted."""
        self._close()
        self.forwards += behaviour == FORWARD
        self._cur = [0] * len(MOTION_KINDS)
        self.behaviours.append((int(behaviour), self._cur))

    def _close(self) -> None:
        if self._cur is not None:
            for i, s in enumerate(self._cur):
                if s:
                    self.beh[i] += 1
            self._cur = None

    def step(self, kind: int, x: float, y: float) -> None:
        """One physics step spent on ``kind``; the robot is now at ``(x, y)``."""
        self.steps[kind] += 1
        self.dist[kind] += math.hypot(x - self.x, y - self.y)
        self.x, self.y = x, y
        if self._cur is not None:
            self._cur[kind] += 1

    def stats(self) -> dict[str, float | int]:
        """The :data:`MOTION_COLUMNS` of the episode so far."""
        beh = list(self.beh)
        if self._cur is not None:
            beh = [b + (1 if s else 0) for b, s in zip(beh, self._cur)]
        out: dict[str, float | int] = {}
        for i, k in enumerate(MOTION_KINDS):
            out[f"ticks_{k}"] = self.steps[i] / self.spt
            out[f"dist_{k}"] = self.dist[i]
            out[f"beh_{k}"] = beh[i]
        out["forwards"] = self.forwards
        return out
