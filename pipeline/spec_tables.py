"""Spec tables that pass through to rplan's parameter dataclasses, type-checked strictly first.

A table such as ``[plan.backtrack]`` or ``[validation.physics]`` is handed
to the rplan dataclass of the same role (:data:`PLAN_TABLES`,
:class:`rplan.physics.params.PhysicsParams`) after :func:`check_types` has
checked it against a strict pydantic model of the dataclass's fields
(:data:`STRICT_CONFIG`, the spec sections' own configuration);
:func:`build_table` builds the dataclass (``[validation.physics]``: once, kept
by the spec), :func:`check_table` does both and keeps the table. A bad key
inside a table is a :class:`NestedError`; :func:`error_message` turns a
pydantic error into one line. :mod:`pipeline.spec` builds the spec from
these.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    ValidationError,
    create_model,
)

from rplan.physics.params import PhysicsParams
from rplan.plan.model import PlanExecution
from rplan.plan.plan_params import BacktrackParams, ClosedLoopParams, ConsolidationParams, ContextParams, PolicyParams

# strict: ``true`` is not an int and ``"1"`` not a number; no inf or NaN anywhere.
STRICT_CONFIG = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class NestedError(ValueError):
    """A bad key inside a pass-through table; ``loc`` continues the table's dotted path."""

    def __init__(self, loc: tuple, msg: str):
        super().__init__(f"{'.'.join(str(x) for x in loc)}: {msg}")
        self.loc, self.msg = loc, msg


def _not_nan(x: float) -> float:
    if math.isnan(x):
        raise ValueError("input should be a number or inf, not NaN")
    return x


#: PhysicsParams fields that may be ``inf`` (disables the check; see its docstring).
_INF_OK = ("no_progress_s", "lost_box_margin", "range_robot_box_px", "range_box_goal_px")
_InfFloat = Annotated[float, Field(allow_inf_nan=True), AfterValidator(_not_nan)]
#: Bounds the dataclasses do not check themselves (or check only after a crash on a wrong type).
_CONSTRAINTS: dict[type, dict[str, Any]] = {
    ClosedLoopParams: {"sample": PositiveInt | None, "seed": NonNegativeInt, "step_factor": PositiveFloat,
                       "step_slack": NonNegativeInt, "angle_weight": PositiveFloat | None},
    ConsolidationParams: {"cap": PositiveInt | None, "seed": NonNegativeInt, "max_dense": PositiveInt,
                          "angle_weight": PositiveFloat},
    PolicyParams: {"online_cap": PositiveInt, "k_candidates": PositiveInt, "rebuild_every": PositiveInt},
    BacktrackParams: {"max_levels": PositiveInt | None},
    PhysicsParams: {"iterations": PositiveInt, **{n: _InfFloat for n in _INF_OK}},
}
_TABLE_MODELS: dict[type, type[BaseModel]] = {}


def _flat_hints(cls: type) -> dict[str, Any]:
    """Field name -> annotation of a dataclass; fields that are dataclasses (groups) are flattened."""
    hints = typing.get_type_hints(cls)
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        out.update(_flat_hints(t) if dataclasses.is_dataclass(t) else {f.name: t})
    return out


def _table_model(cls: type) -> type[BaseModel]:
    """A strict pydantic model of a domain dataclass's (flat) fields, typed from its annotations."""
    if cls not in _TABLE_MODELS:
        extra = _CONSTRAINTS.get(cls, {})
        fields = {name: (extra.get(name, t), None) for name, t in _flat_hints(cls).items()}
        _TABLE_MODELS[cls] = create_model(f"{cls.__name__}Table", __config__=STRICT_CONFIG, **fields)
    return _TABLE_MODELS[cls]


def check_types(cls: type, values: dict) -> dict:
    """Type-check a pass-through table strictly against the dataclass's fields; the values as given."""
    try:
        _table_model(cls).model_validate(values)
    except ValidationError as e:
        err = e.errors()[0]
        raise NestedError(tuple(err["loc"]), error_message(err)) from None
    return values


def build_table(cls: type, values: dict) -> Any:
    """The dataclass of a type-checked table, its own checks applied (a failure in one line)."""
    try:
        return cls(**values)
    except (TypeError, ValueError) as e:
        raise ValueError(str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__) from None
    except ArithmeticError as e:  # its own checks overflow or divide by zero on an extreme value
        given = ", ".join(f"{k}={v!r}" for k, v in values.items())
        raise ValueError(f"{given}: beyond what {cls.__name__} can compute with ({e})") from None


def check_table(cls: type, values: dict) -> dict:
    """Type-check a pass-through table, then build the dataclass so its own checks apply too."""
    build_table(cls, check_types(cls, values))
    return values


#: The plan's pass-through tables: spec key -> the rplan dataclass it goes to.
PLAN_TABLES = {"backtrack": BacktrackParams, "consolidation": ConsolidationParams, "policy": PolicyParams,
               "context": ContextParams, "closed_loop": ClosedLoopParams, "execution": PlanExecution}


def error_message(err: dict) -> str:
    """One pydantic error as ``reason (got VALUE)``, in one line."""
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] != "value_error":
        msg = msg[:1].lower() + msg[1:]
    if "input" in err and err["type"] not in ("missing", "value_error") and not isinstance(err["input"], dict):
        got = repr(err["input"])
        msg += f" (got {got if len(got) <= 60 else got[:57] + '...'})"
    return msg.replace("\n", " ")
