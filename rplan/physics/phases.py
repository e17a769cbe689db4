"""The phases a behaviour is run as (:class:`rplan.physics.controller.Executor`): tuples, cheap to read per
physics step.

* turn: ``(TURN, target heading rad (unwrapped), motion kind)``;
* drive: ``(DRIVE, mode, ux, uy, nominal length px, target x, target y, motion kind)``, ``mode`` one of
  ``MOVE`` (to the target point along ``u``), ``PUSH`` (until the perceived box centre is on the target
  point), ``BACK`` (backwards along ``-u`` to the target point).

The motion kinds are :mod:`rplan.physics.motion`'s.
"""

from __future__ import annotations

import math

from rplan.physics.perception import TWO_PI

# phase kinds and drive modes
TURN, DRIVE = 0, 1
MOVE, PUSH, BACK = 0, 1, 2


def turn_phase(a_from: float, target: float, kind: int) -> tuple:
    """A turn from heading ``a_from`` to ``target`` (rad) the short way round."""
    return (TURN, a_from + math.remainder(target - a_from, TWO_PI), kind)


def brake_phase(ph: tuple | None, vx: float, vy: float, brake: float, sx: float, sy: float) -> tuple | None:
    """A drive of ``ph``'s own motion kind from ``(sx, sy)`` along it that brakes the robot (velocity
    ``(vx, vy)``, deceleration ``brake`` px/s^2) to rest; ``None`` when ``ph`` is no forward drive or the
    robot is not moving along it."""
    if ph is None or ph[0] != DRIVE or ph[1] == BACK:
        return None
    ux, uy = ph[2], ph[3]
    vnow = vx * ux + vy * uy
    if vnow <= 1e-6:
        return None
    d = vnow * vnow / (2.0 * brake)
    return (DRIVE, MOVE, ux, uy, d, sx + d * ux, sy + d * uy, ph[7])
