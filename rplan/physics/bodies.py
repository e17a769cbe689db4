"""Physics validation world: a unicycle robot pushing a box in pymunk.

The lattice planner reasons about ideal moves (one 20 px step, one 45 degree
turn). A policy is replayed in a rigid-body world instead, so that a plan is
judged against contact, friction, inertia and bounded motor force. This
module holds the world (:class:`EpisodeConfig`, :func:`build_world`) and
the episode's outcome (:class:`EpisodeResult`); the episode loop below is
:class:`rplan.physics.env.BoxPushEnv` (``rplan/BoxPush-v0``),
:func:`rplan.physics.agents.run_episode` runs a policy in it, the parameters
are :mod:`rplan.physics.params`, the sensor noise is
:func:`rplan.physics.perception.noisy_state` and the open-loop baseline
:class:`rplan.physics.openloop.OpenLoopPolicy`.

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
:func:`rplan.lattice.cspace.features_one`; optional Gaussian sensor noise perturbs
the robot's polar measurements of box and goal (``d_rb, a_rb, d_rg, a_rg``)
and ``d_bg, a_bg`` are re-derived from the noisy measurements, so the
perceived state stays geometrically consistent (this is the trace's state).
Success is checked every physics step. How the policy's behaviours are
executed is ``execution``, ``"lattice"`` (the default: a turn rotates
exactly to the next 45 deg lattice heading, a forward drives to the next
lattice point, a push moves the *box* to its next lattice point;
:mod:`rplan.physics.controller`) or ``"tick"`` (one control period of
``steps_per_tick`` physics steps per decision); what each mode means is
:attr:`rplan.physics.params.ExecutionParams.decides_per_behaviour` (and
``perceives_lattice``, ``filters_landmarks``).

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
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import pandas as pd
import pymunk

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOUR_CODES, PAPER_ARENA, STOP
from rplan.physics.params import PhysicsParams

__all__ = ["DEFAULT_ARENA", "FAILURE_REASONS", "TRACE_COLUMNS", "VALID_CODES", "EpisodeConfig",
           "EpisodeResult", "PhysicsWorld", "build_world"]

VALID_CODES = frozenset((STOP, *BEHAVIOUR_CODES))

FAILURE_REASONS = ("", "timeout", "no_progress", "lost_box", "left_arena", "stopped")

#: The default arena of an episode: the searched world of the lattice planner (the paper's map plus its margin).
DEFAULT_ARENA = PAPER_ARENA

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
        r = params.body.robot_radius
        th = math.radians(self.box_angle_deg)
        h = 0.5 * params.body.box_side * (abs(math.cos(th)) + abs(math.sin(th)))  # half extent of the box's AABB
        if not (xmin + r <= self.robot_x <= xmax - r and ymin + r <= self.robot_y <= ymax - r):
            raise ValueError(f"robot start ({self.robot_x}, {self.robot_y}) not inside arena {self.arena}")
        if not (xmin + h <= self.box_x <= xmax - h and ymin + h <= self.box_y <= ymax - h):
            raise ValueError(f"box start ({self.box_x}, {self.box_y}) not inside arena {self.arena}")
        if math.hypot(self.box_x - self.robot_x, self.box_y - self.robot_y) < params.body.contact_distance:
            raise ValueError(
                f"robot and box overlap at start: centres {math.hypot(self.box_x - self.robot_x, self.box_y - self.robot_y):.3g} px "
                f"apart, need >= {params.body.contact_distance:.3g}"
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
    wall (or anything) stopped before completion (lattice execution);
    ``prov_<p>`` the decisions of each provenance of
    :data:`rplan.physics.decisions.PROVENANCES` (they add up to ``decisions``).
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
    prov_plan: int = 0
    prov_perception_clamp: int = 0
    prov_reversal_guard: int = 0
    prov_blocked_alternative: int = 0
    prov_no_counterpart: int = 0
    #: The motion provenance columns (:data:`rplan.physics.motion.MOTION_COLUMNS`).
    motion: dict[str, Any] = field(default_factory=dict, repr=False)
    trace: pd.DataFrame | None = field(default=None, repr=False)

    def to_record(self) -> dict[str, Any]:
        """The scalar fields as a dict, the motion columns flat (no trace)."""
        rec = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("trace", "motion")}
        return {**rec, **self.motion}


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
    space.iterations = params.body.iterations
    static = space.static_body
    walls = _add_walls(space, static, config, params)
    robot, control = _add_robot(space, config, params)
    box = _add_box(space, static, config, params)
    return PhysicsWorld(space=space, robot=robot, control=control, box=box, walls=walls)


def _add_walls(space: pymunk.Space, static: pymunk.Body, config: EpisodeConfig,
               params: PhysicsParams) -> list[pymunk.Segment]:
    """Walls: inner faces on the arena boundary (grown by ``wall_margin_px``)."""
    xmin, ymin, xmax, ymax = config.arena
    w = params.body.wall_thickness
    m = params.body.wall_margin_px
    xmin, ymin, xmax, ymax = xmin - m, ymin - m, xmax + m, ymax + m
    corners = [(xmin - w, ymin - w), (xmax + w, ymin - w), (xmax + w, ymax + w), (xmin - w, ymax + w)]
    walls = []
    for a, b in zip(corners, corners[1:] + corners[:1]):
        seg = pymunk.Segment(static, a, b, w)
        seg.friction = params.body.shape_friction
        seg.elasticity = 0.0
        walls.append(seg)
    space.add(*walls)
    return walls


def _add_robot(space: pymunk.Space, config: EpisodeConfig, params: PhysicsParams) -> tuple[pymunk.Body, pymunk.Body]:
    """Robot and its kinematic control body, tied by velocity constraints: ``(robot, control)``."""
    heading = math.radians(config.heading_deg)
    robot = pymunk.Body()
    robot.position = (config.robot_x, config.robot_y)
    robot.angle = heading
    rshape = pymunk.Circle(robot, params.body.robot_radius)
    rshape.mass = params.body.robot_mass
    rshape.friction = params.body.shape_friction
    rshape.elasticity = 0.0
    control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    control.position = robot.position
    control.angle = heading
    space.add(robot, rshape, control)
    pivot = pymunk.PivotJoint(control, robot, (0.0, 0.0), (0.0, 0.0))
    pivot.max_bias = 0.0
    pivot.max_force = params.body.robot_max_force
    gear = pymunk.GearJoint(control, robot, 0.0, 1.0)
    gear.max_bias = 0.0
    gear.max_force = params.body.robot_max_torque
    space.add(pivot, gear)
    return robot, control


def _add_box(space: pymunk.Space, static: pymunk.Body, config: EpisodeConfig, params: PhysicsParams) -> pymunk.Body:
    """Box with ground friction (velocity constraints to the static body)."""
    box = pymunk.Body()
    box.position = (config.box_x, config.box_y)
    box.angle = math.radians(config.box_angle_deg)
    bshape = pymunk.Poly.create_box(box, (params.body.box_side, params.body.box_side), 0.0)
    bshape.mass = params.body.box_mass * config.box_mass_scale
    bshape.friction = params.body.shape_friction
    bshape.elasticity = 0.0
    space.add(box, bshape)
    bpivot = pymunk.PivotJoint(static, box, (0.0, 0.0), (0.0, 0.0))
    bpivot.max_bias = 0.0
    bpivot.max_force = params.body.box_friction_force * config.friction_scale
    bgear = pymunk.GearJoint(static, box, 0.0, 1.0)
    bgear.max_bias = 0.0
    bgear.max_force = params.body.box_friction_torque * config.friction_scale
    space.add(bpivot, bgear)
    return box
