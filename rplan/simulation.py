"""Physics validation world: a unicycle robot pushing a box in pymunk.

The lattice planner reasons about ideal moves (one 20 px step, one 45 degree
turn). This module replays a policy in a rigid-body world instead, so that a
plan is judged against contact, friction, inertia and bounded motor force.

Physics model (top-down, zero gravity, units px, s, mass units ``mu``)
----------------------------------------------------------------------
* **Robot**: a dynamic circle (``robot_radius``, ``robot_mass``) driven as a
  unicycle through a *kinematic control body* (the pymunk ``tank.py``
  pattern). A :class:`pymunk.PivotJoint` ties the robot's linear velocity to
  the control body's and a :class:`pymunk.GearJoint` its angular velocity,
  both with ``max_bias = 0`` (pure velocity constraints, no position
  correction) and a bounded ``max_force``: ``robot_max_force`` is the largest
  push/traction force, ``robot_max_torque`` the largest turning torque. The
  pivot also resists sideways slip up to the same force (no-slip wheels).
  Linear speed is limited to ``v``, turning to ``omega_deg``; :data:`STOP`
  (-1) holds still (see *Episode loop* for how behaviours become motion).
* **Box**: a dynamic square (``box_side``, ``box_mass``) with ground friction
  emulated by a PivotJoint and a GearJoint to the static body (``max_bias =
  0``; ``max_force`` = ``box_friction_force`` and ``box_friction_torque``):
  Coulomb-like sliding friction that stops a free box.
* **Walls**: static segments ``wall_margin_px`` outside an arena rectangle
  given per episode (the arena bounds the *centres* of robot and box, as the
  lattice world bounds lattice points: with the default 8 px = half the box
  side, a box or robot centre can stand on the arena edge). Shape friction
  ``shape_friction`` on robot, box and walls (pymunk multiplies the two
  coefficients of a contact, so the robot-box coefficient is
  ``shape_friction**2``). Elasticity 0.
* Fixed time step ``dt``, ``space.threads = 1``, the baseline contact solver
  and a fresh space per episode: the same configuration, parameters, policy
  and seed give bit-identical episodes.

Episode loop
------------
At every control tick (``control_hz``) the true poses give the 6-D state via
:func:`rplan.cspace.features_one`; optional Gaussian sensor noise perturbs
the robot's polar measurements of box and goal (``d_rb, a_rb, d_rg, a_rg``)
and ``d_bg, a_bg`` are re-derived from the noisy measurements, so the
perceived state stays geometrically consistent (this is the trace's state).
Success is checked every physics step. How the policy's behaviours are
executed is ``PhysicsParams.execution``:

``"lattice"`` (default; :mod:`rplan.controller`)
    The policy is asked only when the previous behaviour has completed, and
    each behaviour is executed as the lattice transition it stands for: a
    turn rotates exactly to the next 45 deg lattice heading, a forward drives
    to the next lattice point, a push moves the *box* to its next lattice
    point and then backs off to the robot's lattice point. With ``perception
    = "lattice"`` the policy is given the state of the nearest lattice
    configuration (a lattice anchored at the goal, scaled and rotated so that
    the box is a lattice point too; objects beyond the plan's range at the
    range limit; noisy measurements averaged). See :mod:`rplan.controller`.
``"tick"``
    The behaviour the policy returns is held for one control period
    (``steps_per_tick`` physics steps) and the policy is asked every tick:
    forward sets the control velocity to ``v`` along the robot's current
    heading every physics step, turns rotate at ``+/- omega_deg``. Plans
    built on the lattice chatter at decision boundaries this way (kept for
    hand-written reactive controllers and for comparison).

Termination (checked at control ticks, in this order; ``failure`` is ``""``
on success):

``success``      box centre within ``tau`` of the goal (checked every step).
``left_arena``   robot or box centre more than 1 px beyond the walls' inner
                 faces (walls should make this impossible; it flags
                 tunnelling).
``lost_box``     robot-box distance exceeds its initial value by more than
                 ``lost_box_margin`` (the robot wandered away; the arena walls
                 bound the distance anyway, so a multiple of the diagonal would
                 never fire).
``stopped``      the policy commanded :data:`STOP` for ``stop_s`` seconds
                 (e.g. an open-loop replay ran out of actions).
``no_progress``  for ``no_progress_s`` seconds neither the best box-goal
                 distance nor the best robot-box distance improved by more
                 than ``progress_eps`` (stuck against a wall or a corner,
                 circling aimlessly). Counting the robot's approach as
                 progress keeps long approaches from outside the map alive.
``timeout``      ``time_limit_s`` reached.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import pymunk

from rplan.controller import (
    Executor,
    LandmarkFilter,
    LatticePerception,
    alternative_behaviour,
    guard_reversal,
    robot_view,
)
from rplan.cspace import STATE_COLUMNS, features_one, wrap_deg

FORWARD = 0
TURN_LEFT = 1
TURN_RIGHT = 2
STOP = -1
BEHAVIOURS = (FORWARD, TURN_LEFT, TURN_RIGHT)
VALID_CODES = frozenset((STOP, FORWARD, TURN_LEFT, TURN_RIGHT))

FAILURE_REASONS = ("", "timeout", "no_progress", "lost_box", "left_arena", "stopped")

#: The searched world of the lattice planner: the 120 x 80 px map plus two
#: 20 px lattice steps on each side. The default arena of an episode.
DEFAULT_ARENA = (-40.0, -40.0, 160.0, 120.0)

TRACE_COLUMNS = (
    "t",
    "robot_x",
    "robot_y",
    "heading_deg",
    "box_x",
    "box_y",
    "box_vx",
    "box_vy",
    *STATE_COLUMNS,
    "behaviour",
    "sbm",
    "dbm",
    "distance",
    "decision",
    "lattice_robot_i",
    "lattice_robot_j",
    "lattice_heading",
    "lattice_box_i",
    "lattice_box_j",
    "lattice_cell_px",
    "lattice_rot_deg",
)
LATTICE_COLUMNS = TRACE_COLUMNS[-7:]


EXECUTION_MODES = ("lattice", "tick")
PERCEPTION_MODES = ("lattice", "raw")
PUSH_BACKOFF_MODES = ("lazy", "always", "none")
NO_REVERSAL_MODES = ("forward", "continue", "off")


@dataclass(frozen=True)
class PhysicsParams:
    """Physics, execution and episode parameters (px, s, degrees, mass units ``mu``).

    The scale is 1 px = 1 cm: a 14 cm robot, a 16 cm box, a 1.2 m x 0.8 m map.
    Defaults and why. Success rates quoted as lattice / unseen / outside-map
    are the default paper plan's FilterPolicy on the suites of
    ``rplan.validation`` (200 episodes each, suite rng seed 0) with that one
    parameter changed; the defaults give 100% / 100% / 98% there.

    Physics

    * ``dt = 1/60`` s, ``control_hz = 20``: 3 physics steps per tick. With
      lattice execution a decision waits for the next tick after a behaviour
      completes; 20 Hz keeps that idle time under 0.05 s per behaviour.
    * ``v = 40`` px/s, ``omega_deg = 90`` deg/s: a lattice step and a 45 deg
      turn each take 0.5 s. 20 px/s, 45 deg/s, 10 Hz (1 s each): 100% / 99.5%
      / 84% (starts outside the map need up to ~60 lattice actions and time
      out); 60 px/s: 100% / 100% / 98.5%, but heavy sensor noise (4 px /
      10 deg) 90% against 96% (fewer measurements averaged per decision).
    * ``robot_mass = 10``, ``box_mass = 2``: a small robot pushing a light box.
    * ``box_friction_force = 981`` = mu*m*g with mu = 0.5, m = 2 and
      g = 981 px/s^2; ``box_friction_torque = 6000`` ~ 0.38 * side * that force
      (the friction torque of a uniformly loaded square). A free box at 40 px/s
      stops within 0.1 s, so the box moves only while pushed, as on the
      lattice.
    * ``robot_max_force = 5000`` (~5x the box friction, about 0.5 g traction
      of a 10 mu robot): the robot reaches ``v`` within ~5 steps and pushes the
      box with margin, but cannot shove it through a wall;
      ``robot_max_torque = 5e4`` turns the robot in place within a step even
      against box contact.
    * ``shape_friction = 0.7`` on every shape (0.49 per contact).
    * ``robot_radius = 7``, ``box_side = 16`` (the issue's geometry: contact
      at 15 px centre distance face-on, 18.3 px on a corner, against the
      lattice's 20 / 28.3 px adjacency).
    * ``wall_margin_px = 8`` (half the box side): the walls' inner faces stand
      that far outside the arena rectangle, so that robot and box centres can
      stand on its edge, as lattice points stand on the lattice world's edge
      (the arena of a map start is that world). With 0 the outermost lattice
      row is out of a 7 px robot's reach: 96% / 98% / 95.5%.

    Execution (:mod:`rplan.controller`)

    * ``execution = "lattice"``: decide only when a behaviour has completed,
      execute it as its lattice transition. ``"tick"`` (the behaviour held
      for one tick, the policy asked every tick; with the old 20 px/s, 10 Hz):
      6.5% / 4.5% / 7%, nearly all ``no_progress`` (chattering).
    * ``perception = "lattice"``: the nearest lattice configuration in a
      lattice anchored at the goal with the box on a lattice point. ``"raw"``
      (the raw state, lattice steps from wherever the robot is): 76% / 42.5%
      / 39%.
    * ``lattice_cell_px = 20``: the plan's lattice step (``World.cell``).
    * ``cell_min_frac = 0.8``, ``cell_max_frac = 1.3``: the range of the
      perceived lattice's spacing, in cells (16 px still clears the 15 px
      contact distance). ``frame_rot_scale_deg = 22.5``,
      ``frame_scale_scale = 0.25``: the frame with the least
      ``|rotation| / 22.5 deg + |spacing / cell - 1| / 0.25`` is chosen.
      ``frame_tolerance_px = 3``: the frame is kept while box and goal are
      within 3 px of its lattice points.
    * ``range_robot_box_px = range_box_goal_px = 145``: the plan's filters
      hold robot-box and box-goal distances up to ~150 px; farther objects are
      perceived at 145 px in their true direction (145 > the map's 144 px
      diagonal: no start inside the map is affected). Without: outside-map
      80.5%; 120 px: 96.5%; 160 px: 80%.
    * ``landmark_filter = True``: with sensor noise, average the world-frame
      estimates of the static goal and of the resting box (robustness suite,
      2 x 50 episodes per subset: noise 2 px / 5 deg 73% -> 99%, 4 px / 10 deg
      39% -> 95%). No effect without noise.
    * ``position_tolerance_px = 0.5``: closer than this a target is reached;
      ``lateral_tolerance_px = 2``: a target within 2 px of the robot's
      heading line is driven to straight (forward or back) without turning
      (a 1 px correction otherwise costs two 90 deg turns).
    * ``push_backoff = "lazy"``: after a push the robot backs off to its
      lattice point before the next behaviour unless that continues the push
      (``"always"``: after every push, 100% / 100% / 97.5%, 7% slower;
      ``"none"``: the next behaviour starts from contact, 99% / 99% / 94.5%).
    * ``detour = True``, ``detour_clearance_px = 1``: a diagonal step past a
      box on a side-adjacent lattice point clips its corner (7 px robot,
      11.3 px half-diagonal, 14.1 px from the path); the detour via a
      waypoint 1 px clear leaves the box where the lattice says it stays.
      Off: 100% / 100% / 98.5% here (suite seeds 0-2, outside-map: 96.3%
      against 95.3% on, within noise), robustness 97.9% against 98.7%; in a
      cramped 3 x 3 map clipped boxes break lattice paths
      (``tests/test_simulation.py``).
    * ``phase_timeout_factor = 2``: a phase taking longer than twice its
      nominal time is blocked (a wall) and the behaviour ends.
    * ``no_reversal = "forward"``: a turn undoing the turn just completed
      runs as forward instead (``"continue"``: keep turning, 93.5% on
      outside-map; ``"off"``: 93.5%). No effect on lattice and unseen starts.
    * ``blocked_alternative = True``: a behaviour asked for again after it was
      blocked is replaced by the nearest filter of another behaviour
      (off: outside-map 94%).

    Episode

    * ``time_limit_s = 60``, ``tau = 5`` px (a quarter cell),
      ``no_progress_s = 15`` (longer than walking around a box, ~4 s),
      ``progress_eps = 1`` px, ``lost_box_margin = 100`` px (5 cells),
      ``stop_s = 1``.
    * ``noise_dist_px = noise_angle_deg = 0``: no sensor noise unless asked.
      A configuration may override them per episode.
    * ``iterations = 10`` solver iterations (pymunk default).

    ``no_progress_s``, ``lost_box_margin`` and the two ranges may be
    ``math.inf`` to disable them (the benchmark disables the first two).
    """

    dt: float = 1.0 / 60.0
    control_hz: float = 20.0
    robot_radius: float = 7.0
    box_side: float = 16.0
    robot_mass: float = 10.0
    box_mass: float = 2.0
    v: float = 40.0
    omega_deg: float = 90.0
    robot_max_force: float = 5000.0
    robot_max_torque: float = 5.0e4
    box_friction_force: float = 981.0
    box_friction_torque: float = 6000.0
    shape_friction: float = 0.7
    wall_thickness: float = 5.0
    wall_margin_px: float = 8.0
    time_limit_s: float = 60.0
    tau: float = 5.0
    no_progress_s: float = 15.0
    progress_eps: float = 1.0
    lost_box_margin: float = 100.0
    stop_s: float = 1.0
    noise_dist_px: float = 0.0
    noise_angle_deg: float = 0.0
    iterations: int = 10
    # execution semantics (rplan.controller)
    execution: str = "lattice"
    perception: str = "lattice"
    lattice_cell_px: float = 20.0
    cell_min_frac: float = 0.8
    cell_max_frac: float = 1.3
    frame_rot_scale_deg: float = 22.5
    frame_scale_scale: float = 0.25
    frame_tolerance_px: float = 3.0
    range_robot_box_px: float = 145.0
    range_box_goal_px: float = 145.0
    landmark_filter: bool = True
    position_tolerance_px: float = 0.5
    lateral_tolerance_px: float = 2.0
    push_backoff: str = "lazy"
    detour: bool = True
    detour_clearance_px: float = 1.0
    phase_timeout_factor: float = 2.0
    no_reversal: str = "forward"
    blocked_alternative: bool = True

    def __post_init__(self) -> None:
        positive = (
            "dt", "control_hz", "robot_radius", "box_side", "robot_mass", "box_mass",
            "v", "omega_deg", "robot_max_force", "robot_max_torque", "time_limit_s",
            "no_progress_s", "lost_box_margin", "stop_s", "wall_thickness",
            "lattice_cell_px", "cell_min_frac", "cell_max_frac", "frame_rot_scale_deg", "frame_scale_scale",
            "range_robot_box_px", "range_box_goal_px", "position_tolerance_px", "phase_timeout_factor",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"PhysicsParams.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("box_friction_force", "box_friction_torque", "shape_friction",
                     "tau", "progress_eps", "noise_dist_px", "noise_angle_deg", "wall_margin_px",
                     "frame_tolerance_px", "lateral_tolerance_px", "detour_clearance_px"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PhysicsParams.{name} must be >= 0, got {getattr(self, name)!r}")
        ratio = 1.0 / (self.control_hz * self.dt)
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                f"control period 1/control_hz must be a whole number of dt steps, got {ratio:.6g}"
            )
        if self.iterations < 1:
            raise ValueError("PhysicsParams.iterations must be >= 1")
        for name, allowed in (("execution", EXECUTION_MODES), ("perception", PERCEPTION_MODES),
                              ("push_backoff", PUSH_BACKOFF_MODES), ("no_reversal", NO_REVERSAL_MODES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"PhysicsParams.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if not self.cell_min_frac <= 1.0 <= self.cell_max_frac:
            raise ValueError("PhysicsParams: need cell_min_frac <= 1 <= cell_max_frac")

    @property
    def steps_per_tick(self) -> int:
        """Physics steps per control tick."""
        return int(round(1.0 / (self.control_hz * self.dt)))

    @property
    def control_period(self) -> float:
        return self.steps_per_tick * self.dt

    @property
    def contact_distance(self) -> float:
        """Robot-box centre distance below which the shapes may overlap."""
        return self.robot_radius + self.box_side / math.sqrt(2.0)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class EpisodeConfig:
    """One episode: start poses (px, deg CCW from +x), goal, arena, perturbations.

    ``arena = (xmin, ymin, xmax, ymax)`` is the walled rectangle; it must hold
    the robot and the box. ``box_mass_scale`` scales the box's inertia only;
    ``friction_scale`` scales its ground friction (force and torque). A kick
    applies ``kick_impulse`` (mu px/s, world frame) at the box centre at the
    first physics step with ``t >= kick_t_s``. ``noise_*`` override the
    parameters' sensor noise when not ``None``.
    """

    robot_x: float
    robot_y: float
    heading_deg: float
    box_x: float
    box_y: float
    goal_x: float
    goal_y: float
    arena: tuple[float, float, float, float] = DEFAULT_ARENA
    box_angle_deg: float = 0.0
    box_mass_scale: float = 1.0
    friction_scale: float = 1.0
    kick_t_s: float | None = None
    kick_impulse: tuple[float, float] = (0.0, 0.0)
    noise_dist_px: float | None = None
    noise_angle_deg: float | None = None

    @classmethod
    def from_mapping(cls, row: Mapping[str, Any]) -> "EpisodeConfig":
        """Build from a dict / DataFrame row using the validation column names.

        Required: ``robot_x, robot_y, heading_deg, box_x, box_y, goal_x,
        goal_y``. Optional: ``arena_xmin/ymin/xmax/ymax``, ``box_angle_deg``,
        ``box_mass_scale``, ``friction_scale``, ``kick_t_s``, ``kick_ix``,
        ``kick_iy``, ``noise_dist_px``, ``noise_angle_deg``; NaN means absent.
        """

        def opt(name: str, default: Any) -> Any:
            val = row.get(name, None) if hasattr(row, "get") else None
            if val is None:
                return default
            try:
                if pd.isna(val):
                    return default
            except (TypeError, ValueError):
                pass
            return float(val)

        arena = DEFAULT_ARENA
        if all(opt(k, None) is not None for k in ("arena_xmin", "arena_ymin", "arena_xmax", "arena_ymax")):
            arena = tuple(float(row[k]) for k in ("arena_xmin", "arena_ymin", "arena_xmax", "arena_ymax"))
        return cls(
            robot_x=float(row["robot_x"]),
            robot_y=float(row["robot_y"]),
            heading_deg=float(row["heading_deg"]),
            box_x=float(row["box_x"]),
            box_y=float(row["box_y"]),
            goal_x=float(row["goal_x"]),
            goal_y=float(row["goal_y"]),
            arena=arena,  # type: ignore[arg-type]
            box_angle_deg=opt("box_angle_deg", 0.0),
            box_mass_scale=opt("box_mass_scale", 1.0),
            friction_scale=opt("friction_scale", 1.0),
            kick_t_s=opt("kick_t_s", None),
            kick_impulse=(opt("kick_ix", 0.0), opt("kick_iy", 0.0)),
            noise_dist_px=opt("noise_dist_px", None),
            noise_angle_deg=opt("noise_angle_deg", None),
        )

    def validate(self, params: PhysicsParams) -> None:
        """Raise ``ValueError`` if the episode cannot be simulated sensibly."""
        vals = [self.robot_x, self.robot_y, self.heading_deg, self.box_x, self.box_y,
                self.goal_x, self.goal_y, *self.arena, self.box_angle_deg,
                self.box_mass_scale, self.friction_scale, *self.kick_impulse]
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"non-finite value in episode config {self}")
        xmin, ymin, xmax, ymax = self.arena
        r = params.robot_radius
        th = math.radians(self.box_angle_deg)
        h = 0.5 * params.box_side * (abs(math.cos(th)) + abs(math.sin(th)))  # half extent of the box's AABB
        if not (xmin + r <= self.robot_x <= xmax - r and ymin + r <= self.robot_y <= ymax - r):
            raise ValueError(f"robot start ({self.robot_x}, {self.robot_y}) not inside arena {self.arena}")
        if not (xmin + h <= self.box_x <= xmax - h and ymin + h <= self.box_y <= ymax - h):
            raise ValueError(f"box start ({self.box_x}, {self.box_y}) not inside arena {self.arena}")
        if math.hypot(self.box_x - self.robot_x, self.box_y - self.robot_y) < params.contact_distance:
            raise ValueError(
                f"robot and box overlap at start: centres {math.hypot(self.box_x - self.robot_x, self.box_y - self.robot_y):.3g} px "
                f"apart, need >= {params.contact_distance:.3g}"
            )
        if not (self.box_mass_scale > 0 and self.friction_scale >= 0):
            raise ValueError("box_mass_scale must be > 0 and friction_scale >= 0")
        for name in ("noise_dist_px", "noise_angle_deg"):
            val = getattr(self, name)
            if val is not None and not (val >= 0):
                raise ValueError(f"{name} must be >= 0")


@dataclass
class EpisodeResult:
    """Outcome of one episode. Distances are box centre to goal, px.

    ``switches`` counts ticks whose behaviour differs from the previous
    tick's, ``decisions`` the policy queries, ``blocked`` the behaviours a
    wall (or anything) stopped before completion (lattice execution).
    """

    success: bool
    failure: str
    time_s: float
    final_distance: float
    best_distance: float
    initial_distance: float
    robot_path_px: float
    box_path_px: float
    switches: int
    ticks: int
    kicked: bool
    decisions: int = 0
    blocked: int = 0
    trace: pd.DataFrame | None = field(default=None, repr=False)

    def to_record(self) -> dict[str, Any]:
        """The scalar fields as a dict (no trace)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "trace"}


@dataclass
class PhysicsWorld:
    """The pymunk objects of one episode (exposed for tests and debugging)."""

    space: pymunk.Space
    robot: pymunk.Body
    control: pymunk.Body
    box: pymunk.Body
    walls: list[pymunk.Segment]


def build_world(config: EpisodeConfig, params: PhysicsParams) -> PhysicsWorld:
    """A fresh pymunk space for ``config`` (see the module docstring)."""
    space = pymunk.Space()
    space.threads = 1
    space.solver_mode = pymunk.SolverMode.BASELINE
    space.gravity = (0.0, 0.0)
    space.iterations = params.iterations
    static = space.static_body

    # Walls: inner faces on the arena boundary.
    xmin, ymin, xmax, ymax = config.arena
    w = params.wall_thickness
    m = params.wall_margin_px
    xmin, ymin, xmax, ymax = xmin - m, ymin - m, xmax + m, ymax + m
    corners = [(xmin - w, ymin - w), (xmax + w, ymin - w), (xmax + w, ymax + w), (xmin - w, ymax + w)]
    walls = []
    for a, b in zip(corners, corners[1:] + corners[:1]):
        seg = pymunk.Segment(static, a, b, w)
        seg.friction = params.shape_friction
        seg.elasticity = 0.0
        walls.append(seg)
    space.add(*walls)

    # Robot and its kinematic control body.
    heading = math.radians(config.heading_deg)
    robot = pymunk.Body()
    robot.position = (config.robot_x, config.robot_y)
    robot.angle = heading
    rshape = pymunk.Circle(robot, params.robot_radius)
    rshape.mass = params.robot_mass
    rshape.friction = params.shape_friction
    rshape.elasticity = 0.0
    control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    control.position = robot.position
    control.angle = heading
    space.add(robot, rshape, control)
    pivot = pymunk.PivotJoint(control, robot, (0.0, 0.0), (0.0, 0.0))
    pivot.max_bias = 0.0
    pivot.max_force = params.robot_max_force
    gear = pymunk.GearJoint(control, robot, 0.0, 1.0)
    gear.max_bias = 0.0
    gear.max_force = params.robot_max_torque
    space.add(pivot, gear)

    # Box with ground friction.
    box = pymunk.Body()
    box.position = (config.box_x, config.box_y)
    box.angle = math.radians(config.box_angle_deg)
    bshape = pymunk.Poly.create_box(box, (params.box_side, params.box_side), 0.0)
    bshape.mass = params.box_mass * config.box_mass_scale
    bshape.friction = params.shape_friction
    bshape.elasticity = 0.0
    space.add(box, bshape)
    bpivot = pymunk.PivotJoint(static, box, (0.0, 0.0), (0.0, 0.0))
    bpivot.max_bias = 0.0
    bpivot.max_force = params.box_friction_force * config.friction_scale
    bgear = pymunk.GearJoint(static, box, 0.0, 1.0)
    bgear.max_bias = 0.0
    bgear.max_force = params.box_friction_torque * config.friction_scale
    space.add(bpivot, bgear)
    return PhysicsWorld(space=space, robot=robot, control=control, box=box, walls=walls)


class OpenLoopPolicy:
    """Replays a fixed behaviour-code sequence, ignoring perception.

    ``params`` must be the episode's parameters. With ``execution =
    "lattice"`` (``per_decision``) the policy returns one lattice behaviour
    per decision and the controller executes each exactly as for a plan (the
    same motion layer: the baseline differs only in not looking at the
    state when choosing). With ``execution = "tick"`` each lattice behaviour
    is held for the time of one lattice action: forward ``cell / v``
    seconds, a turn ``turn_deg / omega_deg`` seconds, rounded to whole
    control ticks. After the sequence the policy returns :data:`STOP` (the
    episode then ends with ``stopped`` after ``params.stop_s`` unless the
    box is on the goal).

    Tick mode only: the lattice world (:mod:`rplan.world`) moves a diagonal
    forward by ``(+-1, +-1)``, i.e. ``cell * sqrt(2)``. Pass
    ``initial_heading_deg`` (a multiple of ``turn_deg``) to replay that
    faithfully: the policy then tracks the lattice heading through the
    sequence and a forward at a diagonal heading lasts ``cell * sqrt(2) / v``
    (rounded to ticks). Without it every forward lasts ``cell / v``. The
    tick counts are ``ticks_per_forward``, ``ticks_per_diagonal``,
    ``ticks_per_turn`` and ``duration_s`` whatever the mode.
    """

    def __init__(
        self,
        behaviours: Sequence[int],
        params: PhysicsParams | None = None,
        cell: float = 20.0,
        turn_deg: float = 45.0,
        initial_heading_deg: float | None = None,
    ) -> None:
        params = params or PhysicsParams()
        codes = [int(b) for b in behaviours]
        bad = [b for b in codes if b not in BEHAVIOURS]
        if bad:
            raise ValueError(f"OpenLoopPolicy: unknown behaviour codes {sorted(set(bad))}")
        n_fwd = max(1, int(round(cell / params.v * params.control_hz)))
        n_diag = max(1, int(round(cell * math.sqrt(2.0) / params.v * params.control_hz)))
        n_turn = max(1, int(round(turn_deg / params.omega_deg * params.control_hz)))
        k = None
        if initial_heading_deg is not None:
            q = initial_heading_deg / turn_deg
            if abs(q - round(q)) > 1e-9:
                raise ValueError("OpenLoopPolicy: initial_heading_deg must be a multiple of turn_deg")
            k = int(round(q))
        schedule: list[int] = []
        index: list[int] = []
        for i, b in enumerate(codes):
            if b == FORWARD:
                n = n_diag if (k is not None and k % 2 == 1) else n_fwd
            else:
                n = n_turn
                if k is not None:
                    k += 1 if b == TURN_LEFT else -1
            schedule.extend([b] * n)
            index.extend([i] * n)
        self.behaviours = tuple(codes)
        self.ticks_per_forward = n_fwd
        self.ticks_per_diagonal = n_diag
        self.ticks_per_turn = n_turn
        self.duration_s = len(schedule) / params.control_hz
        self.per_decision = params.execution == "lattice"
        if self.per_decision:  # the executor runs one lattice action per decision
            schedule, index = list(codes), list(range(len(codes)))
        self._schedule = tuple(schedule)
        self._index = tuple(index)
        self._k = 0

    def reset(self) -> None:
        self._k = 0

    def step(self, state: np.ndarray) -> tuple[int, dict[str, Any]]:
        k = self._k
        self._k += 1
        if k < len(self._schedule):
            return self._schedule[k], {"plan_index": self._index[k]}
        return STOP, {"plan_index": len(self.behaviours)}


def _policy_mode(policy: Any) -> str:
    if callable(getattr(policy, "step", None)):
        return "step"
    if callable(getattr(policy, "predict_context", None)) and callable(getattr(policy, "init_context", None)):
        return "context"
    if callable(getattr(policy, "select", None)):
        return "select"
    if callable(getattr(policy, "predict", None)):
        return "predict"
    raise TypeError(
        f"policy {type(policy).__name__} has none of step(state), predict_context(states, ctx), "
        "select(state), predict(states)"
    )


_INFO_KEYS = ("behaviour", "sbm", "dbm", "distance")


def _as_info(info: Any) -> Mapping[str, Any]:
    """A policy's info as a mapping: dicts pass, dataclass-like objects give their attributes."""
    if info is None:
        return {}
    if isinstance(info, Mapping):
        return info
    return {k: getattr(info, k) for k in _INFO_KEYS if hasattr(info, k)}


def _noisy_state(state: np.ndarray, rng: np.random.Generator, sd: float, sa: float) -> np.ndarray:
    """Perturb the robot's polar measurements of box and goal, re-derive the rest."""
    e = rng.standard_normal(4)
    d_rb = max(0.0, state[0] + sd * e[0])
    a_rb = math.radians(state[1] + sa * e[1])
    d_rg = max(0.0, state[2] + sd * e[2])
    a_rg = math.radians(state[3] + sa * e[3])
    box = (d_rb * math.cos(a_rb), d_rb * math.sin(a_rb))
    goal = (d_rg * math.cos(a_rg), d_rg * math.sin(a_rg))
    return features_one(0.0, 0.0, 0.0, box[0], box[1], goal[0], goal[1])


def _ask(policy: Any, mode: str, state: np.ndarray, context_box: list) -> tuple[int, Mapping[str, Any] | None]:
    """One policy query (``context_box[0]`` carries the closedloop-protocol context)."""
    info = None
    if mode == "step":
        out = policy.step(state)
        if isinstance(out, tuple):
            b, info = out[0], _as_info(out[1])
        else:
            b = out
    elif mode == "context":
        codes, context_box[0] = policy.predict_context(state[None, :], context_box[0])
        b = codes[0]
    elif mode == "select":
        info = _as_info(policy.select(state))
        b = info["behaviour"] if info.get("behaviour") is not None else policy.predict(state[None, :])[0]
    else:
        b = policy.predict(state[None, :])[0]
    b = int(b)
    if b not in VALID_CODES:
        raise ValueError(f"policy returned behaviour {b!r}; valid codes are {sorted(VALID_CODES)}")
    return b, info


def run_episode(
    config: EpisodeConfig,
    policy: Any,
    params: PhysicsParams | None = None,
    rng: np.random.Generator | None = None,
    record_trace: bool = False,
) -> EpisodeResult:
    """Simulate one episode (see the module docstring for the protocol).

    ``policy`` is asked at each decision (with ``execution = "lattice"``:
    whenever the previous behaviour has completed, at a control tick; with
    ``"tick"``: every control tick), by the first method it has:

    1. ``step(state) -> (behaviour, info)`` (stateful; ``info`` may carry
       ``sbm``, ``dbm``, ``distance``, recorded in the trace);
    2. ``init_context(1)`` once, then ``predict_context(states (1, 6), ctx)
       -> (codes, ctx)`` (the :mod:`rplan.closedloop` stateful protocol);
    3. ``select(state) -> dict`` with ``behaviour`` (else ``predict`` gives
       it) and optionally ``sbm``, ``dbm``, ``distance``;
    4. ``predict(states (1, 6))[0]``.

    The state it gets is the perceived one (``perception = "lattice"``: the
    state of the nearest lattice configuration, see :mod:`rplan.controller`).
    ``reset()`` is called at the episode start when present. Behaviour codes:
    0 forward, 1 turn left, 2 turn right, -1 (:data:`STOP`) stand still;
    anything else raises ``ValueError``. ``rng`` draws the sensor noise
    (required only when noise is on; one draw per tick). Deterministic for
    equal inputs.
    """
    params = params or PhysicsParams()
    config.validate(params)
    sd = params.noise_dist_px if config.noise_dist_px is None else config.noise_dist_px
    sa = params.noise_angle_deg if config.noise_angle_deg is None else config.noise_angle_deg
    noisy = sd > 0 or sa > 0
    if noisy and rng is None:
        raise ValueError("run_episode: sensor noise is on but no rng was given")

    mode = _policy_mode(policy)
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()
    context_box = [policy.init_context(1) if mode == "context" else None]

    world = build_world(config, params)
    space, robot, control, box = world.space, world.robot, world.control, world.box
    step = space.step
    dt = params.dt
    spt = params.steps_per_tick
    v = params.v
    omega = math.radians(params.omega_deg)
    gx, gy = config.goal_x, config.goal_y
    tau2 = params.tau * params.tau
    xmin, ymin, xmax, ymax = config.arena
    wm = params.wall_margin_px + 1.0  # tunnelling: a centre 1 px beyond the walls' inner faces
    wxmin, wymin, wxmax, wymax = xmin - wm, ymin - wm, xmax + wm, ymax + wm
    max_ticks = int(math.ceil(params.time_limit_s * params.control_hz - 1e-9))
    no_prog_ticks = params.no_progress_s * params.control_hz
    stop_ticks = int(round(params.stop_s * params.control_hz))
    kick_step = None
    if config.kick_t_s is not None:
        kick_step = max(0, int(math.ceil(config.kick_t_s / dt - 1e-9)))
    kicked = False

    lattice = params.execution == "lattice"
    ex = Executor(params, robot, control, box) if lattice else None
    perc = LatticePerception(params) if (lattice and params.perception == "lattice") else None
    lf = LandmarkFilter(sd, sa) if (lattice and noisy and params.landmark_filter) else None

    bx, by = config.box_x, config.box_y
    rx, ry = config.robot_x, config.robot_y
    d0 = math.hypot(bx - gx, by - gy)
    best2 = d0 * d0
    d_rb0 = math.hypot(bx - rx, by - ry)
    best_bg_prog = d0
    best_rb_prog = d_rb0
    last_prog_tick = 0
    robot_path = 0.0
    box_path = 0.0
    switches = 0
    decisions = 0
    prev_b: int | None = None
    stop_run = 0
    step_i = 0
    tick = 0
    success = False
    failure = ""
    success_step = -1
    b = STOP
    info: Mapping[str, Any] | None = None
    view = None

    if d0 * d0 <= tau2:  # already on the goal: success at t = 0
        success, success_step = True, 0

    rec: dict[str, list] | None = None
    if record_trace:
        rec = {c: [] for c in TRACE_COLUMNS}

    while True:
        rpos = robot.position
        bpos = box.position
        rx1, ry1 = rpos.x, rpos.y
        bx1, by1 = bpos.x, bpos.y
        robot_path += math.hypot(rx1 - rx, ry1 - ry)
        box_path += math.hypot(bx1 - bx, by1 - by)
        rx, ry, bx, by = rx1, ry1, bx1, by1
        if success:
            break
        # Termination checks at the tick.
        if not (wxmin <= rx <= wxmax and wymin <= ry <= wymax
                and wxmin <= bx <= wxmax and wymin <= by <= wymax):
            failure = "left_arena"
            break
        d_rb = math.hypot(bx - rx, by - ry)
        if d_rb > d_rb0 + params.lost_box_margin:
            failure = "lost_box"
            break
        d_bg = math.hypot(bx - gx, by - gy)
        if d_bg < best_bg_prog - params.progress_eps:
            best_bg_prog = d_bg
            last_prog_tick = tick
        if d_rb < best_rb_prog - params.progress_eps:
            best_rb_prog = d_rb
            last_prog_tick = tick
        if stop_run >= stop_ticks:
            failure = "stopped"
            break
        if tick - last_prog_tick >= no_prog_ticks:
            failure = "no_progress"
            break
        if tick >= max_ticks:
            failure = "timeout"
            break

        # Perception (every tick) and, when due, a decision.
        theta = robot.angle
        heading = math.degrees(theta)
        state = features_one(rx, ry, heading, bx, by, gx, gy)
        if noisy:
            state = _noisy_state(state, rng, sd, sa)  # type: ignore[arg-type]
        if lf is not None:
            lf.update(state, rx, ry, theta, box_static=not ex.pushing())
        decide = ex is None or not ex.active
        if decide:
            decisions += 1
            if ex is None:
                b, info = _ask(policy, mode, state, context_box)
            else:
                pstate = state
                if lf is not None:
                    pstate = lf.estimate(state, rx, ry, theta)
                    lf.new_decision()
                if perc is not None:
                    view = perc.view(pstate, rx, ry, theta)
                else:
                    view = robot_view(pstate, rx, ry, theta, params.lattice_cell_px)
                last = ex.b if ex.primitives else None
                b, info = _ask(policy, mode, view.state, context_box)
                b = guard_reversal(b, last, params.no_reversal)
                if params.blocked_alternative and ex.blocked and not ex.detoured and b == ex.b and b != STOP:
                    alt = alternative_behaviour(policy, view.state, {b})
                    if alt is not None:
                        b, info = alt
                ex.start(b, view)
        if prev_b is not None and b != prev_b:
            switches += 1
        prev_b = b
        stop_run = stop_run + 1 if b == STOP else 0

        if rec is not None:
            bvel = box.velocity
            rec["t"].append(step_i * dt)
            rec["robot_x"].append(rx)
            rec["robot_y"].append(ry)
            rec["heading_deg"].append(float(wrap_deg(heading)))
            rec["box_x"].append(bx)
            rec["box_y"].append(by)
            rec["box_vx"].append(bvel.x)
            rec["box_vy"].append(bvel.y)
            for j, c in enumerate(STATE_COLUMNS):
                rec[c].append(float(state[j]))
            rec["behaviour"].append(b)
            inf = info or {}
            rec["sbm"].append(inf.get("sbm"))
            rec["dbm"].append(inf.get("dbm"))
            dist = inf.get("distance")
            rec["distance"].append(np.nan if dist is None else float(dist))
            rec["decision"].append(bool(decide))
            if view is not None:
                for c, val in zip(LATTICE_COLUMNS, (view.ri, view.rj, view.k, view.bi, view.bj, view.c,
                                                    math.degrees(view.phi))):
                    rec[c].append(float(val))
            else:
                for c in LATTICE_COLUMNS:
                    rec[c].append(np.nan)

        # Physics for one control period.
        if ex is None:
            if b == FORWARD:
                control.angular_velocity = 0.0
            elif b == TURN_LEFT:
                control.angular_velocity = omega
                control.velocity = (0.0, 0.0)
            elif b == TURN_RIGHT:
                control.angular_velocity = -omega
                control.velocity = (0.0, 0.0)
            else:
                control.angular_velocity = 0.0
                control.velocity = (0.0, 0.0)
        for _ in range(spt):
            if kick_step is not None and not kicked and step_i >= kick_step:
                box.apply_impulse_at_world_point(config.kick_impulse, box.position)
                kicked = True
            if ex is not None:
                ex.command()
            elif b == FORWARD:
                rv = robot.rotation_vector
                control.velocity = (v * rv.x, v * rv.y)
            step(dt)
            if ex is not None:
                ex.update()
            step_i += 1
            p = box.position
            ex_, ey_ = p.x - gx, p.y - gy
            e2 = ex_ * ex_ + ey_ * ey_
            if e2 < best2:
                best2 = e2
            if e2 <= tau2:
                success = True
                success_step = step_i
                break
        tick += 1

    final = math.hypot(bx - gx, by - gy)
    time_s = (success_step if success else step_i) * dt
    trace = None
    if rec is not None:
        trace = pd.DataFrame(rec, columns=list(TRACE_COLUMNS))
        trace["behaviour"] = trace["behaviour"].astype(np.int64)
        trace["decision"] = trace["decision"].astype(bool)
    return EpisodeResult(
        success=success,
        failure=failure,
        time_s=float(time_s),
        final_distance=float(final),
        best_distance=float(math.sqrt(best2)),
        initial_distance=float(d0),
        robot_path_px=float(robot_path),
        box_path_px=float(box_path),
        switches=int(switches),
        ticks=int(tick),
        kicked=bool(kicked),
        decisions=int(decisions),
        blocked=int(ex.blocked_count) if ex is not None else 0,
        trace=trace,
    )
