"""Parameters of the physics validation world (px, s, degrees, mass units ``mu``).

Three frozen groups, each checking its own values:

* :class:`BodyParams` -- the rigid-body world and its clock: time step,
  control rate, geometry, masses, motor and friction limits, walls.
* :class:`ExecutionParams` -- how a plan's behaviours are perceived, decided
  and executed (the modes: :attr:`ExecutionParams.decides_per_behaviour`).
* :class:`LimitParams` -- when an episode ends, and the default sensor noise.

:class:`PhysicsParams` bundles one of each. It is built flat, as specs write it
(``PhysicsParams(v=30, execution="tick")`` routes every keyword to its group;
unknown keywords raise ``TypeError``), ``to_dict()`` is flat, and it reads
through its groups only (``params.body.v``, ``params.limits.tau``). The scale
is 1 px = 1 cm: a 14 cm robot, a 16 cm box, a 1.2 m x 0.8 m map.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from rplan.plan.model import PlanExecution

EXECUTION_MODES = ("lattice", "tick")
PERCEPTION_MODES = ("lattice", "raw")
PUSH_BACKOFF_MODES = ("lazy", "always", "none")
NO_REVERSAL_MODES = ("forward", "continue", "off")
#: Where a straight forward (``heading_correction`` off) ends: at its target's projection on the heading line;
#: there or where the box's bearing reaches the one it has in the target state, whichever comes first; or
#: where the box's distance reaches the target state's (within two lattice steps; else the projection).
FORWARD_END_MODES = ("projection", "bearing", "distance")
#: Where a turn ends: at the target frame's next heading, or where the box is seen at its bearing in the
#: target state (when that is a turn the same way of at most 90 deg).
TURN_END_MODES = ("frame", "bearing")
#: Which running behaviours a re-decision (``redecide_ticks``) may interrupt: forwards only, or any.
REDECIDE_IN = ("forward", "any")
TARGET_FRAMES = ("robot", "prototype")


def _check(obj: Any, positive: tuple[str, ...], non_negative: tuple[str, ...]) -> None:
    name = type(obj).__name__
    for f in positive:
        if not getattr(obj, f) > 0:
            raise ValueError(f"{name}.{f} must be > 0, got {getattr(obj, f)!r}")
    for f in non_negative:
        if not getattr(obj, f) >= 0:
            raise ValueError(f"{name}.{f} must be >= 0, got {getattr(obj, f)!r}")


@dataclass(frozen=True)
class BodyParams:
    """The rigid-body world (see :mod:`rplan.physics.bodies`).

    ``dt`` is the physics step and ``control_hz`` the control rate (a whole
    number of steps per tick). ``v`` / ``omega_deg`` bound the robot's speed
    and turn rate; ``robot_max_force`` / ``robot_max_torque`` its traction
    and turning torque. ``box_friction_force`` = mu m g with mu = 0.5,
    m = 2, g = 981 px/s^2; ``box_friction_torque`` ~ 0.38 * side * that
    force (a uniformly loaded square): a free box stops within 0.1 s.
    ``shape_friction`` is per shape (pymunk multiplies two per contact).
    The walls' inner faces stand ``wall_margin_px`` (half the box side)
    outside the arena, so that centres can stand on its edge, as lattice
    points stand on the lattice world's edge. ``iterations``: solver
    iterations (pymunk's default).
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
    iterations: int = 10

    def __post_init__(self) -> None:
        _check(self, ("dt", "control_hz", "robot_radius", "box_side", "robot_mass", "box_mass", "v",
                      "omega_deg", "robot_max_force", "robot_max_torque", "wall_thickness"),
               ("box_friction_force", "box_friction_torque", "shape_friction", "wall_margin_px"))
        ratio = 1.0 / (self.control_hz * self.dt)
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"control period 1/control_hz must be a whole number of dt steps, got {ratio:.6g}")
        if self.iterations < 1:
            raise ValueError("BodyParams.iterations must be >= 1")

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


@dataclass(frozen=True)
class ExecutionParams:
    """Perception, decision and execution semantics.

    What the modes mean has one home, :attr:`decides_per_behaviour` (``execution``),
    :attr:`perceives_lattice`, :attr:`filters_landmarks`: the episode, the wrappers and the
    open loop read them. How a lattice behaviour moves the robot: :mod:`rplan.physics.controller`.

    ``perception``: ``"lattice"`` (the nearest lattice configuration, spacing
    within ``[cell_min_frac, cell_max_frac]`` times the plan's cell, :attr:`PhysicsParams.plan`, the frame of
    least ``|rotation| / frame_rot_scale_deg + |spacing / cell - 1| /
    frame_scale_scale``, kept while box and goal stay within
    ``frame_tolerance_px`` of it) or ``"raw"``. Objects beyond
    ``range_robot_box_px`` / ``range_box_goal_px`` are perceived at that
    range (``math.inf``: no clamp). ``landmark_filter`` averages noisy
    measurements. ``position_tolerance_px``: a target is reached;
    ``lateral_tolerance_px``: a target that near the heading line is driven to
    straight. ``push_backoff``, ``detour`` (``detour_clearance_px``),
    ``phase_timeout_factor`` (a phase overrunning its nominal time that many
    times is blocked), ``no_reversal`` and ``blocked_alternative``: see
    :mod:`rplan.physics.controller`. The executor's corrections, each a lever
    (:mod:`rplan.physics.motion` names them): ``heading_correction`` (a
    forward turns to face its target and the lattice heading; off: it drives
    along its heading to the target's projection), ``reverse_drive`` (a
    target behind is driven to backwards; off: never), ``get_behind`` (a push
    first drives to the push point behind the box; off: it pushes from where
    the robot is).
    The plan deciding more, for the behaviour-faithful rung: ``redecide_ticks``
    (0: the plan is consulted when a behaviour has completed; ``N``: also every
    ``N`` control ticks while a forward runs, or any behaviour with
    ``redecide_in = "any"``, :data:`REDECIDE_IN`; a re-decision naming the
    running behaviour lets it run on, another behaviour starts once the
    forward has braked to rest, as part of the forward; ``redecide_brake =
    False``: at once, so a turn begun while the robot still rolls curves);
    ``forward_end`` (:data:`FORWARD_END_MODES`; a straight forward also ends
    where the box's bearing reaches the target state's, the state the winning
    filter state's transition leads to); ``turn_end`` (:data:`TURN_END_MODES`;
    a turn ends where the box is seen at its bearing in the target state).
    ``target_frame`` (with ``perception = "raw"``): where a decided behaviour's
    lattice transition is laid: ``"robot"``, a world-aligned lattice through
    the robot (:func:`rplan.physics.perception.robot_view`), or
    ``"prototype"``, the winning filter state's configuration fitted onto the
    perceived box and goal (:mod:`rplan.physics.targets`, with the plan's
    :class:`~rplan.plan.model.PlanExecution`, :attr:`PhysicsParams.plan`).
    """

    execution: str = "lattice"
    perception: str = "lattice"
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
    heading_correction: bool = True
    reverse_drive: bool = True
    get_behind: bool = True
    phase_timeout_factor: float = 2.0
    no_reversal: str = "forward"
    blocked_alternative: bool = True
    target_frame: str = "robot"
    redecide_ticks: int = 0
    redecide_in: str = "forward"
    redecide_brake: bool = True
    forward_end: str = "projection"
    turn_end: str = "frame"

    def __post_init__(self) -> None:
        _check(self, ("cell_min_frac", "cell_max_frac", "frame_rot_scale_deg",
                      "frame_scale_scale", "range_robot_box_px", "range_box_goal_px", "position_tolerance_px",
                      "phase_timeout_factor"),
               ("frame_tolerance_px", "lateral_tolerance_px", "detour_clearance_px"))
        for name, allowed in (("execution", EXECUTION_MODES), ("perception", PERCEPTION_MODES),
                              ("push_backoff", PUSH_BACKOFF_MODES), ("no_reversal", NO_REVERSAL_MODES),
                              ("target_frame", TARGET_FRAMES), ("forward_end", FORWARD_END_MODES),
                              ("turn_end", TURN_END_MODES), ("redecide_in", REDECIDE_IN)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"ExecutionParams.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if not self.cell_min_frac <= 1.0 <= self.cell_max_frac:
            raise ValueError("ExecutionParams: need cell_min_frac <= 1 <= cell_max_frac")
        n = self.redecide_ticks
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f"ExecutionParams.redecide_ticks must be an integer >= 0, got {self.redecide_ticks!r}")
        if self.target_frame == "prototype" and self.perception != "raw":
            raise ValueError("ExecutionParams.target_frame 'prototype' needs perception 'raw'")

    @property
    def decides_per_behaviour(self) -> bool:
        """``execution = "lattice"``: the policy is asked when the previous behaviour has completed,
        each runs as its lattice transition (:class:`rplan.physics.controller.Executor`). ``"tick"``:
        a behaviour is held one control tick (forward at ``v``, turns at ``+- omega_deg``), the
        policy asked every tick, no executor, no lattice view (lattice plans chatter this way)."""
        return self.execution == "lattice"

    @property
    def perceives_lattice(self) -> bool:
        """Lattice execution with ``perception = "lattice"``: the policy gets the nearest lattice
        configuration's state (:class:`rplan.physics.perception.LatticePerception`), not the raw
        state seen from the robot (:func:`rplan.physics.perception.robot_view`)."""
        return self.decides_per_behaviour and self.perception == "lattice"

    @property
    def filters_landmarks(self) -> bool:
        """Lattice execution with ``landmark_filter``: noisy goal and box measurements are averaged
        (:class:`rplan.physics.perception.LandmarkFilter`)."""
        return self.decides_per_behaviour and self.landmark_filter


@dataclass(frozen=True)
class LimitParams:
    """Episode termination limits and the default sensor noise.

    ``time_limit_s``; success when the box centre is within ``tau`` px of the
    goal; ``no_progress_s`` without ``progress_eps`` px of progress;
    ``lost_box_margin`` px beyond the initial robot-box distance; ``stop_s``
    of :data:`rplan.physics.bodies.STOP`. ``no_progress_s`` and
    ``lost_box_margin`` may be ``math.inf``. ``noise_dist_px`` /
    ``noise_angle_deg``: Gaussian sensor noise (a configuration may override).
    """

    time_limit_s: float = 60.0
    tau: float = 5.0
    no_progress_s: float = 15.0
    progress_eps: float = 1.0
    lost_box_margin: float = 100.0
    stop_s: float = 1.0
    noise_dist_px: float = 0.0
    noise_angle_deg: float = 0.0

    def __post_init__(self) -> None:
        _check(self, ("time_limit_s", "no_progress_s", "lost_box_margin", "stop_s"),
               ("tau", "progress_eps", "noise_dist_px", "noise_angle_deg"))


_GROUPS = {"body": BodyParams, "executor": ExecutionParams, "limits": LimitParams}
_FLAT = {f.name: group for group, cls in _GROUPS.items() for f in fields(cls)}
#: The flat keys in their historical order (``to_dict``).
FLAT_KEYS = tuple(f.name for f in fields(BodyParams) if f.name != "iterations") + tuple(
    f.name for f in fields(LimitParams)) + ("iterations",) + tuple(f.name for f in fields(ExecutionParams))


@dataclass(frozen=True, init=False)
class PhysicsParams:
    """Body, execution and limit parameters of an episode (see the module docstring), and the plan's
    own execution parameters.

    ``PhysicsParams(body=..., executor=..., limits=..., plan=..., **flat)``: groups
    default to their defaults; flat keywords override fields of the body, executor and limit
    groups; fields read through their group only (``params.body.v``). ``plan``: the
    :class:`~rplan.plan.model.PlanExecution` of the plan being run (its lattice cell, its targets'
    parameters), never a flat keyword: it comes with the plan
    (:meth:`rplan.physics.ablation.Variant.make`), the default's only where no plan runs.
    """

    body: BodyParams = field(default_factory=BodyParams)
    executor: ExecutionParams = field(default_factory=ExecutionParams)
    limits: LimitParams = field(default_factory=LimitParams)
    plan: PlanExecution = field(default_factory=PlanExecution)

    def __init__(self, body: BodyParams | None = None, executor: ExecutionParams | None = None,
                 limits: LimitParams | None = None, plan: PlanExecution | None = None, **flat: Any) -> None:
        if plan is not None and not isinstance(plan, PlanExecution):
            raise TypeError(f"PhysicsParams: plan must be a PlanExecution, got {type(plan).__name__}")
        object.__setattr__(self, "plan", plan or PlanExecution())
        given = {"body": body, "executor": executor, "limits": limits}
        per: dict[str, dict[str, Any]] = {g: {} for g in _GROUPS}
        for key, val in flat.items():
            if key not in _FLAT:
                raise TypeError(f"PhysicsParams() got an unexpected keyword argument {key!r}")
            per[_FLAT[key]][key] = val
        for g, cls in _GROUPS.items():
            base = given[g]
            if base is not None and not isinstance(base, cls):
                raise TypeError(f"PhysicsParams: {g} must be a {cls.__name__}, got {type(base).__name__}")
            obj = cls(**per[g]) if base is None else (replace(base, **per[g]) if per[g] else base)
            object.__setattr__(self, g, obj)

    def to_dict(self) -> dict[str, Any]:
        """Every field of the flat groups (the keywords that rebuild them; ``plan`` is not one)."""
        flat = {**asdict(self.body), **asdict(self.executor), **asdict(self.limits)}
        return {k: flat[k] for k in FLAT_KEYS}
