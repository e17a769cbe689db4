"""Perception of the physics scene for a lattice plan: the nearest lattice configuration in a goal-anchored
frame (:class:`LatticePerception`), the robot's own view of it, the landmark filter under sensor noise, and
the sensor noise itself (:func:`noisy_state`).

See :mod:`rplan.physics.controller` for the execution semantics these serve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rplan.lattice import world as lattice_world
from rplan.lattice.cspace import features, features_one

#: Lattice offset of one forward step for heading index k (rplan.lattice.world's, as tuples of ints:
#: the executor indexes them per tick).
STEP_DI = tuple(int(v) for v in lattice_world.STEP_DI)
STEP_DJ = tuple(int(v) for v in lattice_world.STEP_DJ)
Q = math.pi / 4.0  # one heading step, rad
TWO_PI = 2.0 * math.pi



# --------------------------------------------------------------------------
# Perception
# --------------------------------------------------------------------------


@dataclass
class LatticeView:
    """The nearest lattice configuration of a perceived state.

    The lattice has its origin at ``(ox, oy)`` (the perceived goal, world
    px), spacing ``c`` px and rotation ``phi`` (rad) from the world axes.
    ``(ri, rj)`` and ``k`` are the robot's lattice point and heading index
    (where it really is: motion targets), ``(bi, bj)`` the box's lattice
    point, ``state`` the 6-D state the policy is given (plan units).
    ``clamped`` names the distances perceived at the range limit
    (``"robot_box"``, ``"box_goal"``); ``(vi, vj)`` is the robot's perceived
    lattice point (``(ri, rj)`` unless clamped), the one ``state`` is made of.
    """

    ox: float
    oy: float
    phi: float
    c: float
    ri: int
    rj: int
    k: int
    bi: int
    bj: int
    state: np.ndarray
    clamped: tuple[str, ...] = ()
    vi: int = 0
    vj: int = 0

    def configuration(self) -> tuple[int, int, int, int, int]:
        """The perceived lattice configuration ``(vi, vj, k, bi, bj)``, goal at ``(0, 0)``: the
        robot where it is *perceived* (at the range limit when clamped), in this view's frame."""
        return (self.vi, self.vj, self.k, self.bi, self.bj)

    def point(self, i: float, j: float) -> tuple[float, float]:
        """World position of lattice point ``(i, j)``."""
        cp, sp = math.cos(self.phi), math.sin(self.phi)
        return (self.ox + self.c * (cp * i - sp * j), self.oy + self.c * (sp * i + cp * j))

    def heading(self, k: int) -> float:
        """World heading (rad, not wrapped) of lattice heading index ``k``."""
        return self.phi + k * Q


def _nearest_direction(vx: float, vy: float) -> tuple[int, int, float, float]:
    va = math.atan2(vy, vx)
    kk = int(round(va / Q)) % 8
    i, j = STEP_DI[kk], STEP_DJ[kk]
    return i, j, math.remainder(va - math.atan2(j, i), TWO_PI), math.hypot(vx, vy) / math.hypot(i, j)


class LatticePerception:
    """Perceived 6-D state -> :class:`LatticeView` (see the module docstring).

    Stateful per episode (the frame is kept while it fits): make a new one
    per episode.
    """

    def __init__(self, params) -> None:
        self.p = params
        self.cell = float(params.plan.cell_px)  # the plan's lattice cell
        self.frame: tuple[float, float] | None = None  # (phi, c)
        self.n_frames = 0  # frames chosen so far (diagnostic)

    def choose_frame(self, vx: float, vy: float) -> tuple[int, int, float, float]:
        """``(i, j, phi, c)`` for the box-goal vector ``(vx, vy)`` (world px)."""
        p = self.p
        cell = self.cell
        n = math.hypot(vx, vy)
        lo, hi = p.executor.cell_min_frac * cell, p.executor.cell_max_frac * cell
        if self.frame is not None and n >= lo and lo <= self.frame[1] <= hi:
            phi, c = self.frame
            cp, sp = math.cos(phi), math.sin(phi)
            x = (cp * vx + sp * vy) / c
            y = (-sp * vx + cp * vy) / c
            i, j = int(round(x)), int(round(y))
            if (i or j) and math.hypot(x - i, y - j) * c <= p.executor.frame_tolerance_px:
                return i, j, phi, c
        if n < lo:  # box close to the goal: one small cell along the nearest lattice direction
            i, j, phi, c = _nearest_direction(vx, vy)
            # (the box a quarter cell away at least: on the goal already, the lattice stays in range)
            best = (i, j, phi, max(n, 0.25 * cell) / math.hypot(i, j))
        else:
            va = math.atan2(vy, vx)
            rot_scale = math.radians(p.executor.frame_rot_scale_deg)
            m = int(math.ceil(n / lo)) + 1
            cx, cy = vx / cell, vy / cell
            found = None
            for i in range(int(math.floor(cx)) - m, int(math.ceil(cx)) + m + 1):
                for j in range(int(math.floor(cy)) - m, int(math.ceil(cy)) + m + 1):
                    if i == 0 and j == 0:
                        continue
                    c = n / math.hypot(i, j)
                    if not lo <= c <= hi:
                        continue
                    phi = math.remainder(va - math.atan2(j, i), TWO_PI)
                    cost = abs(phi) / rot_scale + abs(c / cell - 1.0) / p.executor.frame_scale_scale
                    if found is None or cost < found[0] - 1e-12:
                        found = (cost, i, j, phi, c)
            best = found[1:] if found is not None else _nearest_direction(vx, vy)
        i, j, phi, c = best
        if self.frame is None or abs(self.frame[0] - phi) > 1e-12 or abs(self.frame[1] - c) > 1e-12:
            self.n_frames += 1
        self.frame = (phi, c)
        return i, j, phi, c

    def view(self, state: np.ndarray, rx: float, ry: float, heading: float) -> LatticeView:
        """The lattice view of ``state`` perceived at robot pose ``(rx, ry, heading rad)``."""
        p = self.p
        d_rb, a_rb, d_rg, a_rg = float(state[0]), math.radians(state[1]), float(state[2]), math.radians(state[3])
        # box and goal, world-oriented, relative to the robot
        bx, by = d_rb * math.cos(heading + a_rb), d_rb * math.sin(heading + a_rb)
        gx, gy = d_rg * math.cos(heading + a_rg), d_rg * math.sin(heading + a_rg)
        dbg = math.hypot(gx - bx, gy - by)
        clamped: tuple[str, ...] = ()
        if dbg > p.executor.range_box_goal_px:  # a goal beyond range: at the range limit, seen from the box
            s = p.executor.range_box_goal_px / dbg
            gx, gy = bx + (gx - bx) * s, by + (gy - by) * s
            clamped = ("box_goal",)
        px, py = 0.0, 0.0  # where the robot is perceived (the state only)
        if d_rb > p.executor.range_robot_box_px:
            s = 1.0 - p.executor.range_robot_box_px / d_rb
            px, py = bx * s, by * s
            clamped = ("robot_box",) + clamped
        i, j, phi, c = self.choose_frame(bx - gx, by - gy)
        cp, sp = math.cos(phi), math.sin(phi)

        def snap(qx: float, qy: float) -> tuple[int, int]:
            x = (cp * (qx - gx) + sp * (qy - gy)) / c
            y = (-sp * (qx - gx) + cp * (qy - gy)) / c
            a, b = int(round(x)), int(round(y))
            if a == i and b == j:  # never on the box: the nearest other point
                cands = [(i + di, j + dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
                a, b = min(cands, key=lambda q: (q[0] - x) ** 2 + (q[1] - y) ** 2)
            return a, b

        ri, rj = snap(0.0, 0.0)
        vi, vj = snap(px, py) if (px or py) else (ri, rj)
        k = int(round(math.remainder(heading - phi, TWO_PI) / Q)) % 8
        cell = self.cell
        s = features(np.array([vi * cell, vj * cell]), k * 45.0, np.array([i * cell, j * cell], float),
                     np.zeros(2))
        return LatticeView(rx + gx, ry + gy, phi, c, ri, rj, k, i, j, s, clamped, vi, vj)


def robot_view(state: np.ndarray, rx: float, ry: float, heading: float, cell: float) -> LatticeView:
    """``perception = "raw"``: the raw state, with a world-aligned lattice through the robot.

    The motion targets are then one cell (one diagonal) from wherever the
    robot is, at the nearest 45 deg heading (an ablation: box and goal stay
    off this lattice in continuous configurations).
    """
    d_rb, a_rb = float(state[0]), math.radians(state[1])
    bx, by = d_rb * math.cos(heading + a_rb), d_rb * math.sin(heading + a_rb)
    k = int(round(math.remainder(heading, TWO_PI) / Q)) % 8
    return LatticeView(rx, ry, 0.0, cell, 0, 0, k, int(round(bx / cell)), int(round(by / cell)),
                       np.asarray(state, float))


class LandmarkFilter:
    """Averages noisy polar measurements of box and goal in the world frame.

    The robot knows its own pose (odometry; the noise model perturbs only its
    measurements of box and goal). Each measurement becomes a world position
    weighted by ``1 / (sd**2 + (d * sa)**2)``. The goal is static: its
    estimate averages every measurement of the episode. The box moves when
    pushed or kicked: its estimate averages the measurements since the last
    decision that were taken while no push was running (at least the current
    one), so a kick is forgotten at the next decision.
    """

    def __init__(self, sd: float, sa_deg: float) -> None:
        self.sd2 = float(sd) ** 2
        self.sa = math.radians(sa_deg)
        self.g = [0.0, 0.0, 0.0]  # weighted sums x, y, total weight
        self.b = [0.0, 0.0, 0.0]

    def _add(self, acc: list, x: float, y: float, d: float) -> None:
        w = 1.0 / (self.sd2 + (d * self.sa) ** 2 + 1e-12)
        acc[0] += w * x
        acc[1] += w * y
        acc[2] += w

    def update(self, state: np.ndarray, rx: float, ry: float, heading: float, box_static: bool) -> None:
        """Add this tick's measurement (robot pose ``rx, ry, heading`` rad)."""
        d_rb, a_rb, d_rg, a_rg = float(state[0]), math.radians(state[1]), float(state[2]), math.radians(state[3])
        self._add(self.g, rx + d_rg * math.cos(heading + a_rg), ry + d_rg * math.sin(heading + a_rg), d_rg)
        if box_static:
            self._add(self.b, rx + d_rb * math.cos(heading + a_rb), ry + d_rb * math.sin(heading + a_rb), d_rb)
        else:
            self.b = [0.0, 0.0, 0.0]

    def estimate(self, state: np.ndarray, rx: float, ry: float, heading: float) -> np.ndarray:
        """The 6-D state from the filtered positions (``state``: this tick's measurement)."""
        g, b = self.g, self.b
        if b[2] > 0.0:
            bx, by = b[0] / b[2], b[1] / b[2]
        else:
            d_rb, a_rb = float(state[0]), math.radians(state[1])
            bx, by = rx + d_rb * math.cos(heading + a_rb), ry + d_rb * math.sin(heading + a_rb)
        return features_one(rx, ry, math.degrees(heading), bx, by, g[0] / g[2], g[1] / g[2])

    def new_decision(self) -> None:
        """A decision was taken: the box estimate starts afresh."""
        self.b = [0.0, 0.0, 0.0]


def noisy_state(state: np.ndarray, rng: np.random.Generator, sd: float, sa: float) -> np.ndarray:
    """Perturb the robot's polar measurements of box and goal, re-derive the rest."""
    e = rng.standard_normal(4)
    d_rb = max(0.0, state[0] + sd * e[0])
    a_rb = math.radians(state[1] + sa * e[1])
    d_rg = max(0.0, state[2] + sd * e[2])
    a_rg = math.radians(state[3] + sa * e[3])
    box = (d_rb * math.cos(a_rb), d_rb * math.sin(a_rb))
    goal = (d_rg * math.cos(a_rg), d_rg * math.sin(a_rg))
    return features_one(0.0, 0.0, 0.0, box[0], box[1], goal[0], goal[1])
