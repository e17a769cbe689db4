"""The tick engine of one ``rplan/BoxPush-v0`` episode (:class:`Episode`).

One episode's pymunk world (:func:`rplan.physics.bodies.build_world`), its
lattice executor and perception (:mod:`rplan.physics.controller`,
:mod:`rplan.physics.perception`) and its counters, advanced tick by tick:
observe, (decide), act, then one control period of physics steps. The
termination rules are those of :mod:`rplan.physics.bodies`;
:class:`rplan.physics.env.BoxPushEnv` asks the agent at each decision.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from rplan.lattice.cspace import STATE_COLUMNS, features_one, wrap_deg
from rplan.lattice.world import FORWARD, TURN_LEFT, TURN_RIGHT
from rplan.physics.bodies import VALID_CODES, EpisodeConfig, build_world
from rplan.physics.controller import Executor
from rplan.physics.decisions import PROVENANCES, agent_provenance, decide
from rplan.physics.motion import FORWARD_MOTION, IDLE, TURN_MOTION, MotionLog
from rplan.physics.params import PhysicsParams
from rplan.physics.perception import (
    LandmarkFilter,
    LatticePerception,
    box_seen,
    noisy_state,
    robot_view,
)
from rplan.physics.stepper import BodyIO, stepper
from rplan.physics.targets import forward_start, target_view, turn_index


class Episode:
    """One episode's world, controller and counters, advanced tick by tick."""

    def __init__(self, config: EpisodeConfig, params: PhysicsParams, rng: np.random.Generator | None,
                 record: bool = False) -> None:
        config.validate(params)
        p = self.params = params
        self.config = config
        self.sd = p.limits.noise_dist_px if config.noise_dist_px is None else config.noise_dist_px
        self.sa = p.limits.noise_angle_deg if config.noise_angle_deg is None else config.noise_angle_deg
        self.noisy = self.sd > 0 or self.sa > 0
        if self.noisy and rng is None:
            raise ValueError("Episode: sensor noise is on but no rng was given")
        self.rng = rng
        self.world = w = build_world(config, p)
        e = p.executor
        self.ex = Executor(p, w.robot, w.control) if e.decides_per_behaviour else None
        self.perc = LatticePerception(p) if e.perceives_lattice else None
        self.lf = LandmarkFilter(self.sd, self.sa) if (self.noisy and e.filters_landmarks) else None
        self.record = record
        self._limits(config, p)
        self.rx, self.ry, self.bx, self.by = config.robot_x, config.robot_y, config.box_x, config.box_y
        d0 = self.d0 = math.hypot(self.bx - config.goal_x, self.by - config.goal_y)
        self.best2 = d0 * d0
        self.d_rb0 = math.hypot(self.bx - self.rx, self.by - self.ry)
        self.best_bg_prog, self.best_rb_prog, self.last_prog_tick = d0, self.d_rb0, 0
        self.robot_path = self.box_path = 0.0
        self.motion = MotionLog(self.rx, self.ry, self.spt)
        self.switches = self.decisions = self.stop_run = self.step_i = self.tick = self.untargeted = 0
        self.since_decision = 0  # control ticks since the last decision
        self.prev_b: int | None = None
        self.b, self.requested, self.provenance = -1, None, None
        self.provenance_counts = dict.fromkeys(PROVENANCES, 0)
        self.info: Mapping[str, Any] | None = None
        self.view = self.running_view = None
        self.heading, self.state, self.obs = config.heading_deg, None, None
        self.kicked = self.over = False
        self.failure = ""
        self.success = d0 * d0 <= self.tau2  # already on the goal: success at t = 0
        self.success_step = 0 if self.success else -1
        self.rows: list[tuple] = []

    def _limits(self, config: EpisodeConfig, p: PhysicsParams) -> None:
        self.dt, self.spt, self.omega = p.body.dt, p.body.steps_per_tick, math.radians(p.body.omega_deg)
        self.tau2 = p.limits.tau * p.limits.tau
        wm = p.body.wall_margin_px + 1.0  # tunnelling: a centre 1 px beyond the walls' inner faces
        xmin, ymin, xmax, ymax = config.arena
        self.walls_box = (xmin - wm, ymin - wm, xmax + wm, ymax + wm)
        self.max_ticks = int(math.ceil(p.limits.time_limit_s * p.body.control_hz - 1e-9))
        self.no_prog_ticks = p.limits.no_progress_s * p.body.control_hz
        self.stop_ticks = int(round(p.limits.stop_s * p.body.control_hz))
        self.kick_step = None
        if config.kick_t_s is not None:
            self.kick_step = max(0, int(math.ceil(config.kick_t_s / p.body.dt - 1e-9)))

    # --- one tick: observe, (decide), act ----------------------------------
    def advance(self) -> None:
        """Run ticks until a decision is due or the episode is over."""
        while self._tick_start():
            if self._perceive():
                return
            self._tick_end(False)

    def _tick_start(self) -> bool:
        """Path lengths and termination at the tick; False when the episode is over."""
        rpos, bpos = self.world.robot.position, self.world.box.position
        rx, ry, bx, by = rpos.x, rpos.y, bpos.x, bpos.y
        self.robot_path += math.hypot(rx - self.rx, ry - self.ry)
        self.box_path += math.hypot(bx - self.bx, by - self.by)
        self.rx, self.ry, self.bx, self.by = rx, ry, bx, by
        self.failure = "" if self.success else self._failure(rx, ry, bx, by)
        self.over = self.success or bool(self.failure)
        return not self.over

    def _failure(self, rx: float, ry: float, bx: float, by: float) -> str:
        p, c = self.params, self.config
        wxmin, wymin, wxmax, wymax = self.walls_box
        if not (wxmin <= rx <= wxmax and wymin <= ry <= wymax and wxmin <= bx <= wxmax and wymin <= by <= wymax):
            return "left_arena"
        d_rb = math.hypot(bx - rx, by - ry)
        if d_rb > self.d_rb0 + p.limits.lost_box_margin:
            return "lost_box"
        d_bg = math.hypot(bx - c.goal_x, by - c.goal_y)
        if d_bg < self.best_bg_prog - p.limits.progress_eps:
            self.best_bg_prog, self.last_prog_tick = d_bg, self.tick
        if d_rb < self.best_rb_prog - p.limits.progress_eps:
            self.best_rb_prog, self.last_prog_tick = d_rb, self.tick
        if self.stop_run >= self.stop_ticks:
            return "stopped"
        if self.tick - self.last_prog_tick >= self.no_prog_ticks:
            return "no_progress"
        if self.tick >= self.max_ticks:
            return "timeout"
        return ""

    def _perceive(self) -> bool:
        """This tick's perceived state; True (and ``obs`` set) when a decision is due."""
        theta = self.world.robot.angle
        self.heading = math.degrees(theta)
        c = self.config
        state = features_one(self.rx, self.ry, self.heading, self.bx, self.by, c.goal_x, c.goal_y)
        if self.noisy:
            state = noisy_state(state, self.rng, self.sd, self.sa)  # type: ignore[arg-type]
        self.state = state
        ex, lf = self.ex, self.lf
        if lf is not None:
            lf.update(state, self.rx, self.ry, theta, box_static=not ex.pushing())
        if ex is None:
            self.obs = state
            return True
        bx, by = lf.box(state, self.rx, self.ry, theta) if lf is not None else box_seen(state, self.rx, self.ry, theta)
        ex.see_box(bx, by, self.rx, self.ry)
        n = self.params.executor.redecide_ticks
        due = n and self.since_decision >= n and (self.b == FORWARD or self.params.executor.redecide_in == "any")
        if ex.active and not due:  # a behaviour runs, no re-decision due
            return False
        if lf is not None:
            state = lf.estimate(state, self.rx, self.ry, theta)
            lf.new_decision()
        if self.perc is not None:
            self.view = self.perc.view(state, self.rx, self.ry, theta)
        else:
            self.view = robot_view(state, self.rx, self.ry, theta, self.params.plan.cell_px)
        self.obs = self.view.state
        return True

    def act(self, action: int) -> None:
        """Take the due decision (``action``: a behaviour code or a Decision), then run the tick. A
        re-decision (``redecide_ticks``) naming the running behaviour lets it run on."""
        b = int(action)
        if b not in VALID_CODES:
            raise ValueError(f"policy returned behaviour {b!r}; valid codes are {sorted(VALID_CODES)}")
        self.decisions += 1
        self.since_decision = 0
        self.requested = b
        if self.ex is None:
            self.motion.begin(b)
            self.b, self.info, self.provenance = b, getattr(action, "info", None), agent_provenance(action)
        else:
            executed, info, provenance = decide(action, self.params, self.ex, self.view)
            if self.ex.active and executed == self.ex.b:  # runs on, in its own frame
                self.info, self.provenance, self.view = info, provenance, self.running_view
            else:
                self.motion.begin(b)
                self.b, self.info, self.provenance = executed, info, provenance
                self.view = self.running_view = self._behaviour_view(self.b, self.info)
                self.ex.start(self.b, self.view)
        self.provenance_counts[self.provenance] += 1
        self._tick_end(True)

    def _behaviour_view(self, b: int, info: Mapping[str, Any] | None):
        """The lattice frame behaviour ``b`` runs in: the perceived one, or (``target_frame =
        "prototype"``) the winning filter state ``info["target"]`` laid on the perceived scene
        (:mod:`rplan.physics.targets`); the perceived one when there is no lattice target."""
        e = self.params.executor
        target = info.get("target") if (e.target_frame == "prototype" and info) else None
        if target is None:
            return self.view
        theta = self.world.robot.angle
        pe = self.params.plan
        view = target_view(np.asarray(target, float), self.view.state, self.rx, self.ry, theta, pe.cell_px,
                           pe.box_weight)
        if view is None:
            self.untargeted += 1
            return self.view
        if b == TURN_LEFT or b == TURN_RIGHT:
            view.k = turn_index(view, theta, 1 if b == TURN_LEFT else -1, pe.min_turn_deg)
        elif b == FORWARD:
            view.ri, view.rj = view.vi, view.vj = forward_start(view, self.rx, self.ry, pe.min_forward_px)
        return view

    def _tick_end(self, decided: bool) -> None:
        b = self.b
        if self.prev_b is not None and b != self.prev_b:
            self.switches += 1
        self.prev_b = b
        self.stop_run = self.stop_run + 1 if b == -1 else 0
        if self.record:
            self.rows.append(self._row(decided))
        self._physics()
        self.tick += 1
        self.since_decision += 1

    def _row(self, decided: bool) -> tuple:
        """This tick's trace row, in :data:`rplan.physics.bodies.TRACE_COLUMNS` order."""
        bvel = self.world.box.velocity
        inf = self.info or {}
        dist = inf.get("distance")
        v = self.view
        lat = ((float(v.ri), float(v.rj), float(v.k), float(v.bi), float(v.bj), float(v.c),
                float(math.degrees(v.phi))) if v is not None else (np.nan,) * 7)
        return (self.step_i * self.params.body.dt, self.rx, self.ry, float(wrap_deg(self.heading)), self.bx, self.by,
                bvel.x, bvel.y, *(float(self.state[j]) for j in range(len(STATE_COLUMNS))), self.b,
                inf.get("sbm"), inf.get("dbm"), np.nan if dist is None else float(dist), decided, *lat)

    def _physics(self) -> None:
        """One control period of physics steps (success checked after each; hot: locals)."""
        p, w, ex, b = self.params, self.world, self.ex, self.b
        control, robot, box, step = w.control, w.robot, w.box, stepper(w.space)
        box_pos, robot_pos, log = BodyIO(box).pos, BodyIO(robot).pos, self.motion
        tick_kind = FORWARD_MOTION if b == FORWARD else (TURN_MOTION if b in (TURN_LEFT, TURN_RIGHT) else IDLE)
        if ex is None:
            omega = self.omega
            control.angular_velocity = omega if b == TURN_LEFT else (-omega if b == TURN_RIGHT else 0.0)
            if b != FORWARD:
                control.velocity = (0.0, 0.0)
        gx, gy, dt, tau2, kick_step = self.config.goal_x, self.config.goal_y, self.dt, self.tau2, self.kick_step
        v = p.body.v
        step_i, best2 = self.step_i, self.best2
        for _ in range(self.spt):
            if kick_step is not None and not self.kicked and step_i >= kick_step:
                box.apply_impulse_at_world_point(self.config.kick_impulse, box.position)
                self.kicked = True
            if ex is not None:
                ex.command()
            elif b == FORWARD:
                rv = robot.rotation_vector
                control.velocity = (v * rv.x, v * rv.y)
            step(dt)
            if ex is not None:
                ex.update()
            rp = robot_pos()
            log.step(tick_kind if ex is None else ex.motion_kind, rp.x, rp.y)
            step_i += 1
            pos = box_pos()
            ex_, ey_ = pos.x - gx, pos.y - gy
            e2 = ex_ * ex_ + ey_ * ey_
            if e2 < best2:
                best2 = e2
            if e2 <= tau2:
                self.success, self.success_step = True, step_i
                break
        self.step_i, self.best2 = step_i, best2

    def stats(self) -> dict[str, Any]:
        """The :class:`rplan.physics.bodies.EpisodeResult` fields (no trace)."""
        c = self.config
        return {"success": bool(self.success), "failure": self.failure,
                "time_s": float((self.success_step if self.success else self.step_i) * self.params.body.dt),
                "final_distance": float(math.hypot(self.bx - c.goal_x, self.by - c.goal_y)),
                "best_distance": float(math.sqrt(self.best2)), "initial_distance": float(self.d0),
                "robot_path_px": float(self.robot_path), "box_path_px": float(self.box_path),
                "switches": int(self.switches), "ticks": int(self.tick), "kicked": bool(self.kicked),
                "decisions": int(self.decisions),
                "blocked": int(self.ex.blocked_count) if self.ex is not None else 0,
                **{f"prov_{k}": int(n) for k, n in self.provenance_counts.items()},
                "motion": self.motion.stats()}
