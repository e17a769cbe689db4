"""How each execution parameter's default was chosen, and which suite seeds are for tuning: the
records of the experiments that chose them (bench/validation_report.py prints them; the library
keeps none).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from rplan.physics.params import ExecutionParams
from rplan.plan.model import PlanExecution

#: Suite seeds reserved for choosing execution parameters (``validation.seed``; the development
#: runs used seed 0). Reported figures come from seeds outside this range (1000 and above).
TUNING_SEEDS = range(0, 1000)

#: How each :class:`ExecutionParams` field was chosen: ``(how, on which seeds)``. "design" values
#: follow from the lattice / body geometry and were never compared on episodes; "tuned" /
#: "developed" values were picked by success during development, whose runs all used suite seed 0.
EXECUTION_TUNING: dict[str, tuple[str, str]] = {
    "execution": ("developed: lattice vs tick (the ablation ladder re-measures both)", "tuning seed 0"),
    "perception": ("developed: lattice vs raw (the ablation ladder re-measures both)", "tuning seed 0"),
    "cell_min_frac": ("design: frame spacing bounds round the plan's cell", "-"),
    "cell_max_frac": ("design: frame spacing bounds round the plan's cell", "-"),
    "frame_rot_scale_deg": ("design: half a heading step", "-"),
    "frame_scale_scale": ("design", "-"),
    "frame_tolerance_px": ("design: below half the 5 px contact gap", "-"),
    "range_robot_box_px": ("tuned: 120 / 145 / 160 by outside-map success", "tuning seed 0"),
    "range_box_goal_px": ("tuned: 120 / 145 / 160 by outside-map success", "tuning seed 0"),
    "landmark_filter": ("developed: on vs off by robustness success", "tuning seed 0"),
    "position_tolerance_px": ("design: odometry target tolerance", "-"),
    "lateral_tolerance_px": ("design", "-"),
    "push_backoff": ("developed: among its modes by success", "tuning seed 0"),
    "detour": ("developed: on vs off by success", "tuning seed 0"),
    "detour_clearance_px": ("design", "-"),
    "heading_correction": ("lever: on as developed; off measured by bench/executor_levers.py", "tuning seed 100"),
    "reverse_drive": ("lever: on as developed; off measured by bench/executor_levers.py", "tuning seed 100"),
    "get_behind": ("lever: on as developed; off measured by bench/executor_levers.py", "tuning seed 100"),
    "phase_timeout_factor": ("design: twice the nominal phase time", "-"),
    "no_reversal": ("developed: among its modes by success", "tuning seed 0"),
    "blocked_alternative": ("developed: on vs off by success", "tuning seed 0"),
    "target_frame": ("reactive rung only: robot vs prototype (bench/reactive_levers.py)", "tuning seed 100"),
    "redecide_ticks": ("lever: off as developed; 5 / 10 measured on the faithful rung (bench/faithful_levers.py)",
                       "tuning seed 100"),
    "redecide_in": ("lever: forward vs any (bench/faithful_levers.py)", "tuning seed 100"),
    "redecide_brake": ("design: a turn stays in place (off measured by bench/faithful_levers.py)", "tuning seed 100"),
    "forward_end": ("lever: projection as developed; bearing measured on the faithful rung "
                    "(bench/faithful_levers.py)", "tuning seed 100"),
    "turn_end": ("lever: frame as developed; bearing measured on the faithful rung (bench/faithful_levers.py)",
                 "tuning seed 100"),
}
#: How each :class:`rplan.plan.model.PlanExecution` field (the plan's own execution) was chosen.
PLAN_EXECUTION_TUNING: dict[str, tuple[str, str]] = {
    "cell_px": ("design: the world's lattice cell (world.cell_px)", "-"),
    "box_weight": ("tuned: 0 / 0.5 / 1 (bench/reactive_levers.py)", "tuning seed 100"),
    "min_turn_deg": ("tuned: 0 / 10 / 20 (bench/reactive_levers.py)", "tuning seed 100"),
    "min_forward_px": ("tuned: 0 / 10 (bench/reactive_levers.py)", "tuning seed 100"),
}


def tuning_table() -> list[dict[str, Any]]:
    """One row per :class:`ExecutionParams` and :class:`PlanExecution` field: its default, how and on
    which seeds it was chosen (the plan's own as ``plan.execution.NAME``)."""
    rows = []
    for prefix, defaults, how in (("", asdict(ExecutionParams()), EXECUTION_TUNING),
                                  ("plan.execution.", asdict(PlanExecution()), PLAN_EXECUTION_TUNING)):
        missing = set(defaults) - set(how)
        if missing:
            raise ValueError(f"the tuning records lack {sorted(missing)}")
        rows += [{"parameter": prefix + k, "value": v, "how": how[k][0], "seeds": how[k][1]}
                 for k, v in defaults.items()]
    return rows
