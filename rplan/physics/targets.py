"""A behaviour's target: the chosen DBM's prototype, laid onto the perceived box and goal.

Reactive execution (``ExecutionParams.target_frame = "prototype"``) gives the
plan the raw 6-D state and runs the behaviour its nearest filter chose as a
closed loop of its own. The filter state that won (a lattice state of the
plan, :attr:`rplan.plan.filter_policy.FilterPolicy.prototypes_`) is a whole
lattice configuration: robot, heading, box and goal on lattice points. Its
behaviour is one lattice transition from there. :func:`target_view` places
that configuration in the world, on the box and the goal the robot perceives
now, by a rigid fit at the plan's own cell:

* the rotation takes the prototype's box-goal direction onto the perceived
  one; the scale stays the plan's cell (the filters' distances are in plan
  px, so the state reached must be too);
* the difference of the two box-goal distances is shared between box and
  goal: ``box_weight`` (:class:`rplan.plan.model.PlanExecution`) of it moves the lattice's goal point towards
  the box (0: the goal exact, 1: the box exact).

The executor (:class:`rplan.physics.controller.Executor`) then runs the
transition in that frame from where the robot really is: a turn rotates to
the frame's next heading in its direction (at least ``min_turn_deg``
away, so a turn always turns), a forward drives to the prototype's next
lattice point, a push drives the box to its next lattice point. Perception is
not changed: the plan decided on the raw state, and the frame only says where
its behaviour ends. A filter state that is not a lattice state (one added
online) has no configuration: the behaviour then runs in the robot's own
frame (:func:`rplan.physics.perception.robot_view`).
"""

from __future__ import annotations

import math

import numpy as np

from rplan.physics.perception import STEP_DI, STEP_DJ, LatticeView

_R45 = math.sqrt(0.5)
#: How close to a lattice point a prototype's box and goal must be (in cells) to count as one.
LATTICE_EPS = 1e-4


def lattice_configuration(target: np.ndarray, cell: float) -> tuple[int, int, int, int, int] | None:
    """``(ri, rj, k, bi, bj)`` of lattice state ``target``, goal at ``(0, 0)``; ``None`` off the lattice.

    The robot's heading index ``k`` is 0 (along a lattice axis) or 1 (a
    diagonal): the relative state fixes the configuration only up to the
    lattice's symmetries, and either representative serves the executor.
    """
    ar, ag = math.radians(float(target[1])), math.radians(float(target[3]))
    box = (float(target[0]) * math.cos(ar), float(target[0]) * math.sin(ar))
    goal = (float(target[2]) * math.cos(ag), float(target[2]) * math.sin(ag))
    for k, (c, s) in ((0, (1.0, 0.0)), (1, (_R45, _R45))):
        lb = ((c * box[0] - s * box[1]) / cell, (s * box[0] + c * box[1]) / cell)
        lg = ((c * goal[0] - s * goal[1]) / cell, (s * goal[0] + c * goal[1]) / cell)
        if all(abs(v - round(v)) < LATTICE_EPS for v in (*lb, *lg)):
            gi, gj = round(lg[0]), round(lg[1])
            bi, bj = round(lb[0]) - gi, round(lb[1]) - gj
            if bi or bj:
                return -gi, -gj, k, bi, bj
    return None


def target_view(target: np.ndarray, state: np.ndarray, rx: float, ry: float, theta: float, cell: float,
                box_weight: float) -> LatticeView | None:
    """The lattice frame of ``target`` laid onto the box and goal of the perceived ``state``.

    ``(rx, ry, theta)``: the robot's pose (odometry, rad); ``cell``: the
    plan's lattice cell in px. ``None`` when ``target`` is not a lattice state.
    """
    conf = lattice_configuration(target, cell)
    if conf is None:
        return None
    ri, rj, k, bi, bj = conf
    s = np.asarray(state, float)
    ab, ag = theta + math.radians(s[1]), theta + math.radians(s[3])
    gx, gy = rx + s[2] * math.cos(ag), ry + s[2] * math.sin(ag)
    vx, vy = rx + s[0] * math.cos(ab) - gx, ry + s[0] * math.sin(ab) - gy
    n_w = math.hypot(vx, vy)
    phi = math.atan2(vy, vx) - math.atan2(bj, bi)
    shift = box_weight * (n_w - cell * math.hypot(bi, bj))
    ux, uy = (vx / n_w, vy / n_w) if n_w > 0 else (math.cos(phi), math.sin(phi))
    return LatticeView(gx + shift * ux, gy + shift * uy, phi, cell, ri, rj, k, bi, bj, s, (), ri, rj)


def turn_index(view: LatticeView, theta: float, direction: int, min_turn_deg: float) -> int:
    """The heading index ``k`` whose turn by ``direction`` (+1 left, -1 right) ends at the frame's first
    heading at least ``min_turn_deg`` from ``theta`` (rad) that way."""
    rel = math.degrees(theta - view.phi) / 45.0
    m = math.floor(rel) if direction > 0 else math.ceil(rel)
    while direction * (45.0 * m - 45.0 * rel) < min_turn_deg:
        m += direction
    return int(m - direction)


def forward_start(view: LatticeView, rx: float, ry: float, min_forward_px: float) -> tuple[int, int]:
    """The lattice point a forward of ``view`` starts from: the prototype's robot point, moved one step on
    while the step's end lies less than ``min_forward_px`` ahead of the robot at ``(rx, ry)`` along the
    frame's heading ``k`` (twice at most), so that a forward never stands still or drives back. A step
    that reaches the box's point is a push, as on the lattice."""
    ri, rj = view.ri, view.rj
    di, dj = STEP_DI[view.k % 8], STEP_DJ[view.k % 8]
    h = view.heading(view.k)
    ux, uy = math.cos(h), math.sin(h)
    for _ in range(2):
        if (ri + di, rj + dj) == (view.bi, view.bj):
            break
        tx, ty = view.point(ri + di, rj + dj)
        if (tx - rx) * ux + (ty - ry) * uy >= min_forward_px:
            break
        ri, rj = ri + di, rj + dj
    return ri, rj
