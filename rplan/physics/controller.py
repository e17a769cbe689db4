"""Execution semantics: how the physics controller runs a lattice plan.

The plan (a BM tree of DBMs whose perception filters hold *lattice* states,
see :mod:`rplan.plan.context_policy`) was built in the lattice world of
:mod:`rplan.lattice.world`: a decision is taken at a lattice state, its behaviour is
one lattice transition (``turn_left``/``turn_right``: the heading index
``k -> k +- 1``; ``forward``: one step to the next lattice point, pushing a
box that stands there one step further), then the next decision follows.
Replaying such a plan in rigid-body physics tick by tick chatters (a turn
that is 20 deg under way is a state no filter holds) and drifts (20 px steps
against a 15 px contact distance, diagonal steps that clip the box). This
module makes physics execute the lattice semantics instead; it is used by
:class:`rplan.physics.env.BoxPushEnv` when
:attr:`rplan.physics.params.ExecutionParams.decides_per_behaviour`
(``execution = "lattice"``, the default). The parameters are
:class:`rplan.physics.params.ExecutionParams` (plus the body's speeds and
geometry), read through the ``executor`` and ``body`` groups of
:class:`rplan.physics.params.PhysicsParams`.

Perception (:class:`LatticePerception`, ``perception = "lattice"``)
    The perceived 6-D state is relative, so every configuration is a lattice
    configuration of *some* lattice: take the lattice with its origin at the
    goal, spacing ``c`` and rotation ``phi`` such that the box is a lattice
    point too (the integer offset ``(i, j)`` nearest the box-goal vector in
    cells, preferring small ``|phi|`` and ``c`` near the plan's cell, with
    ``c`` in ``[cell_min_frac, cell_max_frac] * cell_px`` (the plan's cell, ``params.plan.cell_px``); below
    ``cell_min_frac`` cells the box is one small lattice step, of at least a
    quarter cell, from the goal). The robot snaps to the nearest lattice
    point (never the box's) and heading
    ``k = round((theta - phi) / 45 deg)``, and the policy gets the lattice
    state of that configuration in plan units (``cell_px`` per
    cell). On the paper's lattice this is the identity (``phi = 0``,
    ``c = 20``). The frame is kept while box and goal still fit it within
    ``frame_tolerance_px`` (no flicker as the box moves along lattice lines);
    a kick or drift re-anchors it. Objects beyond the plan's range (its
    filters hold robot-box and box-goal distances up to ~150 px) are
    perceived at the range limit in their true direction
    (``range_robot_box_px``, ``range_box_goal_px``; the robot's *motion*
    always uses its real pose). With sensor noise, :class:`LandmarkFilter`
    averages the measurements of the static goal (whole episode) and of the
    box (since the last decision, not while pushing) in the world frame given
    by the robot's odometry (``landmark_filter``).

Decisions
    The policy is asked only when the previous behaviour has completed (at
    the next control tick), never in the middle of one: no chattering. Two
    guards use the plan's own alternatives: ``no_reversal`` ("forward"):
    a turn that would undo the turn just completed (left right after right,
    a certain 2-cycle for a memoryless plan) becomes ``forward``;
    ``blocked_alternative``: when a behaviour could not complete (a wall
    stopped it: the lattice's "not applicable") and the plan asks for it
    again, the nearest filter of a *different* behaviour is taken instead.
    :func:`decide` applies both to an agent's :class:`Decision` and names
    the rule that set the executed behaviour (its *provenance*).

Execution (:class:`Executor`): phases tracked at every physics step with
odometry, velocity-limited (``v``, ``omega_deg``) and braking to land
exactly on the target.
    * ``turn_left`` / ``turn_right``: rotate to lattice heading ``k +- 1``.
    * ``forward``, no box on the next lattice point: drive to that point
      (turning to face it first when the robot is off its lattice line, then
      back to the lattice heading; ``heading_correction``), backwards to a
      point behind (``reverse_drive``); with ``detour`` (default) it goes round
      a box the straight path would clip (a diagonal step past a box on a
      side-adjacent point: the lattice leaves that box where it is).
    * ``forward`` with the box on the next lattice point (a push): get to
      the robot's lattice point behind the box (``get_behind``), face the
      lattice heading (``heading_correction``), drive along it until the
      *box centre* reaches its next lattice point (the first push of a run
      must first close the 5 px face
      / 10 px corner gap between the lattice's 20 px adjacency and contact),
      then back off to the robot's own lattice point before the next
      behaviour that is not a straight continuation of the push
      (``push_backoff = "lazy"``): every behaviour starts where the lattice
      puts the robot (the decision itself already sees the lattice state: in
      contact, the robot snaps to that lattice point).
    * A phase that overruns ``phase_timeout_factor`` times its nominal
      duration is blocked: the behaviour ends there.
    * Each phase carries its motion kind (the named primitive or the
      correction it is, :mod:`rplan.physics.motion`); with every correction
      off a forward drives straight along the heading to the target's
      projection on it, a push pushes straight from where the robot is.

What the executor reads: the robot's own pose (odometry) and the box *as
perceived* (:meth:`Executor.see_box`, each tick: the perceived state's box,
the landmark filter's estimate under noise), never the box body. A detour
keeps clear of the box's circumscribed disc (its orientation is not
perceived); a push ends when the perceived box, carried on with the robot's
advance since it was perceived, is on its target.
"""

from __future__ import annotations

import math

from rplan.lattice.world import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from rplan.physics.drive_geometry import detour_waypoint, forward_end, turn_end
from rplan.physics.motion import BACKOFF, DETOUR, FORWARD_MOTION, GET_BEHIND, HEADING, IDLE, PUSH_MOTION, REVERSE, TURN_MOTION
from rplan.physics.perception import STEP_DI, STEP_DJ, TWO_PI, LatticeView
from rplan.physics.phases import BACK, DRIVE, MOVE, PUSH, TURN, brake_phase, turn_phase
from rplan.physics.stepper import BodyIO



class Executor:
    """Runs one behaviour as the lattice transition it stands for.

    ``start(b, view)`` turns the behaviour into phases, each tagged with its
    motion kind (:mod:`rplan.physics.motion`); ``command()`` sets the control
    body's velocities before each physics step (``motion_kind``: the kind it
    commanded); ``update()`` counts after it and ends a phase that overruns
    (``blocked``). ``active`` is True while phases remain. The executor never
    sees the box body: ``see_box`` gives it the box as perceived each tick.
    Counters: ``primitives``, ``blocked_count``, ``detours``.
    """

    def __init__(self, params, robot, control) -> None:
        self.p = params
        self.robot, self.control = robot, control
        self._rio, self._cio = BodyIO(robot), BodyIO(control)
        self.v = params.body.v
        self.omega = math.radians(params.body.omega_deg)
        self.dt = params.body.dt
        self.box_radius = 0.5 * math.sqrt(2.0) * params.body.box_side  # the box's orientation is not perceived
        self.brake = 0.5 * params.body.robot_max_force / params.body.robot_mass  # px/s^2, half the traction limit
        self.b = STOP  # behaviour of the current / last primitive
        self.active = False
        self.phases: list = []
        self.phase = None
        self.phase_steps = 0
        self.max_steps = 0
        self.blocked = False  # the last primitive was cut short
        self.detoured = False  # the last primitive took a detour
        self.allow_detour = True
        self.pending_back: tuple[float, float] | None = None  # direction of a push not yet backed off from
        self.motion_kind = IDLE
        self.seen = (0.0, 0.0, 0.0, 0.0)  # perceived box x, y and the robot's x, y when it was perceived
        self.primitives = 0
        self.blocked_count = 0
        self.detours = 0

    def see_box(self, bx: float, by: float, rx: float, ry: float) -> None:
        """This tick's perceived box centre (world px), seen from the robot at ``(rx, ry)`` (odometry)."""
        self.seen = (bx, by, rx, ry)

    def _box_now(self, ux: float, uy: float, pos) -> tuple[float, float]:
        """The pushed box's centre now: as last perceived, moved on with the robot's advance along ``u``."""
        bx, by, rx, ry = self.seen
        adv = max(0.0, (pos.x - rx) * ux + (pos.y - ry) * uy)
        return bx + adv * ux, by + adv * uy

    # --- planning one primitive ---------------------------------------
    def _goto(self, sx: float, sy: float, a: float, tx: float, ty: float, kind: int | None = None) -> tuple[list, float]:
        """Phases from ``(sx, sy)`` heading ``a`` to ``(tx, ty)``; returns (phases, final heading).

        ``kind``: the motion kind of every phase (else forward, reverse and heading turns); a
        detour's phases are ``detour``. Without ``heading_correction`` the robot drives along its
        heading to the target's projection on it; without ``reverse_drive`` never backwards.
        """
        e = self.p.executor
        out: list = []
        if math.hypot(tx - sx, ty - sy) < e.position_tolerance_px:
            return out, a
        ux, uy = math.cos(a), math.sin(a)
        along = (tx - sx) * ux + (ty - sy) * uy
        lateral = abs((tx - sx) * uy - (ty - sy) * ux)
        use_detour = e.detour and self.allow_detour and not (lateral <= e.lateral_tolerance_px and along < 0)
        way = self._detour(sx, sy, tx, ty) if use_detour else None
        if way is None and (lateral <= e.lateral_tolerance_px or not e.heading_correction):
            # on the line of the heading (or no turning): straight, forward or back
            if lateral > e.lateral_tolerance_px:  # no turning: to the target's projection on the heading line
                tx, ty = sx + along * ux, sy + along * uy
                if abs(along) < e.position_tolerance_px:
                    return out, a
            if along > 0:
                out.append((DRIVE, MOVE, ux, uy, along, tx, ty, FORWARD_MOTION if kind is None else kind))
            elif e.reverse_drive:
                out.append((DRIVE, BACK, ux, uy, -along, tx, ty, REVERSE if kind is None else kind))
            return out, a
        pts = [(tx, ty)] if way is None else [way, (tx, ty)]
        if way is not None:
            self.detours += 1
            self.detoured = True
            kind = DETOUR
        cx, cy = sx, sy
        for qx, qy in pts:
            ang = math.atan2(qy - cy, qx - cx)
            t = turn_phase(a, ang, HEADING if kind is None else kind)
            if abs(t[1] - a) > 1e-9:
                out.append(t)
                a = t[1]
            out.append((DRIVE, MOVE, math.cos(ang), math.sin(ang), math.hypot(qx - cx, qy - cy), qx, qy,
                        FORWARD_MOTION if kind is None else kind))
            cx, cy = qx, qy
        return out, a

    def _detour(self, sx: float, sy: float, tx: float, ty: float):
        """A waypoint keeping the robot ``detour_clearance_px`` clear of the perceived box, or None (straight is
        clear). The box is its circumscribed disc: its orientation is not perceived."""
        p = self.p
        need = p.body.robot_radius + p.executor.detour_clearance_px + self.box_radius
        return detour_waypoint(sx, sy, tx, ty, self.seen[0], self.seen[1], need)

    def start(self, b: int, view: LatticeView) -> None:
        """Plan behaviour ``b`` from the current pose in lattice ``view``."""
        self.allow_detour = not (self.blocked and self.detoured)  # a detour that hit something: go straight
        self.detoured = False
        self.blocked = False
        self.b = b
        self.phases = []
        r = self.robot
        a = r.angle
        pos = r.position
        sx, sy = pos.x, pos.y
        vel = r.velocity  # a re-decision interrupted a forward drive: it comes to rest first
        rolling = self.active and self.p.executor.redecide_brake
        brake = brake_phase(self.phase if rolling else None, vel.x, vel.y, self.brake, sx, sy)
        if brake is not None:
            self.phases.append(brake)
            sx, sy = brake[5], brake[6]
        pend, self.pending_back = self.pending_back, None
        push = False
        if b == FORWARD:
            k = view.k
            ti, tj = view.ri + STEP_DI[k], view.rj + STEP_DJ[k]
            hk = view.heading(k)
            push = (ti, tj) == (view.bi, view.bj)
        cont = False
        if pend is not None:
            cont, sx, sy = self._back_off(pend, push, view, sx, sy)
        if b == TURN_LEFT or b == TURN_RIGHT:
            d = 1 if b == TURN_LEFT else -1
            end = turn_end(view, d, self.seen, a) if self.p.executor.turn_end == "bearing" else view.heading(view.k + d)
            self.phases.append(turn_phase(a, end, TURN_MOTION))
        elif b == FORWARD and push:
            self._plan_push(view, k, ti, tj, hk, sx, sy, a, cont)
        elif b == FORWARD:
            self._plan_move(view, ti, tj, hk, sx, sy, a)
        self.active = bool(self.phases)
        self.phase = None
        if self.active:
            self.primitives += 1
            self._next_phase()

    def _back_off(self, pend: tuple[float, float], push: bool, view: LatticeView, sx: float,
                  sy: float) -> tuple[bool, float, float]:
        """After a lazy push along ``pend``: ``(continues the push, start x, start y)``.

        A push straight on continues from where the robot is; anything else
        first backs off to the robot's lattice point (a phase, when it is
        farther than ``position_tolerance_px``).
        """
        ux, uy = pend
        cont = push and abs(math.remainder(view.heading(view.k) - math.atan2(uy, ux), TWO_PI)) < 1e-3
        if not cont:  # back off to the robot's lattice point first
            x0, y0 = view.point(view.ri, view.rj)
            d = (sx - x0) * ux + (sy - y0) * uy
            if d > self.p.executor.position_tolerance_px:
                self.phases.append((DRIVE, BACK, ux, uy, d, x0, y0, BACKOFF))
                sx, sy = sx - d * ux, sy - d * uy
        return cont, sx, sy

    def _plan_push(self, view: LatticeView, k: int, ti: int, tj: int, hk: float, sx: float, sy: float, a: float,
                   cont: bool) -> None:
        """Phases of a push: to the robot's lattice point behind the box (``get_behind``), face ``hk``
        (``heading_correction``), drive the box one step along the heading."""
        e = self.p.executor
        x0, y0 = view.point(view.ri, view.rj)
        ux, uy = math.cos(hk), math.sin(hk)
        # already on the push line behind the box (e.g. in contact after a push): push from here
        on_line = (abs((sx - x0) * uy - (sy - y0) * ux) <= e.lateral_tolerance_px
                   and (sx - x0) * ux + (sy - y0) * uy > -e.position_tolerance_px)
        if not (cont or on_line) and e.get_behind:
            ph, a = self._goto(sx, sy, a, x0, y0, GET_BEHIND)
            self.phases += ph
        if e.heading_correction:
            t = turn_phase(a, hk, HEADING)
            if abs(t[1] - a) > 1e-9:
                self.phases.append(t)
        else:
            ux, uy = math.cos(a), math.sin(a)
        btx, bty = view.point(view.bi + STEP_DI[k], view.bj + STEP_DJ[k])
        rtx, rty = view.point(ti, tj)
        self.phases.append((DRIVE, PUSH, ux, uy, math.hypot(rtx - x0, rty - y0), btx, bty, PUSH_MOTION))
        if e.push_backoff == "always":
            self.phases.append((DRIVE, BACK, ux, uy, 0.0, rtx, rty, BACKOFF))

    def _plan_move(self, view: LatticeView, ti: int, tj: int, hk: float, sx: float, sy: float, a: float) -> None:
        """Phases of a forward without a push: drive to lattice point ``(ti, tj)``, then face ``hk``; a
        straight one (no ``heading_correction``) may end elsewhere (``forward_end``,
        :func:`rplan.physics.drive_geometry.forward_end`)."""
        e = self.p.executor
        tx, ty = view.point(ti, tj)
        if not e.heading_correction and e.forward_end != "projection":
            tx, ty = forward_end(view, e.forward_end, tx, ty, hk, sx, sy, a, self.seen)
        ph, a = self._goto(sx, sy, a, tx, ty)
        self.phases += ph
        if e.heading_correction:
            t = turn_phase(a, hk, HEADING)
            if abs(t[1] - a) > 1e-9:
                self.phases.append(t)

    def _next_phase(self) -> None:
        if not self.phases:
            self.phase = None
            self.active = False
            return
        ph = self.phases.pop(0)
        self.phase = ph
        if ph[0] == TURN:
            dur = abs(ph[1] - self.robot.angle) / self.omega
        elif ph[1] == PUSH:
            dur = (ph[4] + 0.5 * self.p.plan.cell_px) / self.v  # the step plus closing the contact gap
        else:
            pos = self.robot.position
            dur = math.hypot(ph[5] - pos.x, ph[6] - pos.y) / self.v
        self.phase_steps = 0
        self.max_steps = int(math.ceil(self.p.executor.phase_timeout_factor * dur / self.dt)) + 6

    # --- running it ---------------------------------------------------
    def command(self) -> None:
        """Set the control velocities for the next physics step.

        pymunk integrates positions with the velocity solved in the previous
        step, so the coming step's move is already committed: the remaining
        distance is taken from the predicted pose, the speed is limited by
        a braking profile, and a phase ends when the pose itself is there.
        """
        c = self._cio  # the bodies' C state directly (hot: once per physics step)
        r = self._rio
        dt = self.dt
        while self.active:
            ph = self.phase
            if ph[0] == TURN:
                rem = ph[1] - r.angle()
                if abs(rem) < 1e-6:
                    self._next_phase()
                    continue
                rem_eff = rem - r.angvel() * dt
                w = min(self.omega, abs(rem_eff) / dt)
                c.set_angvel(w if rem_eff > 0 else -w)
                c.set_vel((0.0, 0.0))
                self.motion_kind = ph[2]
                return
            mode, ux, uy, tx, ty = ph[1], ph[2], ph[3], ph[5], ph[6]
            pos = r.pos()
            vel = r.vel()
            vnow = vel.x * ux + vel.y * uy
            if mode == MOVE:
                rem = (tx - pos.x) * ux + (ty - pos.y) * uy
                sign = 1.0
            elif mode == PUSH:  # until the (perceived) box centre is on its target
                bx, by = self._box_now(ux, uy, pos)
                rem = (tx - bx) * ux + (ty - by) * uy
                sign = 1.0
            else:  # reverse to the target
                rem = (pos.x - tx) * ux + (pos.y - ty) * uy
                vnow = -vnow
                sign = -1.0
            if rem <= 1e-3:
                if mode == PUSH and self.p.executor.push_backoff == "lazy":
                    self.pending_back = (ux, uy)
                self._next_phase()
                continue
            rem_eff = rem - vnow * dt
            vc = 0.0 if rem_eff <= 0.0 else min(self.v, math.sqrt(2.0 * self.brake * rem_eff), rem_eff / dt)
            c.set_vel((sign * vc * ux, sign * vc * uy))
            c.set_angvel(0.0)
            self.motion_kind = ph[7]
            return
        c.set_vel((0.0, 0.0))
        c.set_angvel(0.0)
        self.motion_kind = IDLE

    def pushing(self) -> bool:
        """A push phase is running (the box may be moving)."""
        ph = self.phase
        return bool(self.active and ph is not None and ph[0] == DRIVE and ph[1] == PUSH)

    def update(self) -> None:
        """After a physics step: count; a phase that overruns is blocked."""
        if not self.active:
            return
        self.phase_steps += 1
        if self.phase_steps >= self.max_steps:
            ph = self.phase
            if ph is not None and ph[0] == DRIVE and ph[1] == BACK:
                self._next_phase()  # cannot back off further (a wall): carry on from here
                return
            self.active = False
            self.phases = []
            self.phase = None
            self.blocked = True
            self.blocked_count += 1
