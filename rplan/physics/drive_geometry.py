"""Plane geometry of the executor's drives (:class:`rplan.physics.controller.Executor`): where a detour
goes round the perceived box, and where a faithful forward or turn ends when the target state says so
(``ExecutionParams.forward_end`` / ``turn_end``).

Pure functions of world positions (px), headings (rad) and a behaviour's lattice view; no bodies.
"""

from __future__ import annotations

import math

from rplan.physics.perception import TWO_PI, LatticeView


def seg_point_distance(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    """Distance from point ``c`` to segment ``a``-``b``."""
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0.0 else min(1.0, max(0.0, ((cx - ax) * dx + (cy - ay) * dy) / L2))
    return math.hypot(ax + t * dx - cx, ay + t * dy - cy)


def detour_waypoint(sx: float, sy: float, tx: float, ty: float, bx: float, by: float,
                    need: float) -> tuple[float, float] | None:
    """A waypoint off the straight path from ``s`` to ``t`` that keeps both legs ``need`` px clear of the
    box centre ``b``; ``None`` when the straight path is clear, when ``t`` itself is that close to the box
    (nothing to gain), or when no waypoint within twice the path's length clears it. The waypoint lies
    on the perpendicular through the path's midpoint, on the side away from the box, 1 px steps out."""
    if seg_point_distance(sx, sy, tx, ty, bx, by) >= need:
        return None
    if math.hypot(tx - bx, ty - by) < need:
        return None
    mx, my = 0.5 * (sx + tx), 0.5 * (sy + ty)
    L = math.hypot(tx - sx, ty - sy)
    nx, ny = -(ty - sy) / L, (tx - sx) / L
    if (bx - mx) * nx + (by - my) * ny > 0:
        nx, ny = -nx, -ny
    d = 1.0
    while d <= 2.0 * L:
        wx, wy = mx + d * nx, my + d * ny
        if seg_point_distance(sx, sy, wx, wy, bx, by) >= need and seg_point_distance(wx, wy, tx, ty, bx, by) >= need:
            return wx, wy
        d += 1.0
    return None


def bearing_reached(sx: float, sy: float, a: float, bx: float, by: float, bearing: float) -> float | None:
    """How far a straight drive from ``s`` along heading ``a`` goes until the box centre ``b`` is seen at
    ``bearing`` (rad, relative to ``a``, left positive); ``None`` when no point ahead sees it there (the
    box on the other side of the line, on it, or that bearing already passed)."""
    ux, uy = math.cos(a), math.sin(a)
    along = (bx - sx) * ux + (by - sy) * uy
    lat = (by - sy) * ux - (bx - sx) * uy  # > 0: the box is on the left
    t = math.tan(bearing)
    if lat == 0.0 or (lat > 0) != (math.sin(bearing) > 0) or abs(math.sin(bearing)) < 1e-9:
        return None
    s = along - lat / t if abs(t) > 1e-12 else None
    return s if s is not None and s > 0.0 else None


def distance_reached(sx: float, sy: float, a: float, bx: float, by: float, dist: float) -> float | None:
    """How far a straight drive from ``s`` along heading ``a`` goes until the box centre ``b`` is ``dist``
    px away (the first such point ahead); ``None`` when no point ahead is."""
    ux, uy = math.cos(a), math.sin(a)
    along = (bx - sx) * ux + (by - sy) * uy
    disc = along * along - ((bx - sx) ** 2 + (by - sy) ** 2) + dist * dist
    if disc < 0.0:
        return None
    r = math.sqrt(disc)
    ahead = [s for s in (along - r, along + r) if s > 0.0]
    return min(ahead) if ahead else None


def forward_end(view: LatticeView, mode: str, tx: float, ty: float, hk: float, sx: float, sy: float, a: float,
                seen: tuple[float, ...]) -> tuple[float, float]:
    """Where a straight forward from ``s`` along ``a`` to lattice point ``(tx, ty)`` (lattice heading ``hk``)
    ends: where the perceived box ``seen[:2]`` is seen at its bearing in the target state, if before the
    target's projection (``mode = "bearing"``), or at its distance in the target state, within two lattice
    steps (``"distance"``); else the target itself (the executor drives to its projection)."""
    bx, by = view.point(view.bi, view.bj)
    ux, uy = math.cos(a), math.sin(a)
    if mode == "bearing":
        s = bearing_reached(sx, sy, a, seen[0], seen[1], math.remainder(math.atan2(by - ty, bx - tx) - hk, TWO_PI))
        s = s if s is not None and s < (tx - sx) * ux + (ty - sy) * uy else None
    else:
        s = distance_reached(sx, sy, a, seen[0], seen[1], math.hypot(bx - tx, by - ty))
        s = s if s is not None and s <= 2.0 * view.c else None
    return (tx, ty) if s is None else (sx + s * ux, sy + s * uy)


def turn_end(view: LatticeView, d: int, seen: tuple[float, ...], a: float) -> float:
    """Where a turn by ``d`` (+1 left) from heading ``a`` ends when the box's bearing says so: the heading
    that sees the perceived box ``seen`` (box x, y, robot x, y) at its bearing in the target state (the
    frame's robot point and next heading), when that is a turn that way of 1 to 90 deg; else the frame's
    next heading."""
    hk = view.heading(view.k + d)
    rx, ry = view.point(view.ri, view.rj)
    bx, by = view.point(view.bi, view.bj)
    h = math.atan2(seen[1] - seen[3], seen[0] - seen[2]) - (math.atan2(by - ry, bx - rx) - hk)
    turn = d * math.remainder(h - a, TWO_PI)
    return a + d * turn if math.radians(1.0) <= turn <= 0.5 * math.pi else hk
