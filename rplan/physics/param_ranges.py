"""The meaningful range of every numeric physics parameter, derived from the others (a step moves a
body at most its radius, a turn at most 45 degrees, robot and box at adjacent lattice points do
not touch, ...), as :class:`rplan.physics.bounds.Bound` values.

Checked where values enter (the spec's ``[validation.physics]``, ``--configs`` scales and kicks);
the dataclasses of :mod:`rplan.physics.params` do not enforce them, so library code and benches
may step outside on purpose.
"""

from __future__ import annotations

import math

from rplan.physics.bounds import Bound
from rplan.physics.params import BodyParams, ExecutionParams, LimitParams, PhysicsParams

# --- meaningful ranges (checked where values enter: the spec, --configs) ------------
#: Most solver work of one episode, in physics steps x solver iterations: 100 x the default
#: episode's (60 s / (1/60 s) x 10 = 36,000), beyond which the run-time estimate
#: (``rplan.physics.configs.EPISODES_PER_MINUTE``) is off by more than 100 x (a 2e9-iteration
#: space never finishes an episode).
MAX_EPISODE_WORK = 100 * 3600 * 10
#: Widest mass ratio of robot and box: pymunk's iterative solver converges a contact between
#: bodies within about two decades of each other in its default 10 iterations.
MAX_MASS_RATIO = 100.0


def _body_ranges(b: BodyParams, cell: float, time_limit_s: float) -> dict[str, Bound]:
    step2, contact = b.dt ** 2, "robot and box at adjacent lattice points must not touch"
    i_robot, i_box = 0.5 * b.robot_mass * b.robot_radius ** 2, b.box_mass * b.box_side ** 2 / 6.0
    return {
        "dt": Bound(time_limit_s * b.iterations / MAX_EPISODE_WORK, 1.0 / b.control_hz,
                    "at most one control period; episode steps x iterations within 100 x the default", "s"),
        "control_hz": Bound(0.0, 1.0 / b.dt, "a control tick is at least one physics step", "Hz", open_lo=True),
        "robot_radius": Bound(0.0, cell - b.box_side / math.sqrt(2.0), contact, "px", True, True),
        "box_side": Bound(0.0, math.sqrt(2.0) * (cell - b.robot_radius), contact, "px", True, True),
        "robot_mass": Bound(b.box_mass / MAX_MASS_RATIO, b.box_mass * MAX_MASS_RATIO,
                            "within two decades of box_mass (solver convergence)", "mu"),
        "box_mass": Bound(b.robot_mass / MAX_MASS_RATIO, b.robot_mass * MAX_MASS_RATIO,
                          "within two decades of robot_mass (solver convergence)", "mu"),
        "v": Bound(0.0, b.robot_radius / b.dt, "one step moves the robot at most its radius (no tunnelling)",
                   "px/s", open_lo=True),
        "omega_deg": Bound(0.0, 45.0 * b.control_hz, "a 45 deg turn lasts at least one control tick", "deg/s",
                           open_lo=True),
        "robot_max_force": Bound(0.0, b.robot_mass * b.robot_radius / step2,
                                 "one step of full force moves the robot at most its radius", open_lo=True),
        "robot_max_torque": Bound(0.0, i_robot * math.pi / 4 / step2,
                                  "one step of full torque turns the robot at most 45 deg", open_lo=True),
        "box_friction_force": Bound(0.0, b.box_mass * b.box_side / 2 / step2,
                                    "one step of friction moves the box at most half its side"),
        "box_friction_torque": Bound(0.0, i_box * math.pi / 4 / step2,
                                     "one step of friction turns the box at most 45 deg"),
        "shape_friction": Bound(0.0, 2.0, "a Coulomb coefficient per shape (a contact's is the product of two)"),
        "wall_thickness": Bound(0.0, math.inf, "any positive thickness", "px", open_lo=True),
        "wall_margin_px": Bound(0.0, cell, "walls at most one lattice step outside the arena", "px"),
        "iterations": Bound(1, max(1, int(MAX_EPISODE_WORK * b.dt / time_limit_s)),
                            "episode steps x iterations within 100 x the default"),
    }


def _limit_ranges(lim: LimitParams, b: BodyParams, cell: float) -> dict[str, Bound]:
    inside = "inside the episode (time_limit_s)"
    return {
        "time_limit_s": Bound(0.0, MAX_EPISODE_WORK * b.dt / b.iterations,
                              "episode steps x iterations within 100 x the default", "s", open_lo=True),
        "tau": Bound(0.0, b.box_side / 2, "the goal under the box: below its half side", "px", open_hi=True),
        "no_progress_s": Bound(0.0, lim.time_limit_s, inside + ", or inf", "s", open_lo=True)
        if math.isfinite(lim.no_progress_s) else Bound(math.inf, math.inf, "inf disables the check"),
        "progress_eps": Bound(0.0, b.v * lim.no_progress_s, "at most what the robot can drive in no_progress_s",
                              "px"),
        "lost_box_margin": Bound(0.0, math.inf, "any positive margin, or inf", "px", open_lo=True),
        "stop_s": Bound(0.0, lim.time_limit_s, inside, "s", open_lo=True),
        "noise_dist_px": Bound(0.0, cell, "a std of a lattice step or more makes perception a guess", "px"),
        "noise_angle_deg": Bound(0.0, 45.0, "a std of a heading step or more makes perception a guess", "deg"),
    }


def cell_range(b: BodyParams) -> Bound:
    """The plan's lattice cell (``world.cell_px``, :attr:`PhysicsParams.plan`) the physics can run."""
    return Bound(b.contact_distance, 4096.0, "above the robot-box contact distance, within the lattice "
                 "features' exact extent", "px", open_lo=True)


def _executor_ranges(e: ExecutionParams, cell: float) -> dict[str, Bound]:
    half = "below half a lattice step"
    return {
        "cell_min_frac": Bound(0.5, 1.0, "above half: a lattice of twice the spacing is not this one",
                               open_lo=True),
        "cell_max_frac": Bound(1.0, 2.0, "below two: a lattice of twice the spacing is not this one",
                               open_hi=True),
        "frame_rot_scale_deg": Bound(0.0, 180.0, "rotations are at most 180 deg", "deg", open_lo=True),
        "frame_scale_scale": Bound(0.0, math.inf, "any positive scale", open_lo=True),
        "frame_tolerance_px": Bound(0.0, cell / 2, half, "px", open_hi=True),
        "range_robot_box_px": Bound(cell, math.inf, "at least one lattice step (inf: no clamp)", "px"),
        "range_box_goal_px": Bound(cell, math.inf, "at least one lattice step (inf: no clamp)", "px"),
        "position_tolerance_px": Bound(0.0, cell / 2, half, "px", True, True),
        "lateral_tolerance_px": Bound(0.0, cell / 2, half, "px", open_hi=True),
        "detour_clearance_px": Bound(0.0, cell / 2, half, "px", open_hi=True),
        "phase_timeout_factor": Bound(1.0, math.inf, "a phase may take at least its nominal time"),
    }


def ranges(p: PhysicsParams, cell: float | None = None) -> dict[str, dict[str, Bound]]:
    """The meaningful range of every numeric field of the body, limit and executor groups, given the
    other fields' values and the plan's lattice cell (``cell``, default ``p.plan.cell_px``; the plan's
    own execution parameters are bounded by :class:`rplan.plan.model.PlanExecution` itself)."""
    cell = p.plan.cell_px if cell is None else float(cell)
    return {"body": _body_ranges(p.body, cell, p.limits.time_limit_s),
            "limits": _limit_ranges(p.limits, p.body, cell),
            "executor": _executor_ranges(p.executor, cell)}
