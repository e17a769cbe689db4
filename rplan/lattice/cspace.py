"""The 6-D configuration space of relative relations (the paper's section 3.1).

A state is ``(d_rb, a_rb, d_rg, a_rg, d_bg, a_bg)``:

* ``d_rb, a_rb``: distance robot -> box (px) and the box's bearing relative to
  the robot's heading (degrees, counter-clockwise positive);
* ``d_rg, a_rg``: the same for the goal (bearing 0 when ``d_rg == 0``);
* ``d_bg, a_bg``: box -> goal distance (px) and ``a_bg = wrap(a_rg - a_rb)``,
  the angle between box and goal as seen from the robot.

Angles are wrapped to (-180, 180]. Everything here is vectorised over leading
axes: poses and states are ``(..., k)`` float arrays.
"""

from __future__ import annotations

import math

import numpy as np

STATE_COLUMNS: tuple[str, ...] = ("d_rb", "a_rb", "d_rg", "a_rg", "d_bg", "a_bg")
# Feature values are rounded to this many decimals so that lattice states built
# along different paths compare exactly (atan2 of lattice offsets is not exact).
FEATURE_DECIMALS = 9


def wrap_deg(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles in degrees to the half-open interval (-180, 180]."""
    a = np.asarray(a, dtype=float)
    return a - 360.0 * np.ceil((a - 180.0) / 360.0)


def relation(dx: np.ndarray, dy: np.ndarray, heading_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance and relative bearing of an offset (dx, dy) seen from a heading.

    The bearing is 0 where the distance is 0; both are rounded to
    :data:`FEATURE_DECIMALS` so that lattice values compare exactly.
    """
    d = np.hypot(dx, dy)
    a = wrap_deg(np.degrees(np.arctan2(dy, dx)) - heading_deg)
    a = np.where(d > 0, np.round(a, FEATURE_DECIMALS), 0.0)
    return np.round(d, FEATURE_DECIMALS), wrap_deg(a) + 0.0


def box_goal_angle(a_rg: np.ndarray, a_rb: np.ndarray) -> np.ndarray:
    """a_bg = wrap(a_rg - a_rb), rounded like the other features."""
    return wrap_deg(np.round(wrap_deg(a_rg - a_rb), FEATURE_DECIMALS)) + 0.0


def features(
    robot_xy: np.ndarray,
    heading_deg: np.ndarray,
    box_xy: np.ndarray,
    goal_xy: np.ndarray,
) -> np.ndarray:
    """6-D states for poses given in px and degrees.

    ``robot_xy``, ``box_xy`` and ``goal_xy`` are ``(..., 2)``; ``heading_deg``
    is ``(...)``. Returns ``(..., 6)`` in :data:`STATE_COLUMNS` order.
    """
    robot_xy = np.asarray(robot_xy, dtype=float)
    box_xy = np.asarray(box_xy, dtype=float)
    goal_xy = np.asarray(goal_xy, dtype=float)
    heading = np.asarray(heading_deg, dtype=float)
    rb = box_xy - robot_xy
    rg = goal_xy - robot_xy
    bg = goal_xy - box_xy
    d_rb, a_rb = relation(rb[..., 0], rb[..., 1], heading)
    d_rg, a_rg = relation(rg[..., 0], rg[..., 1], heading)
    d_bg = np.round(np.hypot(bg[..., 0], bg[..., 1]), FEATURE_DECIMALS)
    a_bg = box_goal_angle(a_rg, a_rb)
    return np.stack(np.broadcast_arrays(d_rb, a_rb, d_rg, a_rg, d_bg, a_bg), axis=-1) + 0.0


def subspace_distance(dd: np.ndarray, da: np.ndarray, angle_weight: float) -> np.ndarray:
    """One sub-space term of :func:`distance`: sqrt(dd^2 + (lambda * wrap(da))^2)."""
    da = (da - 360.0 * np.ceil((da - 180.0) / 360.0)) * angle_weight
    return np.sqrt(dd * dd + da * da)


def distance(s: np.ndarray, t: np.ndarray, angle_weight: float) -> np.ndarray:
    """The one distance of the project: cost, heuristic and similarity.

    ``D(s, t) = sum over the three sub-spaces of sqrt(dd**2 + (lambda*wrap(da))**2)``
    with ``lambda = angle_weight`` (px per degree). Broadcasts over leading axes.
    """
    s = np.asarray(s, dtype=float)
    t = np.asarray(t, dtype=float)
    diff = s - t  # columns alternate distance, angle
    sq = subspace_distance(diff[..., 0::2], diff[..., 1::2], angle_weight)
    return sq[..., 0] + sq[..., 1] + sq[..., 2]


def pairwise_distance(a: np.ndarray, b: np.ndarray, angle_weight: float) -> np.ndarray:
    """``(len(a), len(b))`` matrix of :func:`distance` between two state sets."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return distance(a[:, None, :], b[None, :, :], angle_weight)


def goal_state(cell: float) -> np.ndarray:
    """The paper's nominal goal state s* = (cell, 0, cell, 0, 0, 0).

    The robot stands one lattice step behind the box, which is on the goal.
    """
    return np.array([cell, 0.0, cell, 0.0, 0.0, 0.0])


def features_one(rx: float, ry: float, heading_deg: float, bx: float, by: float, gx: float, gy: float) -> np.ndarray:
    """:func:`features` for one pose, in plain floats (about 10x faster per call).

    Used by the physics controller, which asks for one state per control tick.
    Agrees with :func:`features` to rounding (tested).
    """
    def rel(dx: float, dy: float) -> tuple[float, float]:
        d = math.hypot(dx, dy)
        if d == 0.0:
            return 0.0, 0.0
        a = math.degrees(math.atan2(dy, dx)) - heading_deg
        a -= 360.0 * math.ceil((a - 180.0) / 360.0)
        return d, a

    d_rb, a_rb = rel(bx - rx, by - ry)
    d_rg, a_rg = rel(gx - rx, gy - ry)
    a_bg = a_rg - a_rb
    a_bg -= 360.0 * math.ceil((a_bg - 180.0) / 360.0)
    return np.array([d_rb, a_rb, d_rg, a_rg, math.hypot(gx - bx, gy - by), a_bg])
