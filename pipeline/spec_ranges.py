"""The meaningful range of every spec key, and the rules that hold between keys.

Section fields take :func:`ranged` types (a pydantic ``Field`` constraint that
refuses with the whole range); the pass-through tables (``plan.*``,
``validation.physics``) are checked by :func:`check_table_ranges` and
:func:`check_physics_ranges`; :func:`check_cross` holds the rules that involve
two sections (angle weights against the cell, the tie tolerance against the
cheapest lattice step, ...). Every refusal is one line, ``KEY: VALUE is not in
RANGE: REASON`` (a :class:`pipeline.spec_tables.NestedError` whose ``loc`` is the key).
The ranges and their reasons are listed in docs/operations.md.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import Field, ValidationError, WrapValidator

from rplan.physics.bounds import INT32_MAX, SEED_MAX, Bound
from rplan.physics.param_ranges import cell_range, ranges
from rplan.physics.params import PhysicsParams

from .spec_tables import NestedError, error_message

#: Largest world diagonal (px, margin included): features are rounded to 1e-9 px, and below
#: 2**12 px float64 keeps three more digits (spacing <= 2**-40 ~ 9e-13), so equal lattice states
#: compare equal. A 1e12 px world rounds them at 1e-4 px.
MAX_EXTENT_PX = 4096.0
#: Angle weights within three decades of ``cell / 45`` (a 45 deg turn weighs one lattice step):
#: beyond, one term of D (distance or angle) is under a thousandth of the other, and the search,
#: its ties and the filters see that term no longer (1e308 turned 99.7% of a dataset to no_solution).
ANGLE_WEIGHT_DECADES = 3
#: Smallest gap between two distinct lattice distances of an admitted world: cell * (sqrt(n + 1) -
#: sqrt(n)) >= cell**2 / (2 * diagonal) = 1.2e-4 px at 1 px cells and the 4,096 px diagonal.
STATE_GAP_PX = 1e-4
SEED = Bound(0, SEED_MAX, "numpy's and scikit-learn's 32-bit seeds")
COUNT = Bound(1, INT32_MAX, "a count held in a 32-bit integer")
COUNTS = Bound(0, INT32_MAX, "a count held in a 32-bit integer")


def ranged(tp: Any, bound: Bound) -> Any:
    """``tp`` limited to ``bound``: a ``Field(ge/le)`` constraint whose refusal names the whole range."""
    lo = {"gt" if bound.open_lo else "ge": bound.lo} if math.isfinite(bound.lo) else {}
    hi = {"lt" if bound.open_hi else "le": bound.hi} if math.isfinite(bound.hi) else {}

    def wrap(value: Any, handler: Any) -> Any:
        try:
            v = handler(value)
        except ValidationError as e:
            err = e.errors()[0]
            if err["type"] in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
                raise ValueError(bound.refusal(value)) from None
            raise ValueError(f"{error_message(err)}; allowed {bound}") from None
        return v

    return Annotated[tp, Field(description=bound.why, **lo, **hi), WrapValidator(wrap)]


def check(key: str, value: Any, bound: Bound) -> None:
    """Raise a :class:`NestedError` at ``key`` (dotted, relative to where it is raised) unless in range."""
    if value is not None and not bound.contains(value):
        raise NestedError(tuple(key.split(".")), bound.refusal(value))


# --- the plan's pass-through tables ------------------------------------------------
def table_ranges(max_states: int, max_configurations: int, build_bytes: int) -> dict[str, dict[str, Bound]]:
    """Ranges of the ``plan.*`` tables' keys, given the spec's limits (:mod:`pipeline.spec`)."""
    states = Bound(1, max_states, "at most the lattice states of the largest admitted world")
    return {
        "backtrack": {
            "tolerance": Bound(1e-9, STATE_GAP_PX, "above the features' 1e-9 rounding, below the smallest gap "
                               "between distinct lattice distances"),
            "max_levels": Bound(1, 2**15 - 1, "SBM levels are stored as int16"),
        },
        "consolidation": {
            "cap": states, "seed": SEED,
            "max_dense": Bound(1, int(math.sqrt(build_bytes / 8)), "an n x n float64 D matrix within a build's "
                               "memory (the configuration cap x its bytes each)"),
        },
        "policy": {
            "online_cap": COUNT, "k_candidates": COUNT, "rebuild_every": COUNT,
            "tie_tolerance": Bound(0.0, STATE_GAP_PX, "below the smallest gap between distinct lattice "
                                   "distances", "px"),
        },
        "closed_loop": {
            "sample": Bound(1, max_configurations, "at most the configuration cap"), "seed": SEED,
            "step_factor": Bound(1.0, 100.0, "at least the optimal steps; at most 100 x: the loop keeps sample "
                                 "x budget states (10,000 x 3,120 x 8 B = 250 MB on paper)"),
            "step_slack": Bound(0, 10_000, "the loop keeps sample x budget states (10,000 x 10,000 x 8 B = "
                                "800 MB)"),
        },
    }


def check_table_ranges(bounds: dict[str, Bound], values: dict) -> dict:
    """Every key of a pass-through table that has a range (``bounds``) within it."""
    for key, value in values.items():
        if key in bounds:
            check(key, value, bounds[key])
    return values


def check_physics_ranges(values: dict, p: PhysicsParams, cell: float | None = None) -> dict:
    """Every physics parameter of ``p`` (built from ``values``) within :func:`rplan.physics.param_ranges.ranges`
    in the lattice cell ``cell`` (default ``p.plan.cell_px``); the keys given first."""
    try:
        bounds = {k: (g, b) for g, group in ranges(p, cell).items() for k, b in group.items()}
    except (ArithmeticError, ValueError):  # the ranges derive from the values: an extreme one overflows them
        given = ", ".join(f"{k}={v!r}" for k, v in values.items())
        raise ValueError(f"{given}: beyond what the physics can step (the other parameters' ranges, derived "
                         f"from these values, overflow)") from None
    for key in [*values, *(k for k in bounds if k not in values)]:
        if key in bounds:
            group, bound = bounds[key]
            check(key, getattr(getattr(p, group), key), bound)
    return values


# --- rules between keys ------------------------------------------------------------
def world_extent(width_px: int, height_px: int, cell_px: int, margin: int) -> str | None:
    """Why the world is too wide for exact features, or None."""
    diag = math.hypot(width_px + 2 * margin * cell_px, height_px + 2 * margin * cell_px)
    if diag <= MAX_EXTENT_PX:
        return None
    b = Bound(0, MAX_EXTENT_PX, "features are rounded to 1e-9 px, exact in float64 only below 2**12 px", "px")
    return f"{width_px} x {height_px} px, cell_px {cell_px}, margin {margin}: diagonal {b.refusal(diag)}"


def min_step_cost(cell: float, diagonal: float, angle_weight: float) -> float:
    """A lower bound of the cheapest lattice step: a turn rotates two sub-spaces by 45 deg (90 lambda);
    a forward moves the robot one cell, radially (>= cell) or across a bearing seen from at most the
    world's diagonal (>= lambda * 180 / pi * cell / diagonal)."""
    return min(cell, 90.0 * angle_weight, angle_weight * 180.0 / math.pi * cell / diagonal)


def _angle_weight(cell: float) -> Bound:
    k = 10.0 ** ANGLE_WEIGHT_DECADES
    return Bound(cell / 45 / k, cell / 45 * k, f"within {ANGLE_WEIGHT_DECADES} decades of cell_px / 45", "px/deg")


def check_cross(spec: Any) -> None:
    """The rules between sections: angle weights and tolerances against the world, the plan's execution
    and the physics' ranges in the world's cell."""
    w, plan = spec.world, spec.plan
    cell = float(w.cell_px)
    diag = math.hypot(w.width_px + 2 * w.margin * cell, w.height_px + 2 * w.margin * cell)
    aw = _angle_weight(cell)
    check("search.angle_weight", spec.search.angle_weight, aw)
    check("plan.consolidation.angle_weight", plan.consolidation.get("angle_weight"), aw)
    check("plan.closed_loop.angle_weight", plan.closed_loop.get("angle_weight"), aw)
    lam = spec.angle_weight
    check("search.tie_tolerance", spec.search.tie_tolerance, Bound(
        0.0, min_step_cost(cell, diag, lam) / 2, "below half the cheapest lattice step, so that the greedy walk "
        "descends", "px", open_hi=True))
    check("plan.backtrack.goal_tolerance", plan.backtrack.get("goal_tolerance"),
          Bound(0.0, cell / 2, "below half a lattice step: a box one step away is not on the goal", "px", open_hi=True))
    d_max = Bound(0.0, 3 * math.hypot(diag, 180.0 * lam), "at most the largest D between two states of the world")
    check("plan.consolidation.rho", plan.consolidation.get("rho"), d_max)
    check("plan.context.margin", plan.context.get("margin"), d_max)
    vp = spec.validation.physics
    try:  # the physics' ranges derive from the plan's lattice cell, the world's
        check_physics_ranges(vp, spec.validation.physics_params, cell if spec.validation.enabled else None)
    except NestedError as e:
        if spec.validation.enabled and not (e.loc and e.loc[0] in vp):  # no key given is off: the world's cell is
            check("world.cell_px", w.cell_px, cell_range(spec.validation.physics_params.body))
        raise NestedError(("validation", "physics", *e.loc), e.msg) from None
    except ValueError as e:
        raise NestedError(("validation", "physics"), str(e)) from None
    try:
        spec.plan_execution  # plan.execution's bounds in the world's cell: PlanExecution's own
    except ValueError as e:
        raise NestedError(("plan", "execution"), str(e)) from None


def physics_hint(loc: tuple) -> str:
    """``; allowed RANGE`` of a physics key at its default neighbours (for a refusal of its type)."""
    bounds = {k: b for group in ranges(PhysicsParams()).values() for k, b in group.items()}
    return f"; allowed {bounds[loc[0]]}" if loc and loc[0] in bounds else ""
